//! The same answers from either backend: one client session — keys,
//! riders, courses, plans, lists and pages, cues, exports, a batch, rides,
//! refusals — played against a server on a fresh SQLite file and one on a
//! fresh PostgreSQL database, every status, content type and body compared
//! byte for byte. Only what is made new each time differs, and is replaced
//! before the comparison: ids and keys by the order they first appear in,
//! creation times and page cursors by a mark.

use axum::Router;
use axum::body::Body;
use axum::http::{Method, Request, header};
use serde_json::{Value, json};
use std::collections::HashMap;
use std::time::Duration;
use tower::ServiceExt;
use velopace::service::store::Database;
use velopace::service::{Config, Service};

mod postgres;

const RESEARCH: &str = include_str!("../courses/research-10km.json");
const RIDER: &str = r#"{"mass_kg": 80, "cda_m2": 0.258, "crr": 0.004, "drivetrain_efficiency": 1.0, "bearing_losses": false}"#;

/// One answer as the comparison sees it: what was asked, then the status,
/// content type and body.
type Answer = (String, u16, String, String);

struct Session {
    router: Router,
    key: String,
    answers: Vec<Answer>,
}

impl Session {
    /// Sends a request, records its answer and hands back the body (JSON
    /// when it parses, else null) and the `Location` header.
    async fn send(&mut self, method: Method, uri: &str, content_type: &str, body: Vec<u8>) -> (Value, Option<String>) {
        let mut request = Request::builder().method(method.clone()).uri(uri).header(header::AUTHORIZATION, format!("Bearer {}", self.key));
        if !content_type.is_empty() {
            request = request.header(header::CONTENT_TYPE, content_type);
        }
        let response = self.router.clone().oneshot(request.body(Body::from(body)).unwrap()).await.unwrap();
        let status = response.status().as_u16();
        let header_text = |name| response.headers().get(name).map(|v| v.to_str().unwrap().to_owned());
        let (kind, location) = (header_text(header::CONTENT_TYPE).unwrap_or_default(), header_text(header::LOCATION));
        let bytes = axum::body::to_bytes(response.into_body(), usize::MAX).await.unwrap();
        let text = String::from_utf8_lossy(&bytes).into_owned();
        self.answers.push((format!("{method} {uri}"), status, kind, text.clone()));
        (serde_json::from_str(&text).unwrap_or(Value::Null), location)
    }

    async fn json(&mut self, method: Method, uri: &str, body: &Value) -> Value {
        self.send(method, uri, "application/json", body.to_string().into_bytes()).await.0
    }

    async fn get(&mut self, uri: &str) -> Value {
        self.send(Method::GET, uri, "", Vec::new()).await.0
    }
}

