//! `velopace serve` as a separate process, for the tests and benchmarks
//! that run several replicas: the process (killed when dropped), a free
//! port, a bare HTTP/1.1 request, and waiting for the server to answer.

#![allow(dead_code)]

use serde_json::Value;
use std::io::{Read, Write};
use std::net::TcpStream;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// A `velopace serve` process, killed (SIGKILL) when dropped: also when a
/// test fails, so no replica outlives it.
pub struct Replica(pub Child);

impl Drop for Replica {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

/// `velopace serve` on `database`, listening on `port`, with one worker,
/// `extra` arguments and its log at `log` level; stdout and stderr piped.
pub fn replica(database: &str, port: u16, extra: &[&str], log: &str) -> Replica {
    Replica(
        Command::new(env!("CARGO_BIN_EXE_velopace"))
            .args(["serve", "--addr", &format!("127.0.0.1:{port}"), "--database", database, "--workers", "1"])
            .args(extra)
            .env("VELOPACE_LOG", log)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("velopace serve starts"),
    )
}

/// One HTTP/1.1 request (closing the connection): status and JSON body.
pub fn http(port: u16, method: &str, path: &str, key: &str, body: Option<&Value>) -> (u16, Value) {
    let mut stream = TcpStream::connect(("127.0.0.1", port)).unwrap();
    stream.set_read_timeout(Some(Duration::from_secs(60))).unwrap();
    let body = body.map(Value::to_string).unwrap_or_default();
    write!(
        stream,
        "{method} {path} HTTP/1.1\r\nHost: localhost\r\nAuthorization: Bearer {key}\r\nContent-Type: application/json\r\n\
         Content-Length: {}\r\nConnection: close\r\n\r\n{body}",
        body.len()
    )
    .unwrap();
    let mut answer = String::new();
    stream.read_to_string(&mut answer).unwrap();
    let status = answer.split(' ').nth(1).and_then(|s| s.parse().ok()).unwrap_or(0);
    let json = answer.split_once("\r\n\r\n").and_then(|(_, b)| serde_json::from_str(b).ok()).unwrap_or(Value::Null);
    (status, json)
}

/// Waits until the server on `port` answers `/healthz`.
pub fn wait_until_up(port: u16) {
    let deadline = Instant::now() + Duration::from_secs(60);
    while TcpStream::connect(("127.0.0.1", port)).is_err() || http(port, "GET", "/healthz", "", None).0 != 200 {
        assert!(Instant::now() < deadline, "the server on {port} did not start");
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// `items` plan requests for the research course `research` (stored), a
/// little different each (rider mass, mean power).
pub fn research_batch(research: &str, items: usize) -> Vec<Value> {
    (0..items)
        .map(|i| {
            serde_json::json!({"rider": {"mass_kg": 70 + i % 15, "cda_m2": 0.26}, "course": {"course_id": research},
                   "limits": {"mean_power_w": 250 + i % 40, "max_power_w": 450}, "options": {"include_profile": false}})
        })
        .collect()
}
