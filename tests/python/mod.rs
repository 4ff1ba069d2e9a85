//! Python tools some tests run (schemathesis, openapi-python-client): from
//! `PATH` (`.ci/run` installs them with pip) or, on a machine without them,
//! from a virtual environment made once in `target/python-tools` (which
//! needs `python3` and the package index).

use std::path::{Path, PathBuf};
use std::process::Command;

fn on_path(program: &str) -> Option<PathBuf> {
    std::env::var_os("PATH")?.to_str()?.split(':').map(|dir| Path::new(dir).join(program)).find(|p| p.is_file())
}

/// A Python tool's executable and the interpreter that has its packages:
/// `program` on `PATH` with `python3`, or `requirement` (e.g.
/// `schemathesis==4.32.5`) installed into `target/python-tools`.
pub fn tool(program: &str, requirement: &str) -> (PathBuf, PathBuf) {
    if let Some(found) = on_path(program) {
        return (found, PathBuf::from("python3"));
    }
    let venv = Path::new(env!("CARGO_MANIFEST_DIR")).join("target").join("python-tools");
    let bin = venv.join("bin");
    if !bin.join("python3").is_file() {
        let made = Command::new("python3").arg("-m").arg("venv").arg(&venv).status();
        assert!(
            made.is_ok_and(|s| s.success()),
            "python3 -m venv {} failed: install python3, or `pip install {requirement}`",
            venv.display()
        );
    }
    if !bin.join(program).is_file() {
        let pip = bin.join("pip");
        let installed = Command::new(&pip).args(["install", "--quiet", requirement]).status();
        assert!(installed.is_ok_and(|s| s.success()), "{} install {requirement} failed", pip.display());
    }
    (bin.join(program), bin.join("python3"))
}
