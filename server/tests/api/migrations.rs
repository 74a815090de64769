//! Schema migrations: a database an older server left behind is upgraded on start and
//! keeps serving what it holds.

use crate::helpers::*;
use raftsweep_api::client::Download;
use raftsweep_api::columns;
use raftsweep_server::ServerConfig;
use raftsweep_server::store::MIGRATOR;
use sqlx::pool::PoolConnection;
use sqlx::sqlite::{SqliteConnectOptions, SqlitePoolOptions};
use sqlx::{AssertSqlSafe, Row, Sqlite, SqlitePool};
use std::path::Path;

/// The columns migration 0002 adds to `samples`, with their declared types.
const FLOW_COLUMNS: [(&str, &str); 7] = [
    ("max_speed_um_s", "REAL"),
    ("kinetic_energy", "REAL"),
    ("energy_total", "REAL"),
    ("normal_velocity_l2", "REAL"),
    ("divergence_l2", "REAL"),
    ("stokes_solves", "INTEGER"),
    ("stokes_iters", "INTEGER"),
];

/// `samples`' columns: name, declared type, NOT NULL, default.
async fn samples_table(pool: &SqlitePool) -> Vec<(String, String, bool, Option<String>)> {
    sqlx::query("SELECT name, type, \"notnull\", dflt_value FROM pragma_table_info('samples')")
        .fetch_all(pool)
        .await
        .unwrap()
        .iter()
        .map(|r| {
            (
                r.get::<String, _>(0),
                r.get::<String, _>(1),
                r.get::<bool, _>(2),
                r.get::<Option<String>, _>(3),
            )
        })
        .collect()
}

async fn latest_migration(pool: &SqlitePool) -> i64 {
    sqlx::query_scalar("SELECT MAX(version) FROM _sqlx_migrations")
        .fetch_one(pool)
        .await
        .unwrap()
}

