//! `raftsweep-server token create | import | list | revoke`: token administration on the
//! database file (migrated first), so it works before the first start and beside a
//! running server (SQLite serializes the writes).

use crate::auth::Role;
use crate::config::TokenCommand;
use crate::domain::secret::{generate_token, hash_token};
use crate::domain::time::{now_ms, rfc3339};
use crate::store::{self, Db};
use anyhow::{Context, bail};
use std::io::Write;

/// Longest token name.
const MAX_NAME: usize = 100;

/// Runs one token command, writing its report to `out`.
pub async fn run(cmd: TokenCommand, out: &mut impl Write) -> anyhow::Result<()> {
    match cmd {
        TokenCommand::Create { db, role, name } => {
            let Some(role) = Role::parse(&role) else {
                bail!("--role must be read, submit or worker, got {role:?}");
            };
            if let Some(n) = &name
                && (n.trim().is_empty()
                    || n.chars().count() > MAX_NAME
                    || n.chars().any(char::is_control))
            {
                bail!("--name must be 1 to {MAX_NAME} printable characters");
            }
            let db = Db::open(&db).await?;
            let mut conn = db.writer.acquire().await?;
            let name = match name {
                Some(n) => n,
                None => {
                    let n = store::tokens::list_tokens(&mut conn).await?.len() + 1;
                    format!("{}-{n}", role.as_str())
                }
            };
            let secret = generate_token();
            store::tokens::insert_token(
                &mut conn,
                &name,
                role.as_str(),
                &hash_token(&secret),
                now_ms(),
            )
            .await
            .map_err(|e| match e {
                sqlx::Error::Database(d) if d.is_unique_violation() => {
                    anyhow::anyhow!("a token named {name:?} exists already; pick another --name")
                }
                other => anyhow::Error::new(other).context("storing the token"),
            })?;
            drop(conn);
            db.close().await;
            writeln!(
                out,
                "created token {name:?} with role {}; it is shown only now:",
                role.as_str()
            )?;
            writeln!(out, "{secret}")?;
        }
        TokenCommand::Import {
            db,
            role,
            name,
            from_file,
        } => {
            let Some(role) = Role::parse(&role) else {
                bail!("--role must be read, submit or worker, got {role:?}");
            };
            let secret = raftsweep_api::token::resolve(None, Some(&from_file))
                .map_err(|e| anyhow::anyhow!(e))?
                .unwrap_or_default();
            if secret.chars().count() < 32 {
                bail!(
                    "--from-file {}: the secret must have at least 32 characters \
                     (e.g. `openssl rand -hex 32`)",
                    from_file.display()
                );
            }
            let db = Db::open(&db).await?;
            let mut conn = db.writer.acquire().await?;
            let hash = hash_token(&secret);
            let existing = store::tokens::find_active(&mut conn, &hash).await?;
            let imported = match existing {
                Some((n, r)) if n == name && r == role.as_str() => false,
                Some((n, _)) => bail!("this secret is already the token {n:?}"),
                None => {
                    store::tokens::insert_token(&mut conn, &name, role.as_str(), &hash, now_ms())
                        .await
                        .map_err(|e| match e {
                            sqlx::Error::Database(d) if d.is_unique_violation() => anyhow::anyhow!(
                                "a token named {name:?} exists with another secret; revoke it first"
                            ),
                            other => anyhow::Error::new(other).context("storing the token"),
                        })?;
                    true
                }
            };
            drop(conn);
            db.close().await;
            if imported {
                writeln!(out, "imported token {name:?} with role {}", role.as_str())?;
            } else {
                writeln!(out, "token {name:?} is already there")?;
            }
        }
        TokenCommand::List { db } => {
            let db = Db::open(&db).await?;
            let mut conn = db.reader.acquire().await?;
            let rows = store::tokens::list_tokens(&mut conn).await?;
            drop(conn);
            db.close().await;
            writeln!(
                out,
                "{:<24} {:<7} {:<25} revoked",
                "name", "role", "created"
            )?;
            for r in rows {
                writeln!(
                    out,
                    "{:<24} {:<7} {:<25} {}",
                    r.name,
                    r.role,
                    rfc3339(r.created_at_ms),
                    r.revoked_at_ms.map(rfc3339).unwrap_or_else(|| "-".into())
                )?;
            }
        }
        TokenCommand::Revoke { db, name } => {
            let db = Db::open(&db).await?;
            let mut conn = db.writer.acquire().await?;
            let revoked = store::tokens::revoke_token(&mut conn, &name, now_ms())
                .await
                .context("revoking the token")?;
            drop(conn);
            db.close().await;
            if !revoked {
                bail!("no unrevoked token named {name:?} (see `raftsweep-server token list`)");
            }
            writeln!(out, "revoked token {name:?}")?;
        }
    }
    Ok(())
}
