//! Load benchmark of the HTTP service: the real server (in this process, on
//! a temporary SQLite file, one worker per core) planning the 10 km
//! research course for 16 concurrent keep-alive clients over TCP. Prints
//! plans per second and the p50/p99 latency. Run with
//! `cargo bench --bench load` (`LOAD_SECONDS`, `LOAD_CLIENTS` to change).
//! Targets (issue 4, 2-core machine): ≥ 40 plans/s, p99 < 1 s.

use std::time::{Duration, Instant};
use tokio::io::{AsyncBufReadExt, AsyncReadExt, AsyncWriteExt, BufReader};
use tokio::net::TcpStream;
use velopace::service::{Config, Service};

const RESEARCH: &str = include_str!("../courses/research-10km.json");

fn env_or(name: &str, default: u64) -> u64 {
    std::env::var(name).ok().and_then(|v| v.parse().ok()).unwrap_or(default)
}

/// One request on a keep-alive connection; the status code.
async fn post_plan(stream: &mut BufReader<TcpStream>, key: &str, body: &str) -> std::io::Result<u16> {
    let head = format!(
        "POST /v1/plans HTTP/1.1\r\nHost: bench\r\nAuthorization: Bearer {key}\r\nContent-Type: application/json\r\nContent-Length: {}\r\n\r\n",
        body.len()
    );
    stream.get_mut().write_all(head.as_bytes()).await?;
    stream.get_mut().write_all(body.as_bytes()).await?;
    let mut line = String::new();
    stream.read_line(&mut line).await?;
    let status = line.split_whitespace().nth(1).and_then(|s| s.parse().ok()).unwrap_or(0);
    let mut length = 0;
    loop {
        line.clear();
        stream.read_line(&mut line).await?;
        if line == "\r\n" || line.is_empty() {
            break;
        }
        if let Some(v) = line.to_ascii_lowercase().strip_prefix("content-length:") {
            length = v.trim().parse().unwrap_or(0);
        }
    }
    let mut body = vec![0; length];
    stream.read_exact(&mut body).await?;
    Ok(status)
}

fn main() {
    let runtime = tokio::runtime::Builder::new_multi_thread().enable_all().build().unwrap();
    runtime.block_on(async {
        let dir = std::env::temp_dir().join(format!("velopace-load-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let workers = std::thread::available_parallelism().map_or(1, usize::from);
        let clients = env_or("LOAD_CLIENTS", 16) as usize;
        let service = Service::start(Config { workers, queue: 2 * clients, ..Config::new(dir.join("velopace.db")) })
        .await
        .unwrap();
        let (key, _) = service.first_key.clone().unwrap();
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = listener.local_addr().unwrap();
        let router = service.router();
        tokio::spawn(async move { axum::serve(listener, router).await.unwrap() });
        let body = format!(
            r#"{{"rider": {{"mass_kg": 80, "cda_m2": 0.258, "crr": 0.004, "drivetrain_efficiency": 1.0, "bearing_losses": false}},
                "course": {RESEARCH}, "environment": {{"air_density_kg_m3": 1.22}},
                "limits": {{"mean_power_w": 289, "max_power_w": 318, "min_power_w": 260}}, "options": {{"include_profile": false}}}}"#
        );
        let seconds = env_or("LOAD_SECONDS", 20);
        let warmup = Duration::from_secs(2);
        let started = Instant::now();
        let end = started + warmup + Duration::from_secs(seconds);
        let tasks: Vec<_> = (0..clients)
            .map(|_| {
                let (key, body) = (key.clone(), body.clone());
                tokio::spawn(async move {
                    let mut stream = BufReader::new(TcpStream::connect(addr).await.unwrap());
                    let (mut latencies, mut refused) = (Vec::new(), 0);
                    while Instant::now() < end {
                        let t = Instant::now();
                        let status = post_plan(&mut stream, &key, &body).await.unwrap();
                        match status {
                            201 if t >= started + warmup => latencies.push(t.elapsed().as_secs_f64()),
                            201 => {}
                            503 => refused += 1,
                            other => panic!("status {other}"),
                        }
                    }
                    (latencies, refused)
                })
            })
            .collect();
        let (mut latencies, mut refused) = (Vec::new(), 0);
        for t in tasks {
            let (l, r) = t.await.unwrap();
            latencies.extend(l);
            refused += r;
        }
        latencies.sort_by(f64::total_cmp);
        let at = |q: f64| latencies[((latencies.len() as f64 * q) as usize).min(latencies.len() - 1)] * 1000.0;
        println!(
            "load: {clients} clients, {workers} workers, {seconds} s: {} plans, {:.1} plans/s, p50 {:.0} ms, p99 {:.0} ms, max {:.0} ms, {refused} refused (503)",
            latencies.len(),
            latencies.len() as f64 / seconds as f64,
            at(0.5),
            at(0.99),
            latencies.last().copied().unwrap_or(0.0) * 1000.0
        );
        let _ = std::fs::remove_dir_all(&dir);
    });
}
