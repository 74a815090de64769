//! `tokens`: bearer tokens by the SHA-256 of their secret (the secret is never stored).

use sqlx::SqliteConnection;

/// A stored token as `token list` shows it.
#[derive(Clone, Debug, sqlx::FromRow)]
pub struct TokenRow {
    pub id: i64,
    pub name: String,
    pub role: String,
    pub created_at_ms: i64,
    pub revoked_at_ms: Option<i64>,
}

/// Stores a token; its id. A name already taken is a unique-constraint error.
pub async fn insert_token(
    conn: &mut SqliteConnection,
    name: &str,
    role: &str,
    hash: &str,
    now_ms: i64,
) -> sqlx::Result<i64> {
    sqlx::query_scalar(
        "INSERT INTO tokens (name, role, hash, created_at_ms) VALUES (?1, ?2, ?3, ?4)
         RETURNING id",
    )
    .bind(name)
    .bind(role)
    .bind(hash)
    .bind(now_ms)
    .fetch_one(conn)
    .await
}

/// Name and role of the unrevoked token with this hash.
pub async fn find_active(
    conn: &mut SqliteConnection,
    hash: &str,
) -> sqlx::Result<Option<(String, String)>> {
    sqlx::query_as("SELECT name, role FROM tokens WHERE hash = ?1 AND revoked_at_ms IS NULL")
        .bind(hash)
        .fetch_optional(conn)
        .await
}

/// Whether any unrevoked token exists (then every request needs one).
pub async fn any_active(conn: &mut SqliteConnection) -> sqlx::Result<bool> {
    sqlx::query_scalar("SELECT EXISTS (SELECT 1 FROM tokens WHERE revoked_at_ms IS NULL)")
        .fetch_one(conn)
        .await
}

/// Whether any token was ever stored, revoked or not: once tokens are configured,
/// revoking the last one locks the server rather than opening it.
pub async fn any_ever(conn: &mut SqliteConnection) -> sqlx::Result<bool> {
    sqlx::query_scalar("SELECT EXISTS (SELECT 1 FROM tokens)")
        .fetch_one(conn)
        .await
}

/// Every token, oldest first.
pub async fn list_tokens(conn: &mut SqliteConnection) -> sqlx::Result<Vec<TokenRow>> {
    sqlx::query_as("SELECT id, name, role, created_at_ms, revoked_at_ms FROM tokens ORDER BY id")
        .fetch_all(conn)
        .await
}

/// Revokes the token named `name`; whether an unrevoked one was found.
pub async fn revoke_token(
    conn: &mut SqliteConnection,
    name: &str,
    now_ms: i64,
) -> sqlx::Result<bool> {
    let r = sqlx::query(
        "UPDATE tokens SET revoked_at_ms = ?2 WHERE name = ?1 AND revoked_at_ms IS NULL",
    )
    .bind(name)
    .bind(now_ms)
    .execute(conn)
    .await?;
    Ok(r.rows_affected() == 1)
}

/// The token name that registered worker `id` (`None`: registered without tokens).
pub async fn worker_owner(
    conn: &mut SqliteConnection,
    worker_id: i64,
) -> sqlx::Result<Option<Option<String>>> {
    sqlx::query_scalar("SELECT token_name FROM workers WHERE id = ?1")
        .bind(worker_id)
        .fetch_optional(conn)
        .await
}