#[tokio::test]
async fn a_database_at_migration_0001_with_samples_is_upgraded_on_start_and_still_serves_them() {
    // Rows as the server writes them: a sweep, a worker, a running run with three samples.
    let app = spawn_app().await;
    let sweep = app.create(&one_run_spec()).await;
    let worker = app.register("w").await;
    let lease = app.claim(worker).await.unwrap();
    let samples = three_samples([3.0, 2.0, 1.0]);
    app.upload(&lease, samples.clone()).await.unwrap();
    let current_db = app.state.config.db.clone();
    let dir = app.stop().await;

    // The same rows in a database created with migration 0001 only, as a server from
    // before 0002 left it: the samples have 0001's sixteen columns.
    let old_db = dir.path().join("old.db");
    let pool = old_database(&old_db, 1).await;
    assert_eq!(latest_migration(&pool).await, 1);
    assert_eq!(samples_table(&pool).await.len(), 16);
    let mut conn = attach_src(&pool, &current_db).await;
    for copy in [
        "INSERT INTO workers
         SELECT id, name, host, concurrency, version, registered_at_ms, last_seen_at_ms
         FROM src.workers",
        "INSERT INTO sweeps
         SELECT id, name, state, spec_json, normalized_json, idempotency_key, request_hash,
                priority, max_attempts, created_at_ms, updated_at_ms
         FROM src.sweeps",
        "INSERT INTO cells
         SELECT id, sweep_id, cell_key, position, eta_lo_pa_s_m, eta_ld_pa_s_m,
                line_tension_pn, cell_json
         FROM src.cells",
        // Before 0007 every run kept its own copy of its cell's configuration.
        "INSERT INTO runs
         SELECT r.id, r.sweep_id, r.cell_id, r.seed, r.state, r.priority,
                json_set(json_extract(c.cell_json, '$.solver'), '$.seed', r.seed),
                r.attempts_used, r.max_attempts, r.current_attempt, r.lease_token,
                r.lease_expires_at_ms, r.worker_id, r.not_before_ms, r.t_s, r.t_final_s,
                r.steps, r.wall_s, r.error, r.summary_json, r.created_at_ms, r.started_at_ms,
                r.finished_at_ms
         FROM src.runs r JOIN src.cells c ON c.id = r.cell_id",
        "INSERT INTO attempts
         SELECT run_id, attempt, worker_id, started_at_ms, ended_at_ms, outcome, error_class,
                error
         FROM src.attempts",
        "INSERT INTO samples
         SELECT run_id, attempt, output_index, t_s, dt_s, step, rejected_steps,
                area_fraction, perimeter_r, isoline_length_r, domains_lo, domains_ld,
                domain_count, energy_ch, krylov_iters, wall_s
         FROM src.samples",
    ] {
        sqlx::query(copy).execute(&mut *conn).await.unwrap();
    }
    let copied: i64 = sqlx::query_scalar("SELECT COUNT(*) FROM samples")
        .fetch_one(&mut *conn)
        .await
        .unwrap();
    assert_eq!(copied, 3);
    detach_and_close(conn, pool).await;

    // A server on the old file applies 0002 (and every later one) before it serves.
    let app = spawn_on(ServerConfig::for_tests(&old_db), dir).await;
    let db = &app.state.db.reader;
    let embedded = raftsweep_server::store::MIGRATOR.iter().count() as i64;
    assert!(embedded >= 3);
    assert_eq!(latest_migration(db).await, embedded);
    let table = samples_table(db).await;
    assert_eq!(table.len(), 16 + FLOW_COLUMNS.len());
    for ((name, ty), col) in FLOW_COLUMNS.iter().zip(&table[16..]) {
        assert_eq!(
            (col.0.as_str(), col.1.as_str(), col.2, col.3.as_deref()),
            (*name, *ty, true, Some("0")),
        );
    }

    // Every stored cell got its identity on start: the one a new sweep's cell gets.
    let identities: Vec<String> = sqlx::query_scalar("SELECT identity FROM cells")
        .fetch_all(db)
        .await
        .unwrap();
    let stats = app.client.stats(sweep.id).await.unwrap();
    assert_eq!(identities, [stats.cells[0].identity.clone()]);
    let again = app.create(&one_run_spec()).await;
    let again = app.client.stats(again.id).await.unwrap();
    assert_eq!(again.cells[0].identity, identities[0]);

    // The old samples come back unchanged, the new fields as 0, in JSON …
    let ts = app.client.timeseries(lease.run_id).await.unwrap();
    assert_eq!(ts.samples, samples);
    let (status, json) = app
        .get_json(&format!("/runs/{}/timeseries", lease.run_id))
        .await;
    assert_eq!(status, 200);
    for s in json["samples"].as_array().unwrap() {
        for (name, _) in FLOW_COLUMNS {
            assert_eq!(s[name].as_f64(), Some(0.0), "{name} in {s}");
        }
    }
    // … in timeseries.csv …
    let text = app
        .client
        .download_text(sweep.id, Download::Timeseries)
        .await
        .unwrap();
    let mut r = csv::Reader::from_reader(text.as_bytes());
    let header: Vec<String> = r.headers().unwrap().iter().map(String::from).collect();
    assert_eq!(header, columns::timeseries_header());
    let rows: Vec<csv::StringRecord> = r.records().map(Result::unwrap).collect();
    assert_eq!(rows.len(), 3);
    let col = |name: &str| header.iter().position(|h| h == name).unwrap();
    for (row, e) in rows.iter().zip(["3", "2", "1"]) {
        assert_eq!(&row[col("energy_ch")], e);
        for (name, _) in FLOW_COLUMNS {
            assert_eq!(&row[col(name)], "0", "{name}");
        }
    }
    // … and in the statistics.
    let stats = app.client.stats(sweep.id).await.unwrap();
    let p = &stats.cells[0].points[0];
    assert_eq!(p.metrics["energy_ch"].mean, 3.0);
    for (name, _) in FLOW_COLUMNS {
        assert_eq!(p.metrics[name].mean, 0.0, "{name}");
    }
}

