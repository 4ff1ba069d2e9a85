//! Schema-driven fuzzing of the real server: schemathesis generates
//! requests from the served OpenAPI document (valid and invalid ones,
//! single calls and stateful sequences) for a bounded time and checks that
//! no answer is a 5xx, that every status and content type is one the
//! document lists, and that every body matches its schema.
//!
//! schemathesis comes from `PATH` (`.ci/run` installs it with pip) or, on a
//! machine without it, from a virtual environment this test makes once in
//! `target/schemathesis` (which needs `python3` and the package index).

mod common;

use common::Server;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;
use velopace::service::Config;
use velopace::service::connections::ConnectionLimits;

/// The schemathesis release this test is written against.
const SCHEMATHESIS: &str = "schemathesis==4.32.5";
/// The fuzzing budget, s: schemathesis generates until it is spent
/// (generation, not the server, takes most of the time).
const FUZZ_SECONDS: &str = "90";
/// A fixed seed, to replay a failure.
const SEED: &str = "20261217";

fn on_path(program: &str) -> Option<PathBuf> {
    std::env::var_os("PATH")?.to_str()?.split(':').map(|dir| Path::new(dir).join(program)).find(|p| p.is_file())
}

/// The schemathesis executable: on `PATH`, or installed into `target/`.
fn schemathesis() -> PathBuf {
    if let Some(found) = on_path("schemathesis") {
        return found;
    }
    let venv = Path::new(env!("CARGO_MANIFEST_DIR")).join("target").join("schemathesis");
    let bin = venv.join("bin").join("schemathesis");
    if !bin.is_file() {
        let made = Command::new("python3").arg("-m").arg("venv").arg(&venv).status();
        assert!(
            made.is_ok_and(|s| s.success()),
            "python3 -m venv {} failed: install python3, or `pip install {SCHEMATHESIS}`",
            venv.display()
        );
        let pip = venv.join("bin").join("pip");
        let installed = Command::new(&pip).args(["install", "--quiet", SCHEMATHESIS]).status();
        assert!(installed.is_ok_and(|s| s.success()), "{} install {SCHEMATHESIS} failed", pip.display());
    }
    bin
}

#[test]
fn schemathesis_finds_no_server_error_and_no_answer_outside_the_document() {
    let fuzzer = schemathesis();
    let runtime = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().unwrap();
    let database = common::temp_dir("fuzz").join("velopace.db");
    let config = Config { workers: 2, queue: 16, plan_time_limit: Duration::from_secs(5), ..Config::new(database) };
    let server = runtime.block_on(Server::start(config, ConnectionLimits::default()));
    let (addr, key) = (server.addr, server.key.clone());
    let output = Command::new(&fuzzer)
        .arg("run")
        .arg(format!("http://{addr}/openapi.json"))
        .args(["-H", &format!("Authorization: Bearer {key}")])
        .args(["--max-time", FUZZ_SECONDS, "--seed", SEED, "--workers", "2"])
        // A plan is cancelled at 5 s; the rest is queueing, which is not a failure.
        .args(["--request-timeout", "120"])
        .args(["--checks", "not_a_server_error,status_code_conformance,content_type_conformance,response_schema_conformance"])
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
