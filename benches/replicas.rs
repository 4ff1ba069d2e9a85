//! Batch throughput with 1, 2 and 3 replicas: `velopace serve` processes
//! (the release binary, one worker each) on one database of a throwaway
//! PostgreSQL cluster (as the tests make it), sharing a 300-item batch of
//! optimal plans of the 10 km research course. Prints plans per second from
//! the batch's 202 to its completion. Run with `cargo bench --bench
//! replicas` (`REPLICA_ITEMS` to change the batch).

use serde_json::json;
use serve::{free_port, http, research_batch, wait_until_up};
use std::io::{BufRead, BufReader};
use std::time::{Duration, Instant};

#[path = "../tests/postgres/mod.rs"]
mod postgres;
#[path = "../tests/serve/mod.rs"]
mod serve;

/// Plans per second for `items` items shared by `count` replicas.
fn run(url: &str, count: usize, items: usize) -> f64 {
    let ports: Vec<u16> = (0..count).map(|_| free_port()).collect();
    let mut first = serve::replica(url, ports[0], &[], "warn");
    let mut lines = BufReader::new(first.0.stdout.take().unwrap()).lines().map_while(Result::ok);
    let key = lines.find_map(|l| l.strip_prefix("api key: ").map(str::to_owned)).expect("a key");
    let research = lines.find_map(|l| l.strip_prefix("course research-10km: ").map(str::to_owned)).expect("the research course");
    std::thread::spawn(move || lines.for_each(drop));
    let mut replicas = vec![first];
    replicas.extend(ports[1..].iter().map(|&p| serve::replica(url, p, &[], "warn")));
    for &p in &ports {
        wait_until_up(p);
    }
    let batch = research_batch(&research, items);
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
