//! What the tests that talk to the server over real TCP share: the server
//! itself (the router behind `connections::serve`, on a temporary SQLite
//! file), started and stopped.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::Duration;
use tokio::net::TcpListener;
use tokio::sync::oneshot;
use velopace::service::connections::{ConnectionLimits, serve};
use velopace::service::{Config, Service};

/// A fresh directory for one test's database.
pub fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("velopace-{name}-{}-{:?}", std::process::id(), std::time::Instant::now()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// A running server: its address, first key and what stops it.
pub struct Server {
    pub addr: SocketAddr,
    pub key: String,
    stop: Option<oneshot::Sender<()>>,
    done: tokio::task::JoinHandle<()>,
}

impl Server {
    /// Starts the service on `config` (a database that has no key yet) and
    /// serves it on a free local port.
    pub async fn start(config: Config, limits: ConnectionLimits) -> Self {
        let service = Service::start(config).await.unwrap();
        let key = service.first_key.clone().expect("a fresh database makes a key").0;
        let listener = TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = listener.local_addr().unwrap();
        let router = service.router();
        let (stop, stopped) = oneshot::channel::<()>();
        let done = tokio::spawn(async move {
            serve(listener, router, limits, async {
                let _ = stopped.await;
            })
            .await;
            service.shutdown().await;
        });
        Self { addr, key, stop: Some(stop), done }
    }

    /// Sends the shutdown signal and waits (at most `within`) for the
    /// server and the service to finish.
    pub async fn stop(mut self, within: Duration) {
        if let Some(stop) = self.stop.take() {
            let _ = stop.send(());
        }
        tokio::time::timeout(within, self.done).await.expect("the server stops within its grace period").unwrap();
    }
}
