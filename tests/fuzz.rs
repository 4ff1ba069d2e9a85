//! Schema-driven fuzzing of the real server, on SQLite and on PostgreSQL:
//! schemathesis generates requests from the served OpenAPI document (valid
//! and invalid ones, single calls and stateful sequences) for a bounded
//! time and checks that no answer is a 5xx (but for the operator's documented bounds: 503 when
//! the plan queue is full, 504 when a plan runs past its time limit), that
//! every status and content type is one the document lists, and that every
//! body matches its schema.
//!
//! schemathesis comes from `PATH` (`.ci/run` installs it with pip) or from
//! a virtual environment in `target/` (see `python`).

mod common;
mod postgres;
mod python;

use common::Server;
use std::path::Path;
use std::process::Command;
use std::sync::Mutex;
use std::time::Duration;
use velopace::service::Config;
use velopace::service::connections::ConnectionLimits;
use velopace::service::store::Database;

/// The schemathesis release this test is written against.
const SCHEMATHESIS: &str = "schemathesis==4.32.5";
/// The fuzzing budget, s: schemathesis generates until it is spent
/// (generation, not the server, takes most of the time).
const FUZZ_SECONDS: &str = "90";
/// A fixed seed, to replay a failure.
const SEED: &str = "20261217";

/// The two runs take their turns: each has both cores.
static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

#[test]
fn schemathesis_finds_no_server_error_and_no_answer_outside_the_document() {
    let _turn = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    fuzz(Database::Sqlite(common::temp_dir("fuzz").join("velopace.db")));
}

/// The same on PostgreSQL, whose text refuses what SQLite takes (a NUL).
#[test]
fn the_same_on_postgres() {
    let _turn = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let runtime = tokio::runtime::Builder::new_current_thread().enable_all().build().unwrap();
    if let Some(url) = runtime.block_on(postgres::fresh_database("fuzz")) {
        fuzz(Database::Postgres(url));
    }
}

fn fuzz(database: Database) {
    let (fuzzer, _) = python::tool("schemathesis", SCHEMATHESIS);
    let runtime = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().unwrap();
    let config = Config { workers: 2, queue: 16, plan_time_limit: Duration::from_secs(5), ..Config::new(database) };
    let server = runtime.block_on(Server::start(config, ConnectionLimits::default()));
    let (addr, key) = (server.addr, server.key.clone());
    let output = Command::new(&fuzzer)
        .arg("run")
        .arg(format!("http://{addr}/openapi.json"))
        .args(["-H", &format!("Authorization: Bearer {key}")])
        // One worker: with two, hypothesis parses its own sources in two
        // threads at once and Python 3.11's parser can fail ("AST constructor
        // recursion depth mismatch"), a schemathesis error, not ours.
        .args(["--max-time", FUZZ_SECONDS, "--seed", SEED, "--workers", "1"])
        // A plan is cancelled at 5 s; the rest is queueing, which is not a failure.
        .args(["--request-timeout", "120"])
        // no_server_fault (tests/fuzz/checks.py) stands for not_a_server_error:
        // it also fails on every 5xx but the operator's two documented bounds
        // (a full queue, a plan past its time limit), which a generated
        // 200 km course meets in a debug build.
        .env("PYTHONPATH", Path::new(env!("CARGO_MANIFEST_DIR")).join("tests").join("fuzz"))
        .env("SCHEMATHESIS_HOOKS", "checks")
        .args(["--checks", "no_server_fault,status_code_conformance,content_type_conformance,response_schema_conformance"])
        // Revoking the key the fuzzer holds would lock it out of everything
        // after; revocation has its own test in tests/service.rs.
        .args(["--exclude-path", "/v1/keys/{id}"])
        .output()
        .expect("schemathesis runs");
    runtime.block_on(server.stop(Duration::from_secs(60)));
    let report = format!("{}\n{}", String::from_utf8_lossy(&output.stdout), String::from_utf8_lossy(&output.stderr));
    assert!(output.status.success(), "schemathesis found failures:\n{report}");
    assert!(report.contains("passed"), "schemathesis ran no test case:\n{report}");
}