/// The rows of the current database at `src` written into a new database at `dst`
/// created with migrations up to 0006, as a server from before 0007 left them: each
/// run with its own copy of its configuration (its cell's, with its seed), edited by
/// `edit_config` (an SQL expression over `cfg`).
async fn copy_into_0006(src: &Path, dst: &Path, edit_config: &str) {
    let pool = old_database(dst, 6).await;
    let mut conn = attach_src(&pool, src).await;
    for table in ["tokens", "workers", "sweeps", "cells"] {
        copy_table(&mut conn, table).await;
    }
    let columns: Vec<String> = sqlx::query_scalar("SELECT name FROM pragma_table_info('runs')")
        .fetch_all(&mut *conn)
        .await
        .unwrap();
    let kept: Vec<&str> = columns
        .iter()
        .map(String::as_str)
        .filter(|c| *c != "config_json")
        .collect();
    let copy = format!(
        "INSERT INTO runs ({cols}, config_json)
         SELECT {cols}, {edit_config}
         FROM (SELECT r.*, json_set(json_extract(c.cell_json, '$.solver'), '$.seed', r.seed) AS cfg
               FROM src.runs r JOIN src.cells c ON c.id = r.cell_id)",
        cols = kept.join(", "),
    );
    sqlx::query(AssertSqlSafe(copy))
        .execute(&mut *conn)
        .await
        .unwrap();
    for table in ["attempts", "samples"] {
        copy_table(&mut conn, table).await;
    }
    detach_and_close(conn, pool).await;
}

/// One connection to the database at `path` (`create`: a new file, foreign keys on).
async fn connect(path: &Path, create: bool) -> SqlitePool {
    SqlitePoolOptions::new()
        .max_connections(1)
        .connect_with(
            SqliteConnectOptions::new()
                .filename(path)
                .create_if_missing(create)
                .foreign_keys(true),
        )
        .await
        .unwrap()
}

async fn open(path: &Path) -> SqlitePool {
    connect(path, false).await
}

/// A new database at `path` with the migrations up to `version` only, as a server of
/// that time created it.
async fn old_database(path: &Path, version: i64) -> SqlitePool {
    let pool = connect(path, true).await;
    MIGRATOR.run_to(version, &pool).await.unwrap();
    pool
}

/// The pool's connection, with the current database at `src` attached as `src` for
/// copying rows across.
async fn attach_src(pool: &SqlitePool, src: &Path) -> PoolConnection<Sqlite> {
    let mut conn = pool.acquire().await.unwrap();
    sqlx::query("ATTACH DATABASE ?1 AS src")
        .bind(src.to_str().unwrap())
        .execute(&mut *conn)
        .await
        .unwrap();
    conn
}

/// Copies `table` of the attached current database into the old one: the columns the
/// old table has (later migrations add columns the old schema does not know).
async fn copy_table(conn: &mut PoolConnection<Sqlite>, table: &str) {
    let columns: Vec<String> = sqlx::query_scalar(AssertSqlSafe(format!(
        "SELECT name FROM pragma_table_info('{table}')"
    )))
    .fetch_all(&mut **conn)
    .await
    .unwrap();
    let cols = columns.join(", ");
    sqlx::query(AssertSqlSafe(format!(
        "INSERT INTO {table} ({cols}) SELECT {cols} FROM src.{table}"
    )))
    .execute(&mut **conn)
    .await
    .unwrap();
}

async fn detach_and_close(mut conn: PoolConnection<Sqlite>, pool: SqlitePool) {
    sqlx::query("DETACH DATABASE src")
        .execute(&mut *conn)
        .await
        .unwrap();
    drop(conn);
    pool.close().await;
}

