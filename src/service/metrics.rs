//! Prometheus text metrics: requests and their latencies by route and
//! status, plans computed and failed, the worker queue's depth. Each
//! request also gets a request id (taken from `x-request-id` or made up),
//! carried by its log span and echoed in the response.

use super::App;
use super::auth::random_hex;
use axum::extract::{MatchedPath, Request, State};
use axum::http::{HeaderValue, Method};
use axum::middleware::Next;
use axum::response::Response;
use std::collections::BTreeMap;
use std::fmt::Write;
use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;
use tracing::Instrument;

/// Upper bounds of the latency histogram's buckets, s.
const BUCKETS_S: [f64; 10] = [0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 10.0];

#[derive(Default)]
struct Histogram {
    counts: [u64; BUCKETS_S.len()],
    count: u64,
    sum_s: f64,
}

/// The service's counters.
#[derive(Default)]
pub(crate) struct Metrics {
    /// (method, route, status) → count.
    requests: Mutex<BTreeMap<(String, String, u16), u64>>,
    /// (method, route) → latency histogram.
    latency: Mutex<BTreeMap<(String, String), Histogram>>,
    pub(crate) plans_computed: AtomicU64,
    pub(crate) plans_failed: AtomicU64,
    pub(crate) plans_rejected_busy: AtomicU64,
    pub(crate) plans_timed_out: AtomicU64,
}

impl Metrics {
    fn record(&self, method: &str, route: &str, status: u16, seconds: f64) {
        if let Ok(mut r) = self.requests.lock() {
            *r.entry((method.to_owned(), route.to_owned(), status)).or_default() += 1;
        }
        if let Ok(mut l) = self.latency.lock() {
            let h = l.entry((method.to_owned(), route.to_owned())).or_default();
            for (count, bound) in h.counts.iter_mut().zip(BUCKETS_S) {
                if seconds <= bound {
                    *count += 1;
                }
            }
            h.count += 1;
            h.sum_s += seconds;
        }
    }

    /// The Prometheus text exposition, with the queue depth and capacity given.
    pub(crate) fn render(&self, queued: usize, capacity: usize) -> String {
        let mut out = String::new();
        out.push_str("# HELP velopace_http_requests_total HTTP requests answered, by route and status.\n");
        out.push_str("# TYPE velopace_http_requests_total counter\n");
        if let Ok(r) = self.requests.lock() {
            for ((method, route, status), n) in r.iter() {
                let _ = writeln!(out, "velopace_http_requests_total{{method=\"{method}\",route=\"{route}\",status=\"{status}\"}} {n}");
            }
        }
        out.push_str("# HELP velopace_http_request_duration_seconds Time to answer, by route.\n");
        out.push_str("# TYPE velopace_http_request_duration_seconds histogram\n");
        if let Ok(l) = self.latency.lock() {
            for ((method, route), h) in l.iter() {
                let labels = format!("method=\"{method}\",route=\"{route}\"");
                for (count, bound) in h.counts.iter().zip(BUCKETS_S) {
                    let _ = writeln!(out, "velopace_http_request_duration_seconds_bucket{{{labels},le=\"{bound}\"}} {count}");
                }
                let _ = writeln!(out, "velopace_http_request_duration_seconds_bucket{{{labels},le=\"+Inf\"}} {}", h.count);
                let _ = writeln!(out, "velopace_http_request_duration_seconds_sum{{{labels}}} {}", h.sum_s);
                let _ = writeln!(out, "velopace_http_request_duration_seconds_count{{{labels}}} {}", h.count);
            }
        }
        let counters = [
            ("velopace_plans_computed_total", "Plans computed and stored.", &self.plans_computed),
            ("velopace_plans_failed_total", "Plan requests the engine could not plan (infeasible, invalid).", &self.plans_failed),
            (
                "velopace_plans_rejected_busy_total",
                "Requests (plans, course files) refused because the worker queue was full.",
                &self.plans_rejected_busy,
            ),
            ("velopace_plans_timed_out_total", "Plans cancelled at their time limit.", &self.plans_timed_out),
        ];
        for (name, help, value) in counters {
            let _ = writeln!(out, "# HELP {name} {help}\n# TYPE {name} counter\n{name} {}", value.load(Ordering::Relaxed));
        }
        let _ = writeln!(
            out,
            "# HELP velopace_queue_depth Jobs waiting for a worker.\n# TYPE velopace_queue_depth gauge\nvelopace_queue_depth {queued}"
        );
        let _ = writeln!(
            out,
            "# HELP velopace_queue_capacity Jobs the queue holds.\n# TYPE velopace_queue_capacity gauge\nvelopace_queue_capacity {capacity}"
        );
        out
    }
}

/// The method as a metrics label: the standard ones by name, any other as
/// `other`, so that no client can grow the label set.
fn method_label(method: &Method) -> &'static str {
    match *method {
        Method::GET => "GET",
        Method::HEAD => "HEAD",
        Method::POST => "POST",
        Method::PUT => "PUT",
        Method::PATCH => "PATCH",
        Method::DELETE => "DELETE",
        Method::OPTIONS => "OPTIONS",
        _ => "other",
    }
}

/// A client's `x-request-id`, if it is 1 to 64 characters of letters,
/// digits, `-`, `_`, `.` and `:` — nothing that could forge a log line.
fn client_request_id(value: &HeaderValue) -> Option<&str> {
    let id = value.to_str().ok()?;
    let safe = |c: char| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.' | ':');
    (!id.is_empty() && id.len() <= 64 && id.chars().all(safe)).then_some(id)
}

/// Middleware: request id, log span, and the request's count and latency.
pub(crate) async fn track(State(app): State<App>, request: Request, next: Next) -> Response {
    let started = Instant::now();
    let method = method_label(request.method());
    let route = request.extensions().get::<MatchedPath>().map_or("unmatched", |p| p.as_str()).to_owned();
    let id = request.headers().get("x-request-id").and_then(client_request_id).map_or_else(|| random_hex(8), str::to_owned);
    let span = tracing::info_span!("request", id = %id, method = %method, route = %route);
    let mut response = next.run(request).instrument(span.clone()).await;
    let seconds = started.elapsed().as_secs_f64();
    let status = response.status().as_u16();
    span.in_scope(|| tracing::info!(status, ms = seconds * 1000.0, "answered"));
    app.metrics.record(method, &route, status, seconds);
    if let Ok(v) = HeaderValue::from_str(&id) {
        response.headers_mut().insert("x-request-id", v);
    }
    response
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn labels_come_from_a_closed_set() {
        assert_eq!(method_label(&Method::GET), "GET");
        for odd in ["FOO", "PROPFIND", "X1"] {
            assert_eq!(method_label(&Method::from_bytes(odd.as_bytes()).unwrap()), "other");
        }
    }

    #[test]
    fn request_ids_are_taken_only_when_safe() {
        let id = |s: &str| client_request_id(&HeaderValue::from_str(s).unwrap()).map(str::to_owned);
        assert_eq!(id("abc-123_x.y:z").as_deref(), Some("abc-123_x.y:z"));
        for forged in ["a b", "x} status=200", "a\"b", "", &"a".repeat(65), "é"] {
            let Ok(value) = HeaderValue::from_str(forged) else { continue };
            assert_eq!(client_request_id(&value), None, "{forged:?}");
        }
    }
}
