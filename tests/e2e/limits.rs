//! Clients that hold the server's resources without using them: downloads nobody reads,
//! half-sent requests, idle keep-alive sockets. Each test checks that workers and other
//! readers are served meanwhile and that the held resources come back.

use crate::helpers::*;
use raftsweep_api::Client;
use raftsweep_api::types::RegisterWorker;
use serde_json::json;
use std::time::{Duration, Instant};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpSocket, TcpStream};

/// The server's header-read (and idle) timeout, `connections::HEADER_READ_TIMEOUT`.
const HEADER_TIMEOUT: Duration = Duration::from_secs(10);

/// A socket to `base` from the loopback address `from` (127.0.0.x: one client address
/// per x), with a small receive buffer so a download that is not read stalls soon.
async fn connect_from(base: &str, from: &str) -> TcpStream {
    let addr: std::net::SocketAddr = base.trim_start_matches("http://").parse().unwrap();
    let socket = TcpSocket::new_v4().unwrap();
    socket.set_recv_buffer_size(4096).unwrap();
    socket.bind(format!("{from}:0").parse().unwrap()).unwrap();
    socket.connect(addr).await.unwrap()
}

/// Sends a GET of `path` and returns the socket unread, with the status line.
async fn stalled_get(base: &str, from: &str, path: &str) -> (TcpStream, String) {
    let mut s = connect_from(base, from).await;
    let req = format!("GET {path} HTTP/1.1\r\nHost: x\r\n\r\n");
    s.write_all(req.as_bytes()).await.unwrap();
    let mut head = [0u8; 12];
    s.read_exact(&mut head).await.unwrap();
    (s, String::from_utf8_lossy(&head).to_string())
}

/// `f` must answer within `within`.
async fn answers_within<T, F: std::future::Future<Output = T>>(
    what: &str,
    within: Duration,
    f: F,
) -> T {
    let started = Instant::now();
    let r = tokio::time::timeout(within, f)
        .await
        .unwrap_or_else(|_| panic!("{what} did not answer within {within:?}"));
    eprintln!("{what}: {:.0} ms", started.elapsed().as_secs_f64() * 1e3);
    r
}

#[tokio::test]
async fn downloads_nobody_reads_starve_no_other_request_and_are_dropped() {
    let dir = tempfile::tempdir().unwrap();
    let server = spawn_server(dir.path(), ServerOptions::default());
    let c: &Client = &server.client;
    let sweep = c
        .create_sweep(
            &json!({
                "name": "stalled downloads",
                "composition": "1:1:15",
                "eta_lo_pa_s_m": [1e-8, 2e-8],
                "seeds": {"count": 4, "start": 1},
                "solver": {"model": "ch", "level": 2, "t_final_s": 1999, "output_every_s": 1}
            }),
            None,
        )
        .await
        .unwrap();
    let rows = raftsweep_e2e::loadgen::csv::fill_with_synthetic_samples(c, 2000, 1000, 2)
        .await
        .unwrap();
    assert_eq!(rows, 8 * 2000);
    let path = format!("/api/v1/sweeps/{}/timeseries.csv", sweep.id);

    // Four downloads from two client addresses, never read: all the export connections.
    let mut stalled = Vec::new();
    for from in ["127.0.0.2", "127.0.0.2", "127.0.0.3", "127.0.0.3"] {
        let (s, status) = stalled_get(&server.address, from, &path).await;
        assert!(status.ends_with("200"), "{status}");
        stalled.push(s);
    }
    // A third from one address is refused at once, with a reason and a time to wait.
    let (_s, status) = stalled_get(&server.address, "127.0.0.2", &path).await;
    assert!(status.ends_with("429"), "{status}");
    tokio::time::sleep(Duration::from_secs(1)).await;

    // Everyone else is served: views, statistics, health, the dashboard, workers.
    let quick = Duration::from_secs(5);
    answers_within("list sweeps", quick, c.list_sweeps(None, 10))
        .await
        .unwrap();
    answers_within("stats", quick, c.stats(sweep.id))
        .await
        .unwrap();
    let (status, _, _) = answers_within(
        "readyz",
        quick,
        raw_http(&server.address, "GET", "/readyz", ""),
    )
    .await;
    assert_eq!(status, 200);
    let (status, _, _) = answers_within(
        "the dashboard page",
        quick,
        raw_http(&server.address, "GET", &format!("/sweeps/{}", sweep.id), ""),
    )
    .await;
    assert_eq!(status, 200);
    let reg = RegisterWorker {
        name: "beside-the-downloads".into(),
        host: "test".into(),
        concurrency: 1,
        version: "test".into(),
    };
    answers_within("worker registration", quick, c.register(&reg))
        .await
        .unwrap();

    // A client that reads nothing for the stall time loses its download, and its
    // address may download again.
    tokio::time::sleep(Duration::from_secs(33)).await;
    let text = answers_within(
        "a download after the stalled ones were dropped",
        Duration::from_secs(30),
        async {
            c.download(sweep.id, raftsweep_api::client::Download::Timeseries)
                .await
                .unwrap()
                .text()
                .await
                .unwrap()
        },
    )
    .await;
    assert_eq!(text.lines().count(), 1 + 8 * 2000);
    let log = server.logs();
    assert!(log.contains("export abandoned by the client"), "{log}");
    drop(stalled);
}

