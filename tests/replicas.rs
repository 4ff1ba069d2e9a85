//! Many replicas, one queue: three `velopace serve` processes on one
//! PostgreSQL database share a 300-item batch; one is killed with SIGKILL
//! while it holds items, and every item still ends with exactly one plan
//! (the killed replica's leases run out and the others re-run its items).

use serde_json::json;
use serve::{Replica, free_port, http, research_batch, wait_until_up};
use std::io::{BufRead, BufReader};
use std::process::Command;
use std::time::{Duration, Instant};

mod postgres;
mod serve;

/// Items in the batch.
const ITEMS: usize = 300;
/// The replicas' batch lease, s: short, so the killed one's items come back soon.
const LEASE_S: &str = "2";

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_replica_killed_mid_batch_loses_no_item_and_plans_none_twice() {
    let Some(url) = postgres::fresh_database("replicas").await else { return };
    let ports = [free_port(), free_port(), free_port()];
    // Started together on the empty database, one of them makes the
    // account and prints its key and courses; the others join it.
    let mut replicas: Vec<Replica> = ports.iter().map(|&p| serve::replica(&url, p, &["--batch-lease-s", LEASE_S], "info")).collect();
    // Each replica's name on the items it holds, from its log.
    let names: Vec<std::sync::mpsc::Receiver<String>> = replicas
        .iter_mut()
        .map(|r| {
            let (log, (tx, rx)) = (r.0.stderr.take().unwrap(), std::sync::mpsc::channel());
            std::thread::spawn(move || {
                for line in BufReader::new(log).lines().map_while(Result::ok) {
                    if let Some(name) = line.split_whitespace().find_map(|w| w.strip_prefix("replica=")) {
                        let _ = tx.send(name.trim_matches('"').to_owned());
                    }
                }
            });
            rx
        })
        .collect();
    let (tx, rx) = std::sync::mpsc::channel();
    for (index, r) in replicas.iter_mut().enumerate() {
        let (out, tx) = (r.0.stdout.take().unwrap(), tx.clone());
        // Sends (replica, key, research course id) once it has both.
        std::thread::spawn(move || {
            let mut key = None;
            for line in BufReader::new(out).lines().map_while(Result::ok) {
                if let Some(k) = line.strip_prefix("api key: ") {
                    key = Some(k.to_owned());
                }
                if let (Some(k), Some(id)) = (&key, line.strip_prefix("course research-10km: ")) {
                    let _ = tx.send((index, k.clone(), id.to_owned()));
                }
            }
        });
    }
    drop(tx);
    let (maker, key, research) = rx.recv_timeout(Duration::from_secs(120)).expect("a replica makes the account");
    for &p in &ports {
        wait_until_up(p);
    }
    // Every account and key, as the operator lists them: one of each.
    let listed = Command::new(env!("CARGO_BIN_EXE_velopace")).args(["keys", "list", "--database", &url]).output().unwrap();
    let listed = String::from_utf8(listed.stdout).unwrap();
    assert_eq!(listed.lines().count(), 2, "one account with one key:\n{listed}");
    assert!(rx.try_recv().is_err(), "only replica {maker} made an account");

    let items = research_batch(&research, ITEMS);
    let (status, accepted) = http(ports[1], "POST", "/v1/batches", &key, Some(&json!({"items": items})));
    assert_eq!(status, 202, "{accepted}");
    let batch = format!("/v1/batches/{}", accepted["id"].as_str().unwrap());

    // Kill the third replica once the batch is well under way, while it
    // holds items.
    let victim = names[2].recv_timeout(Duration::from_secs(60)).expect("the replica logs its name");
    let mut db = {
        use sqlx::Connection;
        sqlx::PgConnection::connect(&url).await.unwrap()
    };
    let deadline = Instant::now() + Duration::from_secs(600);
    loop {
        let (_, b) = http(ports[0], "GET", &batch, &key, None);
        let done = b["done"].as_u64().unwrap_or(0) as usize;
        assert!(done < ITEMS, "the batch finished before the kill: make it longer");
        if done >= ITEMS / 5 {
            break;
        }
        assert!(Instant::now() < deadline, "the batch does not move: {b}");
        std::thread::sleep(Duration::from_millis(20));
    }
    let held: Vec<i64> = loop {
        let held: Vec<i64> = sqlx::query_scalar("SELECT position FROM batch_items WHERE claimed_by = $1 AND status = 'pending'")
            .bind(&victim)
            .fetch_all(&mut db)
            .await
            .unwrap();
        if !held.is_empty() {
            break held;
        }
        assert!(Instant::now() < deadline, "replica {victim} never held an item");
        std::thread::sleep(Duration::from_millis(5));
    };
    drop(replicas.remove(2));

    let done = loop {
        let (_, b) = http(ports[0], "GET", &batch, &key, None);
        if b["status"] == "complete" {
            break b;
        }
        assert!(Instant::now() < deadline, "the batch did not finish: {b}");
        std::thread::sleep(Duration::from_millis(100));
    };
    assert_eq!((done["done"].as_u64(), done["failed"].as_u64()), (Some(ITEMS as u64), Some(0)), "{done}");
    let plan_ids: std::collections::BTreeSet<&str> =
        done["items"].as_array().unwrap().iter().map(|i| i["plan_id"].as_str().expect("a done item names its plan")).collect();
    assert_eq!(plan_ids.len(), ITEMS, "every item has its own plan");
    let (_, plans) = http(ports[1], "GET", "/v1/plans?limit=500", &key, None);
    let stored: std::collections::BTreeSet<&str> = plans["plans"].as_array().unwrap().iter().map(|p| p["id"].as_str().unwrap()).collect();
    assert_eq!(stored.len(), ITEMS, "no item planned twice: {} plans stored", stored.len());
    assert_eq!(stored, plan_ids, "the stored plans are the items' plans");
    // What the killed replica held was planned by another, after its lease ran out.
    for position in held {
        assert_eq!(done["items"][position as usize]["status"], "done", "item {position}, held by the killed replica");
    }
}
