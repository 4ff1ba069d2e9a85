//! The HTTP/1.1 front door: accepts connections up to a limit, closes any
//! that sends no complete request header in time (idle keep-alive ones
//! included), and stops within a bounded grace period. At the limit the
//! longest-idle connection is closed to make room, so a flood of idle
//! sockets can neither exhaust the file descriptors nor lock out the
//! clients that have something to ask; a connection with a request in
//! progress is never closed for room.

use axum::Router;
use hyper::body::Incoming;
use hyper_util::rt::{TokioIo, TokioTimer};
use std::collections::HashMap;
use std::future::Future;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tokio::net::TcpListener;
use tokio::sync::{Notify, watch};
use tower::ServiceExt;

/// Bounds on the connections of [`serve`].
#[derive(Debug, Clone, Copy)]
pub struct ConnectionLimits {
    /// Open connections at most.
    pub max_connections: usize,
    /// A connection that has not sent a complete request header this long
    /// after it opened or after its last answer is closed.
    pub header_read_timeout: Duration,
    /// How long in-flight requests may run on after the shutdown signal.
    pub shutdown_grace: Duration,
}

impl Default for ConnectionLimits {
    fn default() -> Self {
        Self { max_connections: 512, header_read_timeout: Duration::from_secs(10), shutdown_grace: Duration::from_secs(30) }
    }
}

/// One open connection, as the accept loop sees it.
struct Tracked {
    /// Requests being answered on it now.
    busy: AtomicUsize,
    /// When it last finished an answer (or opened), ms since the server started.
    idle_since_ms: AtomicU64,
    /// Told to close (to make room or at shutdown).
    close: Notify,
}

/// The open connections by id.
#[derive(Default)]
struct Registry {
    open: Mutex<HashMap<u64, Arc<Tracked>>>,
    /// Signalled whenever a connection ends.
    ended: Notify,
}

impl Registry {
    fn len(&self) -> usize {
        self.open.lock().map_or(0, |o| o.len())
    }

    /// Tells the idle connection that has waited longest to close, and
    /// stops counting it; false if every connection has a request in progress.
    fn close_longest_idle(&self) -> bool {
        let Ok(mut open) = self.open.lock() else { return false };
        let oldest = open
            .iter()
            .filter(|(_, c)| c.busy.load(Ordering::Acquire) == 0)
            .min_by_key(|(_, c)| c.idle_since_ms.load(Ordering::Acquire))
            .map(|(&id, _)| id);
        match oldest.and_then(|id| open.remove(&id)) {
            Some(c) => {
                c.close.notify_one();
                true
            }
            None => false,
        }
    }
}

/// Serves `router` on `listener` until `shutdown` resolves, then lets the
/// requests in progress finish for at most `limits.shutdown_grace`.
pub async fn serve(listener: TcpListener, router: Router, limits: ConnectionLimits, shutdown: impl Future<Output = ()>) {
    let registry = Arc::new(Registry::default());
    let started = Instant::now();
    let (stop_tx, stop_rx) = watch::channel(false);
    let mut next_id = 0_u64;
    tokio::pin!(shutdown);
    loop {
        let accepted = tokio::select! {
            accepted = listener.accept() => accepted,
            () = &mut shutdown => break,
        };
        let stream = match accepted {
            Ok((stream, _)) => stream,
            Err(e) => {
                // Out of descriptors or a connection reset before it was
                // taken: wait a moment rather than spin.
                tracing::warn!(error = %e, "cannot accept a connection");
                tokio::time::sleep(Duration::from_millis(50)).await;
                continue;
            }
        };
        if registry.len() >= limits.max_connections && !registry.close_longest_idle() {
            // Every connection is answering a request: refuse this one.
            tracing::warn!(limit = limits.max_connections, "connection limit reached; connection refused");
            drop(stream);
            continue;
        }
        let _ = stream.set_nodelay(true);
        let tracked =
            Arc::new(Tracked { busy: AtomicUsize::new(0), idle_since_ms: AtomicU64::new(elapsed_ms(started)), close: Notify::new() });
        next_id += 1;
        let id = next_id;
        if let Ok(mut open) = registry.open.lock() {
            open.insert(id, tracked.clone());
        }
        tokio::spawn(connection(stream, router.clone(), tracked, registry.clone(), id, limits, started, stop_rx.clone()));
    }
    drop(listener);
    let _ = stop_tx.send(true);
    let deadline = tokio::time::sleep(limits.shutdown_grace);
    tokio::pin!(deadline);
    while registry.len() > 0 {
        let ended = registry.ended.notified();
        tokio::select! {
            () = ended => {}
            () = tokio::time::sleep(Duration::from_millis(100)) => {}
            () = &mut deadline => {
                tracing::warn!(open = registry.len(), "shutdown grace period over; closing the remaining connections");
                break;
            }
        }
    }
}

