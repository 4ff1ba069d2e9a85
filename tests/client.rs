//! A client can be written from the API document: openapi-python-client
//! generates a typed Python client from the served `openapi.json`, with no
//! schema it cannot read, and `tests/client/walk.py` uses it against the
//! real server — a stored rider and course, a plan, its stored copy, the
//! plan list, the cues, and a refused request read as a problem.
//!
//! openapi-python-client comes from `PATH` (`.ci/run` installs it with
//! pip) or from a virtual environment in `target/` (see `python`).

mod common;
mod python;

use common::Server;
use std::process::Command;
use std::time::Duration;
use velopace::service::connections::ConnectionLimits;
use velopace::service::{Config, OPENAPI_JSON};

/// The generator release this test is written against.
const GENERATOR: &str = "openapi-python-client==0.29.1";

#[test]
fn a_generated_python_client_plans_against_the_real_server() {
    let (generator, python) = python::tool("openapi-python-client", GENERATOR);
    let dir = common::temp_dir("client");
    let document = dir.join("openapi.json");
    std::fs::write(&document, OPENAPI_JSON).unwrap();
    let generated = Command::new(&generator)
        .args(["generate", "--meta", "none", "--output-path"])
        .arg(dir.join("velopace_client"))
        .arg("--path")
        .arg(&document)
        .output()
        .expect("openapi-python-client runs");
    let report = format!("{}\n{}", String::from_utf8_lossy(&generated.stdout), String::from_utf8_lossy(&generated.stderr));
    assert!(generated.status.success(), "generation failed:\n{report}");
    // The one thing it leaves out is a limit of its own: it cannot send the
    // XML and FIT course uploads (their JSON form is there).
    for sign in ["Unable to process schema", "removal of", "Unable to parse", "Could not"] {
        assert!(!report.contains(sign), "the generator could not read part of the document:\n{report}");
    }

    let runtime = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().unwrap();
    let database = dir.join("velopace.db");
    let server = runtime.block_on(Server::start(Config { workers: 2, ..Config::new(database) }, ConnectionLimits::default()));
    let walked = Command::new(&python)
        .arg(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/client/walk.py"))
        .arg(&dir)
        .arg(format!("http://{}", server.addr))
        .arg(&server.key)
        .output()
        .expect("python runs");
    runtime.block_on(server.stop(Duration::from_secs(30)));
    let out = format!("{}\n{}", String::from_utf8_lossy(&walked.stdout), String::from_utf8_lossy(&walked.stderr));
    assert!(walked.status.success() && out.contains("ok"), "the generated client's walk failed:\n{out}");
}
