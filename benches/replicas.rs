//! Batch throughput with 1, 2 and 3 replicas: `velopace serve` processes
//! (the release binary, one worker each) on one database of a throwaway
//! PostgreSQL cluster (as the tests make it), sharing a 300-item batch of
//! optimal plans of the 10 km research course. Prints plans per second from
//! the batch's 202 to its completion. Run with `cargo bench --bench
//! replicas` (`REPLICA_ITEMS` to change the batch).

use serde_json::{Value, json};
use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpStream;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

#[path = "../tests/postgres/mod.rs"]
mod postgres;

/// A `velopace serve` process, killed when dropped.
struct Replica(Child);

impl Drop for Replica {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

fn replica(database: &str, port: u16) -> Replica {
    Replica(
        Command::new(env!("CARGO_BIN_EXE_velopace"))
            .args(["serve", "--addr", &format!("127.0.0.1:{port}"), "--database", database, "--workers", "1"])
            .env("VELOPACE_LOG", "warn")
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .expect("velopace serve starts"),
    )
}

/// One HTTP/1.1 request (closing the connection): status and JSON body.
fn http(port: u16, method: &str, path: &str, key: &str, body: Option<&Value>) -> (u16, Value) {
    let mut stream = TcpStream::connect(("127.0.0.1", port)).unwrap();
    let body = body.map(Value::to_string).unwrap_or_default();
    write!(
        stream,
        "{method} {path} HTTP/1.1\r\nHost: bench\r\nAuthorization: Bearer {key}\r\nContent-Type: application/json\r\n\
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

fn wait_until_up(port: u16) {
    let deadline = Instant::now() + Duration::from_secs(60);
    while TcpStream::connect(("127.0.0.1", port)).is_err() || http(port, "GET", "/healthz", "", None).0 != 200 {
        assert!(Instant::now() < deadline, "the replica on {port} did not start");
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Plans per second for `items` items shared by `count` replicas.
fn run(url: &str, count: usize, items: usize) -> f64 {
    let ports: Vec<u16> = (0..count).map(|_| free_port()).collect();
    let mut first = replica(url, ports[0]);
    let mut lines = BufReader::new(first.0.stdout.take().unwrap()).lines().map_while(Result::ok);
    let key = lines.find_map(|l| l.strip_prefix("api key: ").map(str::to_owned)).expect("a key");
    let research = lines.find_map(|l| l.strip_prefix("course research-10km: ").map(str::to_owned)).expect("the research course");
    std::thread::spawn(move || lines.for_each(drop));
    let mut replicas = vec![first];
    replicas.extend(ports[1..].iter().map(|&p| replica(url, p)));
    for &p in &ports {
        wait_until_up(p);
    }
    let batch: Vec<Value> = (0..items)
        .map(|i| {
            json!({"rider": {"mass_kg": 70 + i % 15, "cda_m2": 0.26}, "course": {"course_id": research},
                   "limits": {"mean_power_w": 250 + i % 40, "max_power_w": 450}, "options": {"include_profile": false}})
        })
        .collect();
    let started = Instant::now();
    let (status, accepted) = http(ports[0], "POST", "/v1/batches", &key, Some(&json!({"items": batch})));
    assert_eq!(status, 202, "{accepted}");
    let url = format!("/v1/batches/{}", accepted["id"].as_str().unwrap());
    loop {
        let (_, b) = http(ports[0], "GET", &url, &key, None);
        if b["status"] == "complete" {
            assert_eq!(b["done"].as_u64(), Some(items as u64), "{b}");
            break;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    let rate = items as f64 / started.elapsed().as_secs_f64();
    drop(replicas);
    rate
}

fn main() {
    let items = std::env::var("REPLICA_ITEMS").ok().and_then(|v| v.parse().ok()).unwrap_or(300);
    let runtime = tokio::runtime::Builder::new_multi_thread().enable_all().build().unwrap();
    println!("replicas  plans/s  ({items} items, one worker each)");
    for count in 1..=3 {
        let Some(url) = runtime.block_on(postgres::fresh_database(&format!("bench_replicas_{count}"))) else { return };
        println!("{count:>8}  {:>7.1}", run(&url, count, items));
    }
}
