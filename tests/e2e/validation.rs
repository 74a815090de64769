//! Bad input is refused whole, with every bad field named.

use crate::helpers::*;
use raftsweep_api::ClientError;

#[tokio::test]
async fn an_invalid_spec_gets_422_naming_each_bad_field_and_creates_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let server = spawn_server(dir.path(), ServerOptions::default());
    let doc = serde_json::json!({
        "composition": "1:1:15", "temperature_c": 40,
        "eta_lo_pa_s_m": {"min": -1, "max": 5e-8, "steps": 2},
        "seeds": {"count": 0}, "solver": {"level": 12, "seed": 4}
    });
    let err = server.client.create_sweep(&doc, None).await.unwrap_err();
    let ClientError::Problem(p) = err else {
        panic!("expected a problem document, got {err:?}")
    };
    assert_eq!(p.status, 422);
    let fields: Vec<&str> = p.errors.iter().map(|e| e.field.as_str()).collect();
    for f in [
        "/temperature_c",
        "/eta_lo_pa_s_m/min",
        "/seeds/count",
        "/solver/level",
        "/solver/seed",
    ] {
        assert!(fields.contains(&f), "{f} not in {fields:?}");
    }
    let page = server.client.list_sweeps(None, 10).await.unwrap();
    assert!(page.items.is_empty());

    // The raw reply really is application/problem+json.
    let resp = raw_http(
        &server.address,
        "POST",
        "/api/v1/sweeps",
        "{\"composition\": 7}",
    )
    .await;
    assert_eq!(resp.0, 422);
    assert!(resp.1.starts_with("application/problem+json"), "{}", resp.1);
    let malformed = raw_http(&server.address, "POST", "/api/v1/sweeps", "{not json").await;
    assert!(matches!(malformed.0, 400 | 422), "{malformed:?}");
    assert!(
        malformed.1.starts_with("application/problem+json"),
        "{}",
        malformed.1
    );
}

#[tokio::test]
async fn a_sweep_over_the_size_limit_is_refused_whole() {
    let dir = tempfile::tempdir().unwrap();
    let server = spawn_server(
        dir.path(),
        ServerOptions {
            extra: &["--max-runs-per-sweep", "10"],
            ..Default::default()
        },
    );
    let err = server
        .client
        .create_sweep(&small_sweep(2, 6, 1, 1.0, 0.5), None)
        .await
        .unwrap_err();
    let ClientError::Problem(p) = err else {
        panic!("{err:?}")
    };
    assert_eq!(p.status, 422);
    assert_eq!(p.errors.len(), 1);
    assert!(
        p.errors[0].reason.contains("12 runs"),
        "{}",
        p.errors[0].reason
    );
    assert!(
        server
            .client
            .list_sweeps(None, 10)
            .await
            .unwrap()
            .items
            .is_empty()
    );
}

#[tokio::test]
async fn the_same_idempotency_key_returns_the_same_sweep() {
    let dir = tempfile::tempdir().unwrap();
    let server = spawn_server(dir.path(), ServerOptions::default());
    let doc = small_sweep(1, 2, 1, 1.0, 0.5);
    let a = server.client.create_sweep(&doc, Some("k-1")).await.unwrap();
    let b = server.client.create_sweep(&doc, Some("k-1")).await.unwrap();
    assert_eq!(a.id, b.id);
    assert_eq!(
        server
            .client
            .list_sweeps(None, 10)
            .await
            .unwrap()
            .items
            .len(),
        1
    );
    let other = small_sweep(1, 3, 1, 1.0, 0.5);
    let err = server
        .client
        .create_sweep(&other, Some("k-1"))
        .await
        .unwrap_err();
    assert_eq!(err.status(), Some(422), "{err}");
}