#[tokio::test]
async fn runs_of_a_database_with_per_run_configurations_execute_their_cells_configuration_after_the_upgrade()
 {
    let app = spawn_app().await;
    let sweep = app.create(&one_run_spec()).await;
    let current_db = app.state.config.db.clone();
    let dir = app.stop().await;
    let old_db = dir.path().join("old.db");
    copy_into_0006(&current_db, &old_db, "cfg").await;
    let pool = open(&old_db).await;
    let stored: String = sqlx::query_scalar("SELECT config_json FROM runs")
        .fetch_one(&pool)
        .await
        .unwrap();
    pool.close().await;

    let app = spawn_on(ServerConfig::for_tests(&old_db), dir).await;
    let db = &app.state.db.reader;
    let embedded = MIGRATOR.iter().count() as i64;
    assert_eq!(latest_migration(db).await, embedded);
    let runs_columns: Vec<String> =
        sqlx::query_scalar("SELECT name FROM pragma_table_info('runs')")
            .fetch_all(db)
            .await
            .unwrap();
    assert!(!runs_columns.iter().any(|c| c == "config_json"));
    // The claim hands out exactly the configuration the run had stored.
    let worker = app.register("w").await;
    let lease = app.claim(worker).await.unwrap();
    assert_eq!(lease.sweep_id, sweep.id);
    let stored: raftsweep_api::RunConfig = serde_json::from_str(&stored).unwrap();
    assert_eq!(lease.config, stored);
    let view = app.client.run(lease.run_id).await.unwrap();
    assert_eq!(view.config, stored);
}

#[tokio::test]
async fn a_run_whose_stored_configuration_differs_from_its_cell_stops_the_upgrade_and_keeps_the_database()
 {
    let app = spawn_app().await;
    app.create(&one_run_spec()).await;
    let current_db = app.state.config.db.clone();
    let dir = app.stop().await;
    let old_db = dir.path().join("old.db");
    copy_into_0006(&current_db, &old_db, "json_set(cfg, '$.t_final_s', 7.5)").await;

    let err = match raftsweep_server::Application::build(ServerConfig::for_tests(&old_db)).await {
        Ok(_) => panic!("the server started on a database it cannot upgrade safely"),
        Err(e) => format!("{e:#}"),
    };
    assert!(
        err.contains("every_run_config_equals_its_cells_solver_but_for_the_seed"),
        "{err}"
    );
    let pool = open(&old_db).await;
    assert_eq!(latest_migration(&pool).await, 6);
    let kept: f64 = sqlx::query_scalar("SELECT json_extract(config_json, '$.t_final_s') FROM runs")
        .fetch_one(&pool)
        .await
        .unwrap();
    assert_eq!(kept, 7.5);
    drop(dir);
}