fn elapsed_ms(started: Instant) -> u64 {
    u64::try_from(started.elapsed().as_millis()).unwrap_or(u64::MAX)
}

/// Serves one connection until the client leaves, it times out, it is
/// told to make room, or the server stops.
#[allow(clippy::too_many_arguments)]
async fn connection(
    stream: tokio::net::TcpStream,
    router: Router,
    tracked: Arc<Tracked>,
    registry: Arc<Registry>,
    id: u64,
    limits: ConnectionLimits,
    started: Instant,
    mut stop: watch::Receiver<bool>,
) {
    let per_request = tracked.clone();
    let service = hyper::service::service_fn(move |request: hyper::Request<Incoming>| {
        per_request.busy.fetch_add(1, Ordering::AcqRel);
        let answer = router.clone().oneshot(request.map(axum::body::Body::new));
        let tracked = per_request.clone();
        // Boxed, so that the connection is `Unpin` and can be polled without
        // shutting its socket (see `linger`).
        Box::pin(async move {
            let response = answer.await;
            tracked.idle_since_ms.store(elapsed_ms(started), Ordering::Release);
            tracked.busy.fetch_sub(1, Ordering::AcqRel);
            response
        })
    });
    let mut builder = hyper::server::conn::http1::Builder::new();
    builder.timer(TokioTimer::new()).header_read_timeout(limits.header_read_timeout);
    let mut conn = builder.serve_connection(TokioIo::new(stream), service);
    let made_room = tracked.close.notified();
    tokio::pin!(made_room);
    let stopping = async move {
        let _ = stop.wait_for(|stopping| *stopping).await;
    };
    tokio::select! {
        result = std::future::poll_fn(|cx| conn.poll_without_shutdown(cx)) => {
            match result {
                // The answer is out; the client may still be sending a body
                // the server refused (413): let it see the answer.
                Ok(()) => linger(conn.into_parts().io.into_inner()).await,
                Err(e) => tracing::debug!(error = %e, "connection ended"),
            }
        }
        () = &mut made_room => {
            tracing::debug!("idle connection closed to make room");
        }
        () = stopping => {
            // Finish the request in progress, take no other.
            std::pin::Pin::new(&mut conn).graceful_shutdown();
            let _ = std::future::poll_fn(|cx| conn.poll_without_shutdown(cx)).await;
        }
    }
    if let Ok(mut open) = registry.open.lock() {
        open.remove(&id);
    }
    registry.ended.notify_waiters();
}

/// How long, and for how many bytes, a closing connection still reads what
/// its client sends.
const LINGER: Duration = Duration::from_secs(2);
const LINGER_BYTES: usize = 32 << 20;

/// Closes a connection the way a client can read its last answer: sends
/// the end of the stream, then reads and drops what the client still sends
/// for a bounded time. Closing a socket with unread data resets it, and a
/// reset can destroy an answer the client has not read yet (a 413 to a
/// client still uploading).
async fn linger(mut stream: tokio::net::TcpStream) {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    if stream.shutdown().await.is_err() {
        return;
    }
    let mut buffer = vec![0u8; 64 << 10];
    let mut read = 0;
    let _ = tokio::time::timeout(LINGER, async {
        while read < LINGER_BYTES {
            match stream.read(&mut buffer).await {
                Ok(0) | Err(_) => break,
                Ok(n) => read += n,
            }
        }
    })
    .await;
}
