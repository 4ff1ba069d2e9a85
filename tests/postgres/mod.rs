//! A throwaway PostgreSQL cluster for the tests that run the service on
//! PostgreSQL: made once per test process with Debian's `initdb` (from
//! `PATH` or `/usr/lib/postgresql/*/bin`; `.ci/run` installs the
//! `postgresql` package), in a temporary directory, on a free local port,
//! as the `postgres` user when the tests run as root, taking TLS with a
//! self-signed certificate (`openssl`) as well as plain connections. It stops, and its
//! directory goes, when the test process ends: the server runs under a
//! shell that waits on a pipe the process holds.
//!
//! Without PostgreSQL on the machine the PostgreSQL half of a test is
//! skipped with a message on stderr (never silently), unless
//! `VELOPACE_REQUIRE_POSTGRES` is set (`.ci/run` sets it): then it fails.

#![allow(dead_code)]

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Mutex, OnceLock};
use std::time::{Duration, Instant};

/// A running cluster: its port, and the shell whose stdin ends it.
struct Cluster {
    port: u16,
    _keeper: Mutex<Child>,
}

static CLUSTER: OnceLock<Option<Cluster>> = OnceLock::new();
static DATABASES: AtomicUsize = AtomicUsize::new(0);

/// The directory of PostgreSQL's server programs, if installed.
fn binaries() -> Option<PathBuf> {
    let on_path = std::env::var_os("PATH")
        .and_then(|p| std::env::split_paths(&p).find(|d| d.join("initdb").is_file() && d.join("postgres").is_file()));
    if on_path.is_some() {
        return on_path;
    }
    let mut versions: Vec<PathBuf> =
        std::fs::read_dir("/usr/lib/postgresql").ok()?.filter_map(|e| Some(e.ok()?.path().join("bin"))).collect();
    versions.sort_by_key(|p| p.parent().and_then(|v| v.file_name()?.to_str()?.parse::<u32>().ok()).unwrap_or(0));
    versions.into_iter().rev().find(|d| d.join("initdb").is_file())
}

fn is_root() -> bool {
    Command::new("id").arg("-u").output().is_ok_and(|o| o.stdout.trim_ascii() == b"0")
}

/// `program`, run as the `postgres` user when the tests run as root
/// (PostgreSQL refuses to run as root).
fn as_server_user(program: &Path, root: bool) -> Command {
    if root {
        let mut c = Command::new("runuser");
        c.args(["-u", "postgres", "--"]).arg(program);
        c
    } else {
        Command::new(program)
    }
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

fn start() -> Option<Cluster> {
    let Some(bin) = binaries() else {
        assert!(
            std::env::var_os("VELOPACE_REQUIRE_POSTGRES").is_none(),
            "VELOPACE_REQUIRE_POSTGRES is set but no PostgreSQL server programs (initdb) are on PATH or in /usr/lib/postgresql"
        );
        let _ = writeln!(
            std::io::stderr(),
            "SKIPPED the PostgreSQL part: no PostgreSQL server programs (initdb) on PATH or in /usr/lib/postgresql \
             (Debian: apt-get install postgresql; .ci/run does)"
        );
        return None;
    };
    let root = is_root();
    let dir = std::env::temp_dir().join(format!("velopace-pg-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    if root {
        let chown = Command::new("chown").arg("postgres:").arg(&dir).status().unwrap();
        assert!(chown.success(), "chown postgres {}", dir.display());
    }
    let init = as_server_user(&bin.join("initdb"), root)
        // The default collation of a real server (ICU's en-US), not C: a text
        // column that must sort bytewise has to say so (COLLATE "C").
        .args(["--auth=trust", "--username=velopace", "--encoding=UTF8", "--locale=C.UTF-8"])
        .args(["--locale-provider=icu", "--icu-locale=en-US", "-D"])
        .arg(dir.join("data"))
        .output()
        .expect("initdb runs");
    assert!(init.status.success(), "initdb failed: {}", String::from_utf8_lossy(&init.stderr));
    // A self-signed certificate, so that clients can also connect over TLS
    // (`sslmode=require`), as to a managed PostgreSQL.
    let made = as_server_user(Path::new("openssl"), root)
        .args(["req", "-x509", "-newkey", "rsa:2048", "-nodes", "-days", "2", "-subj", "/CN=localhost", "-keyout"])
        .arg(dir.join("server.key"))
        .arg("-out")
        .arg(dir.join("server.crt"))
        .output()
        .expect("openssl runs");
    assert!(made.status.success(), "openssl failed: {}", String::from_utf8_lossy(&made.stderr));
    let port = free_port();
    // The shell starts the server, waits until its stdin closes (this
    // process ended), then stops the server and removes the cluster.
    let script = r#""$3/postgres" -D "$1/data" -p "$2" -k "$1" -c listen_addresses=127.0.0.1 -c fsync=off -c max_connections=300 \
  -c ssl=on -c ssl_cert_file="$1/server.crt" -c ssl_key_file="$1/server.key" >"$1/log" 2>&1 &
pid=$!
read _
kill -INT "$pid"
wait "$pid"
rm -rf "$1""#;
    let keeper = as_server_user(Path::new("/bin/sh"), root)
        .args(["-c", script, "sh"])
        .arg(&dir)
        .arg(port.to_string())
        .arg(&bin)
        .stdin(Stdio::piped())
        .stdout(Stdio::null())
        .spawn()
        .expect("the PostgreSQL keeper starts");
    let deadline = Instant::now() + Duration::from_secs(60);
    while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
        let log = || std::fs::read_to_string(dir.join("log")).unwrap_or_default();
        assert!(Instant::now() < deadline, "PostgreSQL did not listen on {port}: {}", log());
        std::thread::sleep(Duration::from_millis(100));
    }
    Some(Cluster { port, _keeper: Mutex::new(keeper) })
}

/// The URL of a new, empty database on the cluster (started on first use),
/// or `None` when the machine has no PostgreSQL.
pub async fn fresh_database(name: &str) -> Option<String> {
    let port = CLUSTER.get_or_init(start).as_ref()?.port;
    let db = format!("{}_{}", name.replace(|c: char| !c.is_ascii_alphanumeric(), "_"), DATABASES.fetch_add(1, Ordering::Relaxed));
    let admin = format!("postgres://velopace@127.0.0.1:{port}/postgres");
    // The server may still be finishing its start-up when it first listens.
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        use sqlx::Connection;
        match sqlx::PgConnection::connect(&admin).await {
            Ok(mut conn) => {
                sqlx::raw_sql(sqlx::AssertSqlSafe(format!("CREATE DATABASE \"{db}\""))).execute(&mut conn).await.unwrap();
                conn.close().await.unwrap();
                break;
            }
            Err(_) if Instant::now() < deadline => tokio::time::sleep(Duration::from_millis(100)).await,
            Err(e) => panic!("cannot reach the test PostgreSQL on {port}: {e}"),
        }
    }
    Some(format!("postgres://velopace@127.0.0.1:{port}/{db}"))
}