/// The session, on a service over `database`: every answer in order.
async fn session(database: Database) -> Vec<Answer> {
    let config = Config { workers: 2, queue: 8, ..Config::new(database) };
    let service = Service::start(config).await.unwrap();
    let (key, bundled) = service.first_key.clone().expect("a fresh database makes a key");
    let research = bundled.iter().find(|(name, _)| name == "research-10km").expect("the research course is bundled").1.clone();
    let mut s = Session { router: service.router(), key, answers: Vec::new() };

    s.get("/readyz").await;
    s.get("/v1/keys").await;
    let made = s.json(Method::POST, "/v1/keys", &json!({"name": "phone"})).await;
    s.get("/v1/keys").await;
    s.send(Method::DELETE, &format!("/v1/keys/{}", made["id"].as_str().unwrap()), "", Vec::new()).await;

    // Riders: made, refused, listed, replaced.
    let rider: Value = serde_json::from_str(RIDER).unwrap();
    let ana = s
        .json(Method::POST, "/v1/riders", &json!({"name": "Ana", "rider": rider, "limits": {"mean_power_w": 289, "max_power_w": 318}}))
        .await;
    let rider_id = ana["id"].as_str().unwrap().to_owned();
    s.json(Method::POST, "/v1/riders", &json!({"name": "Bo", "rider": {"mass_kg": -80, "cda_m2": 0.25}})).await;
    s.get("/v1/riders").await;
    s.json(
        Method::PUT,
        &format!("/v1/riders/{rider_id}"),
        &json!({"name": "Ana B", "rider": rider, "limits": {"mean_power_w": 289, "max_power_w": 318}}),
    )
    .await;
    s.get(&format!("/v1/riders/{rider_id}")).await;

    // Courses: JSON and a GPX file, renamed, read, refused.
    let course: Value = serde_json::from_str(RESEARCH).unwrap();
    s.json(Method::POST, "/v1/courses", &json!({"name": "research", "course": course})).await;
    let gpx = std::fs::read(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/ardennes-4078723797.gpx")).unwrap();
    let ardennes = s.send(Method::POST, "/v1/courses?name=ardennes", "application/gpx+xml", gpx).await.0;
    let ardennes_id = ardennes["id"].as_str().unwrap().to_owned();
    s.json(Method::PATCH, &format!("/v1/courses/{ardennes_id}"), &json!({"name": "Ardennes"})).await;
    s.get(&format!("/v1/courses/{ardennes_id}")).await;
    s.send(Method::POST, "/v1/courses", "application/gpx+xml", b"<gpx><trk><trkseg>".to_vec()).await;

    // Plans: by stored ids, inline, refused; read, listed, filtered, paged.
    let by_ids = json!({"rider_id": rider_id, "course": {"course_id": research}, "options": {"include_profile": false}});
    let (_, first) = s.send(Method::POST, "/v1/plans", "application/json", by_ids.to_string().into_bytes()).await;
    let inline = json!({"rider": rider, "course": course, "limits": {"mean_power_w": 250}, "strategy": "constant"});
    s.json(Method::POST, "/v1/plans", &inline).await;
    s.json(Method::POST, "/v1/plans", &json!({"rider": rider, "course": {"course_id": "c_0000000000000000"}})).await;
    let plan = first.expect("a stored plan has a location");
    s.get(&plan).await;
    s.get(&format!("{plan}/cues")).await;
    s.get(&format!("{plan}/export?format=zwo&ftp_w=300")).await;
    s.get("/v1/plans").await;
    s.get(&format!("/v1/plans?rider_id={rider_id}")).await;
    let mut uri = "/v1/plans?limit=1".to_owned();
    while let Some(cursor) = s.get(&uri).await["next_cursor"].as_str().map(str::to_owned) {
        uri = format!("/v1/plans?limit=1&cursor={cursor}");
    }

    // A batch, run to the end.
    let items: Vec<Value> = (0..3)
        .map(|i| {
            json!({"rider_id": rider_id, "course": {"course_id": research},
        "limits": {"mean_power_w": 270 + 5 * i}, "options": {"include_profile": false}})
        })
        .collect();
    let (_, location) = s.send(Method::POST, "/v1/batches", "application/json", json!({"items": items}).to_string().into_bytes()).await;
    let batch = location.expect("a batch has a location");
    let mut waited = Duration::ZERO;
    loop {
        let router = s.router.clone();
        let request =
            Request::builder().uri(&batch).header(header::AUTHORIZATION, format!("Bearer {}", s.key)).body(Body::empty()).unwrap();
        let response = router.oneshot(request).await.unwrap();
        let body: Value = serde_json::from_slice(&axum::body::to_bytes(response.into_body(), usize::MAX).await.unwrap()).unwrap();
        if body["status"] == "complete" {
            break;
        }
        assert!(waited < Duration::from_secs(120), "the batch did not finish: {body}");
        tokio::time::sleep(Duration::from_millis(50)).await;
        waited += Duration::from_millis(50);
    }
    s.get(&batch).await;
    s.get("/v1/batches").await;

    // Rides: a recorded ride uploaded, read and predicted.
    let fit = std::fs::read(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/edge810-vector-2013-08-16.fit")).unwrap();
    let ride = s.send(Method::POST, "/v1/rides?name=Edge", "application/vnd.ant.fit", fit).await.0;
    let ride_id = ride["id"].as_str().unwrap().to_owned();
    s.get("/v1/rides").await;
    s.json(Method::POST, &format!("/v1/rides/{ride_id}/prediction"), &json!({"rider_id": rider_id})).await;

    // Ids no row can hold (PostgreSQL text cannot hold NUL): not found,
    // alike on both backends, never a database error.
    s.get("/v1/riders/r_%00").await;
    s.get("/v1/plans?rider_id=%00").await;
    s.get("/v1/plans?cursor=000900").await;
    s.json(Method::POST, "/v1/plans", &json!({"rider_id": "r_\u{0}", "course": {"course_id": research}})).await;
    s.json(Method::POST, "/v1/plans", &json!({"rider": rider, "course": {"course_id": "\u{0}"}})).await;
    s.json(Method::POST, &format!("/v1/rides/{ride_id}/prediction"), &json!({"rider_id": "\u{0}"})).await;
    s.json(Method::POST, &format!("/v1/riders/{rider_id}/calibrations"), &json!({"ride_ids": ["d_\u{0}"]})).await;

    // Deleted, gone.
    s.send(Method::DELETE, &plan, "", Vec::new()).await;
    s.get(&plan).await;
    s.send(Method::DELETE, &format!("/v1/riders/{rider_id}"), "", Vec::new()).await;
    s.get("/v1/riders").await;
    service.shutdown().await;
    s.answers
}

/// Whether `bytes[at..]` starts with an id (`x_` and 16 hex digits) or a
/// key (`vp_` and 32), standing alone: its length.
fn made_token(bytes: &[u8], at: usize) -> Option<usize> {
    let hex =
        |from: usize, n: usize| bytes.len() >= from + n && bytes[from..from + n].iter().all(|b| matches!(b, b'0'..=b'9' | b'a'..=b'f'));
    let alone = |end: usize| bytes.get(end).is_none_or(|b| !b.is_ascii_alphanumeric());
    if at > 0 && bytes[at - 1].is_ascii_alphanumeric() {
        return None;
    }
    if bytes[at..].starts_with(b"vp_") && hex(at + 3, 32) && alone(at + 35) {
        return Some(35);
    }
    let id = bytes.len() > at + 1 && bytes[at].is_ascii_lowercase() && bytes[at + 1] == b'_';
    (id && hex(at + 2, 16) && alone(at + 18)).then_some(18)
}

/// Whether `bytes[at..]` starts with a creation time, `YYYY-MM-DDTHH:MM:SS.mmmZ`.
fn made_time(bytes: &[u8], at: usize) -> bool {
    const SHAPE: &[u8] = b"dddd-dd-ddTdd:dd:dd.dddZ";
    bytes.len() >= at + SHAPE.len() && SHAPE.iter().zip(&bytes[at..]).all(|(s, b)| if *s == b'd' { b.is_ascii_digit() } else { s == b })
}

/// Each answer with what is made new each time replaced: ids and keys by
/// their order of first appearance (`<id 3>`), creation times by `<time>`
/// and page cursors by `<cursor>`.
fn normalised(answers: &[Answer]) -> Vec<Answer> {
    let mut seen: HashMap<String, String> = HashMap::new();
    let mut replace = |text: &str| {
        let bytes = text.as_bytes();
        let mut out = String::with_capacity(text.len());
        let mut at = 0;
        while at < bytes.len() {
            let token = made_token(bytes, at).map(|n| ("id", n)).or_else(|| made_time(bytes, at).then_some(("time", 24)));
            match token {
                // Two rows made in the same millisecond share a time on one
                // run and not on another: times are only marked.
                Some(("time", n)) => {
                    out.push_str("<time>");
                    at += n;
                }
                Some((kind, n)) => {
                    let next = seen.len() + 1;
                    out.push_str(seen.entry(text[at..at + n].to_owned()).or_insert_with(|| format!("<{kind} {next}>")));
                    at += n;
                }
                None => {
                    let c = text[at..].chars().next().unwrap();
                    out.push(c);
                    at += c.len_utf8();
                }
            }
        }
        out
    };
    answers
        .iter()
        .map(|(asked, status, kind, body)| {
            let mut body = replace(body);
            let mut asked = replace(asked);
            for text in [&mut body, &mut asked] {
                for marker in ["\"next_cursor\":\"", "cursor="] {
                    let mut from = 0;
                    while let Some(found) = text[from..].find(marker) {
                        let start = from + found + marker.len();
                        let end = text[start..].find(['"', '&']).map_or(text.len(), |e| start + e);
                        text.replace_range(start..end, "<cursor>");
                        from = start + "<cursor>".len();
                    }
                }
            }
            (asked, *status, kind.clone(), body)
        })
        .collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sqlite_and_postgres_answer_the_same() {
    let Some(url) = postgres::fresh_database("same_answers").await else { return };
    let dir = std::env::temp_dir().join(format!("velopace-backends-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let on_sqlite = normalised(&session(Database::Sqlite(dir.join("velopace.db"))).await);
    let on_postgres = normalised(&session(Database::Postgres(url)).await);
    let _ = std::fs::remove_dir_all(&dir);
    assert!(on_sqlite.len() > 30, "the session ran: {} answers", on_sqlite.len());
    let statuses: Vec<u16> = on_sqlite.iter().map(|a| a.1).collect();
    assert!(on_sqlite.iter().chain(&on_postgres).all(|a| a.1 < 500), "no answer is a server error");
    for expected in [200, 201, 202, 204, 404, 422] {
        assert!(statuses.contains(&expected), "the session met {expected}: {statuses:?}");
    }
    assert_eq!(on_sqlite.len(), on_postgres.len());
    for (a, b) in on_sqlite.iter().zip(&on_postgres) {
        assert_eq!(a.0, b.0, "the same request");
        assert_eq!((a.1, &a.2), (b.1, &b.2), "{}: status and content type", a.0);
        assert!(a.3 == b.3, "{}: the bodies differ\nSQLite:     {}\nPostgreSQL: {}", a.0, a.3, b.3);
    }
}

/// A PostgreSQL that asks for TLS, as managed ones do: `sslmode=require`
/// in the URL connects encrypted, and the service runs on it.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn postgres_over_tls() {
    let Some(url) = postgres::fresh_database("tls").await else { return };
    let url = format!("{url}?sslmode=require");
    let service = Service::start(Config::new(Database::Postgres(url.clone()))).await.unwrap();
    let (key, _) = service.first_key.clone().expect("a fresh database makes a key");
    let mut s = Session { router: service.router(), key, answers: Vec::new() };
    let rider: Value = serde_json::from_str(RIDER).unwrap();
    let made = s.json(Method::POST, "/v1/riders", &json!({"name": "Ana", "rider": rider})).await;
    let read = s.get(&format!("/v1/riders/{}", made["id"].as_str().unwrap())).await;
    assert_eq!(read["name"], "Ana");
    service.shutdown().await;
    // The server saw the connections encrypted.
    use sqlx::Connection;
    let mut db = sqlx::PgConnection::connect(&url).await.unwrap();
    let encrypted: bool = sqlx::query_scalar("SELECT ssl FROM pg_stat_ssl WHERE pid = pg_backend_pid()").fetch_one(&mut db).await.unwrap();
    assert!(encrypted, "sslmode=require connects over TLS");
}
