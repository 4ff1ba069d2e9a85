//! The service's edges under abuse, over real TCP: the connection limit
//! against an idle flood, slow and half-sent requests, a bounded shutdown,
//! files and documents past the point limit, the metrics' label set and
//! forged request ids. Each test runs the real server (the router behind
//! `connections::serve`) on a temporary SQLite file, with its limits
//! lowered so that each bound is reached quickly.

mod common;

use common::Server;
use std::net::SocketAddr;
use std::time::Duration;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;
use velopace::service::connections::ConnectionLimits;
use velopace::service::{Config, Service};

/// Longest any exchange may take before the test calls it a hang.
const HANG: Duration = Duration::from_secs(30);

/// A server on a fresh database with the given limits and body deadline.
async fn start(name: &str, limits: ConnectionLimits, body_deadline: Duration) -> Server {
    start_with(name, limits, |config| Config { body_deadline, ..config }).await
}

/// A server on a fresh database, its configuration changed by `configure`.
async fn start_with(name: &str, limits: ConnectionLimits, configure: impl FnOnce(Config) -> Config) -> Server {
    let database = common::temp_dir(&format!("edges-{name}")).join("velopace.db");
    Server::start(configure(Config { workers: 2, ..Config::new(database) }), limits).await
}

fn limits(max_connections: usize, header_read_timeout: Duration) -> ConnectionLimits {
    ConnectionLimits { max_connections, header_read_timeout, shutdown_grace: Duration::from_secs(5) }
}

/// An answer: status, headers (lowercased names) and body.
struct Answer {
    status: u16,
    headers: Vec<(String, String)>,
    body: Vec<u8>,
}

impl Answer {
    fn header(&self, name: &str) -> Option<&str> {
        self.headers.iter().find(|(n, _)| n == name).map(|(_, v)| v.as_str())
    }
    fn text(&self) -> String {
        String::from_utf8_lossy(&self.body).into_owned()
    }
}

/// Writes `head` and `body` on a new connection (the request must ask for
/// `Connection: close`) and reads the whole answer.
async fn exchange(addr: SocketAddr, head: &str, body: &[u8]) -> Answer {
    tokio::time::timeout(HANG, async {
        let mut stream = TcpStream::connect(addr).await.unwrap();
        stream.write_all(head.as_bytes()).await.unwrap();
        stream.write_all(body).await.unwrap();
        let mut raw = Vec::new();
        stream.read_to_end(&mut raw).await.unwrap();
        parse(&raw)
    })
    .await
    .expect("the server answers")
}

fn parse(raw: &[u8]) -> Answer {
    let split = raw.windows(4).position(|w| w == b"\r\n\r\n").unwrap_or_else(|| panic!("no header end in {raw:?}"));
    let head = String::from_utf8_lossy(&raw[..split]).into_owned();
    let mut lines = head.split("\r\n");
    let status = lines.next().unwrap().split(' ').nth(1).unwrap().parse().unwrap();
    let headers = lines.filter_map(|l| l.split_once(':')).map(|(n, v)| (n.trim().to_ascii_lowercase(), v.trim().to_owned())).collect();
    Answer { status, headers, body: raw[split + 4..].to_vec() }
}

fn request(method: &str, path: &str, key: Option<&str>, content_type: &str, body: &[u8]) -> String {
    let auth = key.map(|k| format!("Authorization: Bearer {k}\r\n")).unwrap_or_default();
    format!(
        "{method} {path} HTTP/1.1\r\nHost: test\r\n{auth}Content-Type: {content_type}\r\nContent-Length: {}\r\nConnection: close\r\n\r\n",
        body.len()
    )
}

async fn healthz(addr: SocketAddr) -> Answer {
    exchange(addr, "GET /healthz HTTP/1.1\r\nHost: test\r\nConnection: close\r\n\r\n", b"").await
}