#[tokio::test]
async fn a_checkpoint_stored_in_the_database_before_0011_is_still_served_and_replaced_by_a_file() {
    let app = spawn_app().await;
    app.create(&one_run_spec()).await;
    let worker = app.register("w").await;
    let lease = app.claim(worker).await.unwrap();
    app.upload(&lease, counted_samples(&[4, 3])).await.unwrap();
    let current_db = app.state.config.db.clone();
    let dir = app.stop().await;

    // The same rows in a database at 0010, with the checkpoint's bytes in its row.
    let old_db = dir.path().join("old.db");
    let pool = old_database(&old_db, 10).await;
    let mut conn = attach_src(&pool, &current_db).await;
    for table in [
        "tokens", "workers", "sweeps", "cells", "runs", "attempts", "samples",
    ] {
        copy_table(&mut conn, table).await;
    }
    let old_bytes = b"a checkpoint from before the move".to_vec();
    let old_sha = raftsweep_api::checkpoint::sha256_hex(&old_bytes);
    sqlx::query(
        "INSERT INTO checkpoints (run_id, attempt, t_s, outputs, sha256, size_bytes, data,
                                  created_at_ms)
         VALUES (?1, 1, 0.5, 2, ?2, ?3, ?4, 0)",
    )
    .bind(lease.run_id)
    .bind(&old_sha)
    .bind(old_bytes.len() as i64)
    .bind(&old_bytes)
    .execute(&mut *conn)
    .await
    .unwrap();
    detach_and_close(conn, pool).await;

    let app = spawn_on(ServerConfig::for_tests(&old_db), dir).await;
    assert_eq!(
        latest_migration(&app.state.db.reader).await,
        MIGRATOR.iter().count() as i64
    );
    let (got, sha) = app
        .client
        .download_checkpoint(lease.run_id, &lease.lease_token)
        .await
        .unwrap();
    assert_eq!((got, sha), (old_bytes, old_sha));

    // The next upload goes to a file and the bytes leave the row.
    let new_bytes = vec![9u8; 1000];
    app.client
        .upload_checkpoint(
            lease.run_id,
            &raftsweep_api::types::CheckpointUpload {
                lease_token: lease.lease_token.clone(),
                t_s: 0.7,
                outputs: 2,
            },
            new_bytes.clone(),
        )
        .await
        .unwrap();
    let (file, inline): (Option<String>, Option<Vec<u8>>) =
        sqlx::query_as("SELECT file, data FROM checkpoints")
            .fetch_one(&app.state.db.reader)
            .await
            .unwrap();
    assert_eq!(inline, None);
    let file = file.expect("a file");
    let on_disk = std::fs::read(app.state.db.checkpoints.dir().join(file)).unwrap();
    assert_eq!(on_disk, new_bytes);
}

#[tokio::test]
async fn a_calibration_stored_before_0015_keeps_its_points_sweeps_and_is_scored_after_the_upgrade()
{
    // A one-composition calibration with one point queued, as a server at 0014 stored it.
    let app = spawn_app().await;
    let spec = serde_json::json!({
        "base": {"composition": "1:1:15", "eta_lo_pa_s_m": [1e-8],
                 "solver": {"model": "ch", "level": 2, "t_final_s": 1, "output_every_s": 0.5}},
        "free": [{"param": "diffusivity_cm2_s", "min": 1e-6, "max": 1e-4}],
        "seeds_per_point": 3,
        "budget": {"points": 1},
        "batch": 1,
        "target": {"observations": [{"t_s": 1, "value": 4}]}
    });
    let cal = app.client.create_calibration(&spec).await.unwrap();
    let sweep = cal.points[0].sweep_id;
    let current_db = app.state.config.db.clone();
    let dir = app.stop().await;
    let old_db = dir.path().join("old.db");
    let pool = old_database(&old_db, 14).await;
    let mut conn = attach_src(&pool, &current_db).await;
    for table in [
        "tokens",
        "workers",
        "sweeps",
        "cells",
        "runs",
        "attempts",
        "samples",
        "calibrations",
        "calibration_points",
    ] {
        copy_table(&mut conn, table).await;
    }
    detach_and_close(conn, pool).await;

    let app = spawn_on(ServerConfig::for_tests(&old_db), dir).await;
    let v = app.client.calibration(cal.id).await.unwrap();
    assert_eq!(
        (v.points[0].sweep_id, v.points[0].sweep_ids.clone()),
        (sweep, vec![sweep])
    );
    let back = app.client.sweep(sweep).await.unwrap().calibration.unwrap();
    assert_eq!((back.calibration_id, back.point), (cal.id, 1));
    // Its runs done, the point is scored as before: every seed at 4 domains, J = 0.
    let worker = app.register("w").await;
    for _ in 0..3 {
        let lease = app.claim(worker).await.unwrap();
        app.upload(&lease, counted_samples(&[9, 6, 4]))
            .await
            .unwrap();
        app.complete(&lease, 3).await;
    }
    raftsweep_server::queries::calibration::advance(&app.state, cal.id)
        .await
        .unwrap();
    let v = app.client.calibration(cal.id).await.unwrap();
    assert_eq!(
        (v.points[0].state.as_str(), v.points[0].objective),
        ("evaluated", Some(0.0))
    );
}