#[tokio::test]
async fn half_sent_requests_and_idle_sockets_are_closed_and_workers_get_through() {
    let dir = tempfile::tempdir().unwrap();
    let server = spawn_server(dir.path(), ServerOptions::default());
    let addr = server.address.trim_start_matches("http://").to_string();
    // 1,100 sockets that send half a request head and wait: more than the server's
    // 1,000 connection slots.
    let started = Instant::now();
    let mut half = Vec::new();
    for _ in 0..1100 {
        let mut s = TcpStream::connect(&addr).await.unwrap();
        s.write_all(b"GET /api/v1/sweeps HTTP/1.1\r\nHost: x\r\n")
            .await
            .unwrap();
        half.push(s);
    }
    // An idle keep-alive socket after one whole request.
    let mut idle = TcpStream::connect(&addr).await.unwrap();
    idle.write_all(b"GET /healthz HTTP/1.1\r\nHost: x\r\n\r\n")
        .await
        .unwrap();
    let mut buf = vec![0u8; 4096];
    let n = idle.read(&mut buf).await.unwrap();
    assert!(String::from_utf8_lossy(&buf[..n]).starts_with("HTTP/1.1 200"));
    let idle_since = Instant::now();

    // A worker still registers and lists (it may wait for a slot to free).
    let worker = Client::new(&server.address).unwrap();
    let reg = RegisterWorker {
        name: "behind-the-slowloris".into(),
        host: "test".into(),
        concurrency: 1,
        version: "test".into(),
    };
    answers_within(
        "worker registration behind 1,100 half-open sockets",
        Duration::from_secs(30),
        worker.register(&reg),
    )
    .await
    .unwrap();

    // Every half-sent request is closed (EOF or reset), the accepted ones within the
    // header timeout, the rest once a slot freed and their own timeout ran.
    let mut closed_at = Vec::new();
    for s in &mut half {
        let mut b = [0u8; 256];
        let r = tokio::time::timeout(Duration::from_secs(40), s.read(&mut b)).await;
        let closed = match r {
            Ok(Ok(0)) | Ok(Err(_)) => true,
            // A 408 reply before the close is a close too.
            Ok(Ok(_)) => true,
            Err(_) => false,
        };
        assert!(closed, "a half-sent request stayed open for 40 s");
        closed_at.push(started.elapsed());
    }
    let early = closed_at
        .iter()
        .filter(|t| **t <= HEADER_TIMEOUT + Duration::from_secs(5))
        .count();
    let first = closed_at.iter().min().unwrap();
    eprintln!(
        "half-open sockets: {early} of 1,100 closed within {} s, the first after {:.1} s, \
         the last after {:.1} s",
        HEADER_TIMEOUT.as_secs() + 5,
        first.as_secs_f64(),
        closed_at.iter().max().unwrap().as_secs_f64()
    );
    // Closed by the header timeout, not refused: none before the timeout ran. (How many
    // close within a few seconds of it depends on how busy the machine is, so the upper
    // bound is the 40 s above, not a count.)
    assert!(
        *first >= HEADER_TIMEOUT - Duration::from_secs(1),
        "a half-sent request was closed after {first:?}, before the header timeout"
    );
    let r = tokio::time::timeout(HEADER_TIMEOUT + Duration::from_secs(5), idle.read(&mut buf))
        .await
        .expect("an idle keep-alive socket is closed after the idle timeout");
    assert!(matches!(r, Ok(0) | Err(_)), "{r:?}");
    assert!(idle_since.elapsed() >= HEADER_TIMEOUT - Duration::from_secs(1));
    // And the server is still whole.
    let (status, _, _) = raw_http(&server.address, "GET", "/readyz", "").await;
    assert_eq!(status, 200);
}