/// Whether the server closes `stream` (end of file or a reset) before the
/// hang guard runs out; it sends nothing first (there was no request).
async fn closed_by_server(stream: &mut TcpStream) -> bool {
    let mut buf = [0_u8; 64];
    matches!(tokio::time::timeout(HANG, stream.read(&mut buf)).await, Ok(Ok(0) | Err(_)))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_idle_flood_past_the_connection_limit_locks_nobody_out() {
    let server = start("flood", limits(8, Duration::from_secs(20)), Duration::from_secs(20)).await;
    // Five times the limit of connections that never send a byte.
    let mut idle = Vec::new();
    for _ in 0..40 {
        idle.push(TcpStream::connect(server.addr).await.unwrap());
    }
    // A client with something to ask still gets its answer: the longest-idle
    // connections make room.
    for _ in 0..3 {
        let answer = healthz(server.addr).await;
        assert_eq!(answer.status, 200, "{}", answer.text());
    }
    // The oldest idle connections were closed; at most the limit stay open.
    let mut still_open = 0;
    for stream in &mut idle {
        let mut buf = [0_u8; 8];
        if tokio::time::timeout(Duration::from_millis(50), stream.read(&mut buf)).await.is_err() {
            still_open += 1;
        }
    }
    assert!(still_open <= 8, "{still_open} idle connections left open over a limit of 8");
    server.stop(HANG).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_half_sent_header_is_cut_off_and_does_not_hold_up_shutdown() {
    let server = start("slow-header", limits(64, Duration::from_secs(1)), Duration::from_secs(20)).await;
    let mut slow = TcpStream::connect(server.addr).await.unwrap();
    slow.write_all(b"GET /healthz HTTP/1.1\r\nHost: te").await.unwrap();
    assert!(closed_by_server(&mut slow).await, "the header timeout closes a connection that never finishes its header");
    // An idle keep-alive connection is closed the same way after its answer.
    let mut kept = TcpStream::connect(server.addr).await.unwrap();
    kept.write_all(b"GET /healthz HTTP/1.1\r\nHost: test\r\n\r\n").await.unwrap();
    let mut raw = vec![0_u8; 4096];
    let n = tokio::time::timeout(HANG, kept.read(&mut raw)).await.unwrap().unwrap();
    assert_eq!(parse(&raw[..n]).status, 200);
    let mut rest = Vec::new();
    tokio::time::timeout(HANG, kept.read_to_end(&mut rest)).await.expect("the idle connection is closed").unwrap();
    // Shutdown with a half-sent header pending finishes (within the hang guard).
    let mut pending = TcpStream::connect(server.addr).await.unwrap();
    pending.write_all(b"POST /v1/riders HTTP/1.1\r\nContent-Length: 10").await.unwrap();
    server.stop(HANG).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_body_that_stops_arriving_gets_408() {
    let server = start("slow-body", limits(64, Duration::from_secs(20)), Duration::from_secs(1)).await;
    let mut stream = TcpStream::connect(server.addr).await.unwrap();
    let head = request("POST", "/v1/riders", Some(&server.key), "application/json", &[0; 100]);
    stream.write_all(head.as_bytes()).await.unwrap();
    stream.write_all(br#"{"name": "#).await.unwrap();
    let mut raw = Vec::new();
    tokio::time::timeout(HANG, stream.read_to_end(&mut raw)).await.expect("an answer, not a hang").unwrap();
    let answer = parse(&raw);
    assert_eq!(answer.status, 408, "{}", answer.text());
    assert_eq!(answer.header("content-type"), Some("application/problem+json"));
    assert!(answer.text().contains("body-timeout"), "{}", answer.text());
    server.stop(HANG).await;
}

/// A client that sends its whole body before it reads, as simple HTTP
/// clients do, reads a 413 problem for a body past the limit (chunked, so
/// that the server learns of it only by reading), not a reset: the server
/// reads and drops the rest of the body before it closes.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_body_past_the_limit_sent_in_full_gets_a_readable_413() {
    let server = start("big-body", limits(64, Duration::from_secs(20)), Duration::from_secs(30)).await;
    let mut stream = TcpStream::connect(server.addr).await.unwrap();
    let head = format!(
        "POST /v1/plans HTTP/1.1\r\nHost: test\r\nAuthorization: Bearer {}\r\nContent-Type: application/json\r\nTransfer-Encoding: chunked\r\n\r\n",
        server.key
    );
    let chunk = [b' '; 64 << 10];
    let framed = [format!("{:x}\r\n", chunk.len()).into_bytes(), chunk.to_vec(), b"\r\n".to_vec()].concat();
    let raw = tokio::time::timeout(HANG, async {
        stream.write_all(head.as_bytes()).await.unwrap();
        // 20 MiB against the 16 MiB limit.
        for i in 0..320 {
            stream.write_all(&framed).await.unwrap_or_else(|e| panic!("the server cut the body off at chunk {i}: {e}"));
        }
        stream.write_all(b"0\r\n\r\n").await.unwrap();
        let mut raw = Vec::new();
        stream.read_to_end(&mut raw).await.expect("the answer, not a reset");
        raw
    })
    .await
    .expect("an answer, not a hang");
    let answer = parse(&raw);
    assert_eq!(answer.status, 413, "{}", answer.text());
    assert_eq!(answer.header("content-type"), Some("application/problem+json"));
    server.stop(HANG).await;
}

/// The FIT profile's CRC-16 (its nibble table).
fn fit_crc(bytes: &[u8]) -> u16 {
    const TABLE: [u16; 16] =
        [0x0000, 0xCC01, 0xD801, 0x1400, 0xF001, 0x3C00, 0x2800, 0xE401, 0xA001, 0x6C00, 0x7800, 0xB401, 0x5000, 0x9C01, 0x8801, 0x4400];
    bytes.iter().fold(0_u16, |crc, &b| {
        let crc = (crc >> 4) ^ TABLE[usize::from(crc & 0xF)] ^ TABLE[usize::from(b & 0xF)];
        (crc >> 4) ^ TABLE[usize::from(crc & 0xF)] ^ TABLE[usize::from(b >> 4)]
    })
}

/// A FIT file of `records` `record` messages heading north from 45° N
/// 13° E (a metre apart, at 100 m: raw (100 + 500)·5), each padded with
/// `extra` one-byte fields.
fn fit_file(records: usize, extra: u8) -> Vec<u8> {
    let mut data = vec![0x40, 0, 0];
    data.extend(20_u16.to_le_bytes());
    data.push(3 + extra);
    data.extend([0, 4, 0x85, 1, 4, 0x85, 2, 2, 0x84]);
    // Field numbers past the three read, except enhanced_altitude's (78).
    for number in (3..=254_u8).filter(|&n| n != 78).take(usize::from(extra)) {
        data.extend([number, 1, 0x02]);
    }
    let semicircles = |deg: f64| (deg * 2_147_483_648.0 / 180.0) as i32;
    for i in 0..records {
        data.push(0);
        data.extend(semicircles(45.0 + i as f64 * 9e-6).to_le_bytes());
        data.extend(semicircles(13.0).to_le_bytes());
        data.extend(3000_u16.to_le_bytes());
        data.extend(std::iter::repeat_n(7_u8, usize::from(extra)));
    }
    let mut file = vec![14, 0x10];
    file.extend(2132_u16.to_le_bytes());
    file.extend(u32::try_from(data.len()).unwrap().to_le_bytes());
    file.extend(b".FIT");
    let header_crc = fit_crc(&file);
    file.extend(header_crc.to_le_bytes());
    file.extend(&data);
    let crc = fit_crc(&file);
    file.extend(crc.to_le_bytes());
    file
}

async fn course_count(server: &Server) -> usize {
    let answer = exchange(server.addr, &request("GET", "/v1/courses", Some(&server.key), "application/json", b""), b"").await;
    let list: serde_json::Value = serde_json::from_slice(&answer.body).unwrap();
    list["courses"].as_array().unwrap().len()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn files_and_documents_past_the_point_limit_are_refused_and_not_stored() {
    let server = start("points", limits(64, Duration::from_secs(20)), Duration::from_secs(20)).await;
    let before = course_count(&server).await;
    let fit = "application/vnd.ant.fit";
    // A wide FIT (every record padded to 200 fields) within the limit is read.
    let wide = fit_file(2_000, 197);
    let answer = exchange(server.addr, &request("POST", "/v1/courses?name=wide", Some(&server.key), fit, &wide), &wide).await;
    assert_eq!(answer.status, 201, "{}", answer.text());
    let course: serde_json::Value = serde_json::from_slice(&answer.body).unwrap();
    let distance_m = course["summary"]["distance_m"].as_f64().unwrap();
    assert!((distance_m - 1_999.0).abs() < 5.0, "{course}");
    // One point over the limit: 422 over-limit, nothing stored.
    let long = fit_file(velopace::course::MAX_POINTS + 1, 0);
    let answer = exchange(server.addr, &request("POST", "/v1/courses?name=long", Some(&server.key), fit, &long), &long).await;
    assert_eq!(answer.status, 422, "{}", answer.text());
    assert!(answer.text().contains("over-limit"), "{}", answer.text());
    // A JSON course of more segments than the limit: the same.
    let segment = r#"{"length_m": 1, "grade": 0}"#;
    let segments = vec![segment; velopace::course::MAX_POINTS + 1].join(",");
    let body = format!(r#"{{"name": "huge", "course": {{"segments": [{segments}]}}}}"#).into_bytes();
    let answer = exchange(server.addr, &request("POST", "/v1/courses", Some(&server.key), "application/json", &body), &body).await;
    assert_eq!(answer.status, 422, "{}", answer.text());
    let problem: serde_json::Value = serde_json::from_slice(&answer.body).unwrap();
    assert_eq!(problem["pointer"], "/course/segments", "{problem}");
    assert_eq!(problem["limit"], velopace::course::MAX_POINTS);
    // A GPX with a DTD (an entity bomb) is refused unread.
    let bomb = br#"<?xml version="1.0"?><!DOCTYPE gpx [<!ENTITY a "aaaaaaaaaaaaaaaa"><!ENTITY b "&a;&a;&a;&a;&a;&a;&a;&a;&a;&a;&a;&a;&a;&a;&a;&a;">]><gpx version="1.1" creator="&b;"><trk><trkseg><trkpt lat="45" lon="13"><ele>1</ele></trkpt></trkseg></trk></gpx>"#;
    let answer = exchange(server.addr, &request("POST", "/v1/courses", Some(&server.key), "application/gpx+xml", bomb), bomb).await;
    assert_eq!(answer.status, 422, "{}", answer.text());
    assert!(answer.text().contains("DTD"), "{}", answer.text());
    assert_eq!(course_count(&server).await, before + 1);
    server.stop(HANG).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn metrics_labels_and_request_ids_cannot_be_forged() {
    let server = start("labels", limits(64, Duration::from_secs(20)), Duration::from_secs(20)).await;
    for n in 0..30 {
        let answer = exchange(server.addr, &format!("FLOOD{n} /healthz HTTP/1.1\r\nHost: test\r\nConnection: close\r\n\r\n"), b"").await;
        assert_eq!(answer.status, 405, "{}", answer.text());
        assert_eq!(answer.header("content-type"), Some("application/problem+json"));
    }
    let metrics = exchange(server.addr, "GET /metrics HTTP/1.1\r\nHost: test\r\nConnection: close\r\n\r\n", b"").await.text();
    assert!(!metrics.contains("FLOOD"), "{metrics}");
    assert!(metrics.contains(r#"method="other",route="/healthz",status="405""#), "{metrics}");
    // A forged id is replaced by one of the server's own; a safe one is kept.
    let forged =
        exchange(server.addr, "GET /healthz HTTP/1.1\r\nHost: test\r\nX-Request-Id: a} status=500 b\r\nConnection: close\r\n\r\n", b"")
            .await;
    let id = forged.header("x-request-id").unwrap();
    assert!(id.len() == 16 && id.chars().all(|c| c.is_ascii_hexdigit()), "{id}");
    let safe =
        exchange(server.addr, "GET /healthz HTTP/1.1\r\nHost: test\r\nX-Request-Id: app-7.req:42\r\nConnection: close\r\n\r\n", b"").await;
    assert_eq!(safe.header("x-request-id"), Some("app-7.req:42"));
    // Names: text only.
    for name in ["nul\u{0}byte", "evil\u{202E}gpj.exe"] {
        let body = serde_json::json!({"name": name, "rider": {"mass_kg": 75, "cda_m2": 0.25}}).to_string().into_bytes();
        let answer = exchange(server.addr, &request("POST", "/v1/riders", Some(&server.key), "application/json", &body), &body).await;
        assert_eq!(answer.status, 422, "{}", answer.text());
        assert!(answer.text().contains("/name"), "{}", answer.text());
    }
    server.stop(HANG).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn metrics_can_be_put_behind_a_key() {
    let dir = common::temp_dir("edges-metrics-key");
    let config = Config { metrics_key: Some("scrape-me".into()), ..Config::new(dir.join("velopace.db")) };
    let server = Server::start(config, limits(8, Duration::from_secs(5))).await;
    let addr = server.addr;
    let plain = exchange(addr, "GET /metrics HTTP/1.1\r\nHost: test\r\nConnection: close\r\n\r\n", b"").await;
    assert_eq!(plain.status, 401, "{}", plain.text());
    let wrong = exchange(addr, "GET /metrics HTTP/1.1\r\nHost: test\r\nAuthorization: Bearer nope\r\nConnection: close\r\n\r\n", b"").await;
    assert_eq!(wrong.status, 401);
    let keyed =
        exchange(addr, "GET /metrics HTTP/1.1\r\nHost: test\r\nAuthorization: Bearer scrape-me\r\nConnection: close\r\n\r\n", b"").await;
    assert_eq!(keyed.status, 200);
    assert!(keyed.text().contains("velopace_http_requests_total"));
    server.stop(HANG).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bodies_must_say_they_are_json_and_odd_ids_are_not_found() {
    let server = start("types", limits(64, Duration::from_secs(20)), Duration::from_secs(20)).await;
    let rider = br#"{"name": "a", "rider": {"mass_kg": 75, "cda_m2": 0.25}}"#;
    for content_type in ["application/x-www-form-urlencoded", "text/plain"] {
        let answer = exchange(server.addr, &request("POST", "/v1/riders", Some(&server.key), content_type, rider), rider).await;
        assert_eq!(answer.status, 415, "{}", answer.text());
        assert_eq!(answer.header("content-type"), Some("application/problem+json"));
    }
    let no_type = format!(
        "POST /v1/plans HTTP/1.1\r\nHost: test\r\nAuthorization: Bearer {}\r\nContent-Length: 2\r\nConnection: close\r\n\r\n",
        server.key
    );
    let answer = exchange(server.addr, &no_type, b"{}").await;
    assert_eq!(answer.status, 415, "{}", answer.text());
    let answer =
        exchange(server.addr, &request("POST", "/v1/riders", Some(&server.key), "application/json; charset=utf-8", rider), rider).await;
    assert_eq!(answer.status, 201, "{}", answer.text());
    // A path id that is not UTF-8 once decoded names nothing: 404 problem+json.
    let answer = exchange(server.addr, &request("GET", "/v1/riders/%FF%FE", Some(&server.key), "application/json", b""), b"").await;
    assert_eq!(answer.status, 404, "{}", answer.text());
    assert_eq!(answer.header("content-type"), Some("application/problem+json"));
    server.stop(HANG).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_stopped_server_leaves_everything_in_the_database_file() {
    let dir = common::temp_dir("edges-wal");
    let db = dir.join("velopace.db");
    let server = Server::start(Config::new(&db), limits(8, Duration::from_secs(5))).await;
    let rider = br#"{"name": "last one in", "rider": {"mass_kg": 75, "cda_m2": 0.25}}"#;
    let answer = exchange(server.addr, &request("POST", "/v1/riders", Some(&server.key), "application/json", rider), rider).await;
    assert_eq!(answer.status, 201, "{}", answer.text());
    let key = server.key.clone();
    server.stop(HANG).await;
    // The WAL is empty or gone: the main file alone holds the rider.
    let wal = dir.join("velopace.db-wal");
    assert!(std::fs::metadata(&wal).map_or(true, |m| m.len() == 0), "the WAL still holds {} bytes", std::fs::metadata(&wal).unwrap().len());
    let copy = dir.join("copy");
    std::fs::create_dir_all(&copy).unwrap();
    std::fs::copy(&db, copy.join("velopace.db")).unwrap();
    let store = velopace::service::store::Store::open(&copy.join("velopace.db")).await.unwrap();
    let account = store.account_for_key(&velopace::service::auth::key_hash(&key)).await.unwrap().unwrap();
    let riders = store.riders(account, &velopace::service::store::Page { limit: 100, after: None }).await.unwrap();
    assert!(riders.iter().any(|r| r.name == "last one in"), "{riders:?}");
    store.close().await;
    // A file that is not a database is refused, not served.
    let garbage = dir.join("garbage.db");
    std::fs::write(&garbage, vec![0xA5_u8; 8192]).unwrap();
    assert!(velopace::service::store::Store::open(&garbage).await.is_err());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn cors_is_off_by_default_and_answers_the_configured_origins() {
    let preflight = |origin: &str| {
        format!(
            "OPTIONS /v1/plans HTTP/1.1\r\nHost: test\r\nOrigin: {origin}\r\nAccess-Control-Request-Method: POST\r\nAccess-Control-Request-Headers: authorization, content-type\r\nConnection: close\r\n\r\n"
        )
    };
    let off = start("cors-off", limits(8, Duration::from_secs(5)), Duration::from_secs(5)).await;
    let answer = exchange(off.addr, &preflight("https://app.example.com"), b"").await;
    assert_eq!(answer.header("access-control-allow-origin"), None);
    off.stop(HANG).await;

    let on =
        start_with("cors-on", limits(8, Duration::from_secs(5)), |c| Config { cors_origins: vec!["https://app.example.com".into()], ..c })
            .await;
    let answer = exchange(on.addr, &preflight("https://app.example.com"), b"").await;
    assert_eq!(answer.status, 200, "{}", answer.text());
    assert_eq!(answer.header("access-control-allow-origin"), Some("https://app.example.com"));
    let methods = answer.header("access-control-allow-methods").unwrap_or_default().to_owned();
    assert!(methods.contains("POST"), "{methods}");
    let headers = answer.header("access-control-allow-headers").unwrap_or_default().to_ascii_lowercase();
    assert!(headers.contains("authorization") && headers.contains("content-type"), "{headers}");
    // Another origin gets no grant.
    let answer = exchange(on.addr, &preflight("https://evil.example.net"), b"").await;
    assert_eq!(answer.header("access-control-allow-origin"), None);
    // A simple request from the allowed origin sees Location and the request id.
    let head = "GET /healthz HTTP/1.1\r\nHost: test\r\nOrigin: https://app.example.com\r\nConnection: close\r\n\r\n";
    let answer = exchange(on.addr, head, b"").await;
    assert_eq!(answer.header("access-control-allow-origin"), Some("https://app.example.com"));
    let exposed = answer.header("access-control-expose-headers").unwrap_or_default().to_ascii_lowercase();
    assert!(exposed.contains("location") && exposed.contains("x-request-id"), "{exposed}");
    on.stop(HANG).await;

    // An origin with a path is refused at start.
    let dir = common::temp_dir("edges-cors-bad");
    let bad = Service::start(Config { cors_origins: vec!["https://app.example.com/x".into()], ..Config::new(dir.join("v.db")) }).await;
    assert!(bad.err().is_some_and(|e| matches!(&e, velopace::service::StartError::Setting(m) if m.contains("--cors-origin"))));
}
