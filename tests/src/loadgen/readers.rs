//! Reading clients beside the workers: each is a client of its own, from a loopback
//! address of its own (127.0.0.2, .3, …, as distinct machines would be), looping over
//! what a person at the dashboard and a script fetch: the statistics of one metric, the
//! sweep list, the dashboard page, and `timeseries.csv` read to the end.

use super::stats::{Errors, Latencies, LatencySummary};
use serde::Serialize;
use std::net::{IpAddr, Ipv4Addr};
use std::time::Duration;
use tokio::time::Instant;

/// What the readers saw.
#[derive(Clone, Debug, Serialize)]
pub struct ReaderResult {
    pub readers: usize,
    pub reads: u64,
    pub read: LatencySummary,
    /// Replies by class: 2xx, 429 (a client's download limit), 503 (busy, with
    /// Retry-After), any other 5xx, anything else.
    pub ok: u64,
    pub too_many: u64,
    pub unavailable: u64,
    pub server_errors: u64,
    pub other: u64,
    pub errors: Errors,
}

#[derive(Default)]
struct Tally {
    read: Latencies,
    ok: u64,
    too_many: u64,
    unavailable: u64,
    server_errors: u64,
    other: u64,
    errors: Errors,
}

/// The loopback address of reader `i` (127.0.0.2 onwards, 250 distinct).
fn address_of(i: usize) -> IpAddr {
    IpAddr::V4(Ipv4Addr::new(127, 0, (i / 250) as u8, 2 + (i % 250) as u8))
}

/// Runs `n` readers against `base` on sweep `sweep_id` until `until`.
pub async fn run(base: &str, n: usize, sweep_id: i64, until: Instant) -> ReaderResult {
    let mut tasks = Vec::with_capacity(n);
    for i in 0..n {
        let base = base.to_string();
        tasks.push(tokio::spawn(async move {
            read_until(i, &base, sweep_id, until).await
        }));
    }
    let mut total = Tally::default();
    for t in tasks {
        match t.await {
            Ok(t) => {
                total.read.extend(t.read);
                total.ok += t.ok;
                total.too_many += t.too_many;
                total.unavailable += t.unavailable;
                total.server_errors += t.server_errors;
                total.other += t.other;
                total.errors.extend(t.errors);
            }
            Err(e) => total.errors.record(format!("a reader panicked: {e}")),
        }
    }
    ReaderResult {
        readers: n,
        reads: total.read.len() as u64,
        read: total.read.summary(),
        ok: total.ok,
        too_many: total.too_many,
        unavailable: total.unavailable,
        server_errors: total.server_errors,
        other: total.other,
        errors: total.errors,
    }
}

async fn read_until(i: usize, base: &str, sweep_id: i64, until: Instant) -> Tally {
    let mut tally = Tally::default();
    let http = match reqwest::Client::builder()
        .local_address(address_of(i))
        .timeout(Duration::from_secs(120))
        .build()
    {
        Ok(c) => c,
        Err(e) => {
            tally.errors.record(format!("building reader {i}: {e}"));
            return tally;
        }
    };
    let paths = [
        format!("/api/v1/sweeps/{sweep_id}/stats?metric=domain_count"),
        "/api/v1/sweeps?limit=20".to_string(),
        format!("/sweeps/{sweep_id}"),
        format!("/api/v1/sweeps/{sweep_id}/timeseries.csv"),
    ];
    let mut k = i;
    while Instant::now() < until {
        let path = &paths[k % paths.len()];
        k += 1;
        let t = Instant::now();
        let reply = match http.get(format!("{base}{path}")).send().await {
            Ok(r) => r,
            Err(e) => {
                tally.errors.record(format!("GET {path}: {e}"));
                continue;
            }
        };
        let status = reply.status().as_u16();
        let retry_after = reply
            .headers()
            .get("retry-after")
            .and_then(|v| v.to_str().ok())
            .and_then(|v| v.parse::<u64>().ok());
        if let Err(e) = reply.bytes().await {
            tally
                .errors
                .record(format!("GET {path}: reading the body: {e}"));
            continue;
        }
        tally.read.push(t.elapsed());
        match status {
            200..=299 => tally.ok += 1,
            429 => tally.too_many += 1,
            503 => {
                // Load shed properly (with Retry-After), but still a failed read: the
                // goal under load is no 5xx at all.
                tally.unavailable += 1;
                tally.errors.record(format!("GET {path}: 503"));
            }
            500..=599 => {
                tally.server_errors += 1;
                tally.errors.record(format!("GET {path}: {status}"));
            }
            _ => {
                tally.other += 1;
                tally.errors.record(format!("GET {path}: {status}"));
            }
        }
        if let Some(s) = retry_after.filter(|_| matches!(status, 429 | 503)) {
            tokio::time::sleep(Duration::from_secs(s)).await;
        }
    }
    tally
}