#[tokio::test]
async fn a_checkpoint_with_a_bogus_lease_is_refused_before_its_body() {
    let dir = tempfile::tempdir().unwrap();
    let server = spawn_server(dir.path(), ServerOptions::default());
    server
        .client
        .create_sweep(&small_sweep(1, 1, 1, 0.2, 0.1), None)
        .await
        .unwrap();
    let addr = server.address.trim_start_matches("http://").to_string();
    let mut s = TcpStream::connect(&addr).await.unwrap();
    // The head of a 250 MB upload, and no body at all.
    let head = format!(
        "PUT /api/v1/runs/1/checkpoint HTTP/1.1\r\nHost: x\r\n\
         Content-Type: application/octet-stream\r\nContent-Length: 250000000\r\n\
         {}: not-the-lease\r\n{}: {}\r\n{}: 1.0\r\n{}: 0\r\n\r\n",
        raftsweep_api::checkpoint::LEASE_TOKEN_HEADER,
        raftsweep_api::checkpoint::SHA256_HEADER,
        "0".repeat(64),
        raftsweep_api::checkpoint::T_HEADER,
        raftsweep_api::checkpoint::OUTPUTS_HEADER,
    );
    s.write_all(head.as_bytes()).await.unwrap();
    let mut buf = vec![0u8; 4096];
    let n = answers_within(
        "the refusal of a checkpoint with a bogus lease",
        Duration::from_secs(5),
        s.read(&mut buf),
    )
    .await
    .unwrap();
    let reply = String::from_utf8_lossy(&buf[..n]);
    assert!(reply.starts_with("HTTP/1.1 409"), "{reply}");
    assert!(reply.contains("stale-lease"), "{reply}");
}

#[tokio::test]
async fn a_bad_observations_file_gets_a_reply_bounded_whatever_the_sweep() {
    let dir = tempfile::tempdir().unwrap();
    let server = spawn_server(dir.path(), ServerOptions::default());
    // 200 cells, so a reply that listed the valid cells in every row's error would be
    // hundreds of kilobytes.
    let eta: Vec<f64> = (1..=200).map(|i| 1e-9 * f64::from(i)).collect();
    let sweep = server
        .client
        .create_sweep(
            &json!({
                "name": "many cells",
                "composition": "1:1:15",
                "eta_lo_pa_s_m": eta,
                "seeds": {"count": 1},
                "solver": {"model": "ch", "level": 2, "t_final_s": 1}
            }),
            None,
        )
        .await
        .unwrap();
    let mut csv = String::from("t_s,metric,value,cell_id\n");
    for i in 0..40 {
        csv.push_str(&format!("{i},domain_count,3,no-such-cell-{i}\n"));
    }
    let reply = reqwest::Client::new()
        .post(format!(
            "{}/api/v1/sweeps/{}/observations",
            server.address, sweep.id
        ))
        .header("Content-Type", "text/csv")
        .body(csv.clone())
        .send()
        .await
        .unwrap();
    assert_eq!(reply.status().as_u16(), 422);
    let body = reply.bytes().await.unwrap();
    eprintln!(
        "a {}-byte observations file with 40 unknown cells: a {}-byte 422",
        csv.len(),
        body.len()
    );
    assert!(body.len() <= 64 * 1024, "{} bytes", body.len());
    let problem: serde_json::Value = serde_json::from_slice(&body).unwrap();
    let reason = problem["errors"][0]["reason"].as_str().unwrap();
    assert!(reason.ends_with("and 180 more"), "{reason}");
}
