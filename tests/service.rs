//! The HTTP service end to end: the real router on a temporary database,
//! walked as a client would, against the OpenAPI document in `openapi/`.
//! Every test runs twice: on a SQLite file (module `sqlite`) and on a
//! database of a throwaway PostgreSQL cluster (module `on_postgres`).

use axum::Router;
use axum::body::Body;
use axum::http::{HeaderMap, Method, Request, StatusCode, header};
use serde_json::{Value, json};
use std::path::PathBuf;
use std::time::Duration;
use tower::ServiceExt;
use velopace::service::store::{Database, Store};
use velopace::service::{Config, OPENAPI_JSON, Service};

mod postgres;
mod schema;

const RESEARCH: &str = include_str!("../courses/research-10km.json");
const RIDER: &str = r#"{"mass_kg": 80, "cda_m2": 0.258, "crr": 0.004, "drivetrain_efficiency": 1.0, "bearing_losses": false}"#;
const LIMITS: &str = r#"{"mean_power_w": 289, "max_power_w": 318, "min_power_w": 260}"#;

/// A fresh database file in a directory of its own.
fn temp_db(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("velopace-test-{name}-{}-{:?}", std::process::id(), std::time::Instant::now()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join("velopace.db")
}

async fn start(database: &Database, workers: usize, queue: usize, limit_s: u64) -> Service {
    let config = Config { workers, queue, plan_time_limit: Duration::from_secs(limit_s), ..Config::new(database.clone()) };
    Service::start(config).await.unwrap()
}

/// A service on a fresh database: the service, its first key and its router.
async fn fresh(db: &Database, workers: usize, queue: usize, limit_s: u64) -> (Service, String, Router) {
    let service = start(db, workers, queue, limit_s).await;
    let (key, _) = service.first_key.clone().expect("a first start makes a key");
    let router = service.router();
    (service, key, router)
}

/// The research plan request with the rider and course inline.
fn research_request() -> Value {
    plan_request(serde_json::from_str(RIDER).unwrap(), serde_json::from_str(RESEARCH).unwrap())
}

struct Reply {
    status: StatusCode,
    headers: HeaderMap,
    body: Vec<u8>,
}

impl Reply {
    fn json(&self) -> Value {
        serde_json::from_slice(&self.body).unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(&self.body)))
    }
    fn text(&self) -> String {
        String::from_utf8_lossy(&self.body).into_owned()
    }
}

async fn call(router: &Router, method: Method, uri: &str, key: Option<&str>, content_type: Option<&str>, body: Vec<u8>) -> Reply {
    let mut request = Request::builder().method(method).uri(uri);
    if let Some(key) = key {
        request = request.header(header::AUTHORIZATION, format!("Bearer {key}"));
    }
    if let Some(ct) = content_type {
        request = request.header(header::CONTENT_TYPE, ct);
    }
    let response = router.clone().oneshot(request.body(Body::from(body)).unwrap()).await.unwrap();
    let status = response.status();
    let headers = response.headers().clone();
    let body = axum::body::to_bytes(response.into_body(), usize::MAX).await.unwrap().to_vec();
    Reply { status, headers, body }
}

async fn get(router: &Router, uri: &str, key: &str) -> Reply {
    call(router, Method::GET, uri, Some(key), None, Vec::new()).await
}

async fn post(router: &Router, uri: &str, key: &str, body: &Value) -> Reply {
    call(router, Method::POST, uri, Some(key), Some("application/json"), body.to_string().into_bytes()).await
}

fn openapi() -> Value {
    serde_json::from_str(OPENAPI_JSON).unwrap()
}

/// `value` fits the named schema of the OpenAPI document.
fn conforms(schema: &str, value: &Value) {
    let doc = openapi();
    assert!(doc["components"]["schemas"].get(schema).is_some(), "no schema {schema}");
    let broken = schema::violations(&doc, &json!({"$ref": format!("#/components/schemas/{schema}")}), value);
    assert!(broken.is_empty(), "{schema}:\n{}", broken.join("\n"));
}

fn problem_of(reply: &Reply, status: StatusCode) -> Value {
    assert_eq!(reply.status, status, "{}", reply.text());
    assert_eq!(reply.headers[header::CONTENT_TYPE], "application/problem+json");
    let p = reply.json();
    conforms("Problem", &p);
    p
}

fn plan_request(rider: Value, course: Value) -> Value {
    json!({"rider": rider, "course": course, "environment": {"air_density_kg_m3": 1.22},
           "limits": serde_json::from_str::<Value>(LIMITS).unwrap(), "options": {"include_profile": false}})
}

/// Every endpoint as a coach's app would use it.
async fn every_endpoint_walked_as_a_client(db: Database) {
    let service = start(&db, 2, 8, 60).await;
    let (key, bundled) = service.first_key.clone().expect("a first start makes a key");
    assert_eq!(bundled.len(), 3);
    let router = service.router();

    // Operations, no key needed.
    assert_eq!(call(&router, Method::GET, "/healthz", None, None, vec![]).await.status, StatusCode::OK);
    let ready = call(&router, Method::GET, "/readyz", None, None, vec![]).await;
    assert_eq!(ready.status, StatusCode::OK);
    conforms("Status", &ready.json());

    // No key, a wrong key → 401.
    problem_of(&call(&router, Method::GET, "/v1/riders", None, None, vec![]).await, StatusCode::UNAUTHORIZED);
    problem_of(&get(&router, "/v1/plans", "vp_not-a-key").await, StatusCode::UNAUTHORIZED);
    let lower = {
        let r = Request::builder().uri("/v1/plans").header(header::AUTHORIZATION, format!("bearer {key}"));
        router.clone().oneshot(r.body(Body::empty()).unwrap()).await.unwrap().status()
    };
    assert_eq!(lower, StatusCode::OK, "the scheme is case-insensitive");

    // Riders.
    let created = post(&router, "/v1/riders", &key, &json!({"name": "Ana", "rider": serde_json::from_str::<Value>(RIDER).unwrap()})).await;
    assert_eq!(created.status, StatusCode::CREATED, "{}", created.text());
    let rider = created.json();
    conforms("Rider", &rider);
    let rider_id = rider["id"].as_str().unwrap().to_owned();
    let bad = post(&router, "/v1/riders", &key, &json!({"name": "Bo", "rider": {"mass_kg": -80, "cda_m2": 0.25}})).await;
    assert_eq!(problem_of(&bad, StatusCode::UNPROCESSABLE_ENTITY)["pointer"], "/rider/mass_kg");
    let renamed = call(
        &router,
        Method::PUT,
        &format!("/v1/riders/{rider_id}"),
        Some(&key),
        Some("application/json"),
        json!({"name": "Ana B", "rider": serde_json::from_str::<Value>(RIDER).unwrap()}).to_string().into_bytes(),
    )
    .await;
    assert_eq!(renamed.json()["name"], "Ana B");
    let list = get(&router, "/v1/riders", &key).await.json();
    conforms("RiderList", &list);
    assert_eq!(list["riders"].as_array().unwrap().len(), 1);

    // Courses: JSON, a GPX file, a malformed GPX, a wrong content type.
    let course =
        post(&router, "/v1/courses", &key, &json!({"name": "research", "course": serde_json::from_str::<Value>(RESEARCH).unwrap()})).await;
    assert_eq!(course.status, StatusCode::CREATED, "{}", course.text());
    conforms("Course", &course.json());
    let course_id = course.json()["id"].as_str().unwrap().to_owned();
    let bare =
        call(&router, Method::POST, "/v1/courses?name=bare", Some(&key), Some("application/json"), RESEARCH.as_bytes().to_vec()).await;
    assert_eq!(bare.status, StatusCode::CREATED, "{}", bare.text());
    assert_eq!(bare.json()["name"], "bare");
    assert_eq!(bare.json()["summary"], course.json()["summary"]);
    let gpx = include_bytes!("data/ardennes-4078723797.gpx").to_vec();
    let uploaded = call(&router, Method::POST, "/v1/courses?name=ardennes", Some(&key), Some("application/gpx+xml"), gpx).await;
    assert_eq!(uploaded.status, StatusCode::CREATED, "{}", uploaded.text());
    assert_eq!(uploaded.json()["source"], "gpx");
    let fit = include_bytes!("data/ardennes-4078723797.fit").to_vec();
    let from_fit = call(&router, Method::POST, "/v1/courses?name=fit", Some(&key), Some("application/vnd.ant.fit"), fit).await;
    assert_eq!(from_fit.status, StatusCode::CREATED, "{}", from_fit.text());
    let (a, b) = (&uploaded.json()["summary"]["distance_m"], &from_fit.json()["summary"]["distance_m"]);
    assert!((a.as_f64().unwrap() - b.as_f64().unwrap()).abs() < 0.02 * a.as_f64().unwrap(), "{a} vs {b}");
    let malformed =
        call(&router, Method::POST, "/v1/courses", Some(&key), Some("application/gpx+xml"), b"<gpx><trk><trkseg>".to_vec()).await;
    let p = problem_of(&malformed, StatusCode::UNPROCESSABLE_ENTITY);
    assert!(p["detail"].as_str().unwrap().contains("GPX"), "{p}");
    problem_of(
        &call(&router, Method::POST, "/v1/courses", Some(&key), Some("image/png"), vec![1, 2]).await,
        StatusCode::UNSUPPORTED_MEDIA_TYPE,
    );
    let read = get(&router, &format!("/v1/courses/{course_id}"), &key).await.json();
    conforms("CourseWithProfile", &read);
    assert_eq!(read["profile"]["distance_m"].as_array().unwrap().last().unwrap().as_f64(), Some(10_000.0));
    assert!(read["profile"].get("lat_deg").is_none(), "segments have no positions");
    // A course from positions draws its route: a position per profile point, on the Ardennes.
    let ardennes = get(&router, &format!("/v1/courses/{}", uploaded.json()["id"].as_str().unwrap()), &key).await.json();
    let profile = &ardennes["profile"];
    let n = profile["distance_m"].as_array().unwrap().len();
    for axis in ["lat_deg", "lon_deg"] {
        assert_eq!(profile[axis].as_array().map(Vec::len), Some(n), "{axis}");
    }
    let lat0 = profile["lat_deg"][0].as_f64().unwrap();
    let lon0 = profile["lon_deg"][0].as_f64().unwrap();
    assert!((49.0..51.0).contains(&lat0) && (4.0..7.0).contains(&lon0), "the Ardennes start at {lat0}, {lon0}");
    conforms("CourseList", &get(&router, "/v1/courses", &key).await.json());

    // A plan from the stored rider and course: the same numbers as the core computes.
    let by_ids = json!({"rider_id": rider_id, "course": {"course_id": course_id}, "environment": {"air_density_kg_m3": 1.22},
                        "limits": serde_json::from_str::<Value>(LIMITS).unwrap(), "options": {"include_profile": false}});
    let planned = post(&router, "/v1/plans", &key, &by_ids).await;
    assert_eq!(planned.status, StatusCode::CREATED, "{}", planned.text());
    let plan = planned.json();
    conforms("Plan", &plan);
    let inline = research_request();
    let problem = velopace::request::parse(&inline.to_string()).unwrap().into_problem(&|_| Err(String::new())).unwrap();
    let direct = serde_json::to_value(velopace::strategy::plan(&problem).unwrap()).unwrap();
    assert_eq!(plan, direct, "the service plans exactly what the core plans");
    let location = planned.headers[header::LOCATION].to_str().unwrap().to_owned();
    let plan_id = location.rsplit('/').next().unwrap().to_owned();
    // GET answers the same plan, with the list's facts added.
    let mut read = get(&router, &location, &key).await.json();
    for member in ["id", "created_at", "rider_id", "course_id"] {
        assert!(read.as_object_mut().unwrap().remove(member).is_some(), "GET {location} lacks {member}");
    }
    assert_eq!(read, plan);
    conforms("PlanList", &get(&router, "/v1/plans", &key).await.json());

    // The cue schedule in its three forms.
    let cues = get(&router, &format!("/v1/plans/{plan_id}/cues"), &key).await.json();
    conforms("CueSchedule", &cues);
    let n = plan["cues"].as_array().unwrap().len();
    assert_eq!(cues["cues"].as_array().unwrap().len(), n);
    assert_eq!(cues["cues"][1]["announce_at_m"], plan["cues"][1]["announce_at_m"]);
    let csv = get(&router, &format!("/v1/plans/{plan_id}/cues?format=csv"), &key).await;
    assert_eq!(csv.headers[header::CONTENT_TYPE], "text/csv; charset=utf-8");
    assert_eq!(csv.text().lines().count(), n + 1);
    let text = call(&router, Method::GET, &format!("/v1/plans/{plan_id}/cues"), Some(&key), None, vec![]).await;
    assert!(text.status.is_success());
    let spoken = {
        let mut r = Request::builder().uri(format!("/v1/plans/{plan_id}/cues")).header(header::AUTHORIZATION, format!("Bearer {key}"));
        r = r.header(header::ACCEPT, "text/plain");
        let resp = router.clone().oneshot(r.body(Body::empty()).unwrap()).await.unwrap();
        String::from_utf8(axum::body::to_bytes(resp.into_body(), usize::MAX).await.unwrap().to_vec()).unwrap()
    };
    let first = spoken.lines().next().unwrap();
    assert_eq!(first, format!("0 m: {}", plan["cues"][0]["text"].as_str().unwrap()));

    // Deleted, it is gone.
    let store = Store::connect(&db).await.unwrap();
    let other = velopace::service::auth::new_key();
    store.create_account_with_key("other", &velopace::service::auth::key_hash(&other)).await.unwrap();
    problem_of(&get(&router, &location, &other).await, StatusCode::NOT_FOUND);
    problem_of(&get(&router, &format!("/v1/riders/{rider_id}"), &other).await, StatusCode::NOT_FOUND);
    let theirs = post(&router, "/v1/plans", &other, &by_ids).await;
    assert_eq!(problem_of(&theirs, StatusCode::UNPROCESSABLE_ENTITY)["pointer"], "/rider_id");

    // Limits: a 50 MB body, too many intervals, infeasible limits.
    let huge = call(&router, Method::POST, "/v1/plans", Some(&key), Some("application/json"), vec![b' '; 50 * 1024 * 1024]).await;
    problem_of(&huge, StatusCode::PAYLOAD_TOO_LARGE);
    let mut fine = inline.clone();
    fine["options"]["cue_interval_m"] = json!(2.0 * 2.0);
    let p = problem_of(&post(&router, "/v1/plans", &key, &fine).await, StatusCode::UNPROCESSABLE_ENTITY);
    assert_eq!(p["pointer"], "/options/cue_interval_m");
    fine["options"]["cue_interval_m"] = json!(10);
    fine["course"] = json!({"segments": [{"length_m": 40000, "grade": 0.0}]});
    let p = problem_of(&post(&router, "/v1/plans", &key, &fine).await, StatusCode::UNPROCESSABLE_ENTITY);
    assert_eq!(p["limit"], 2500, "{p}");
    let mut steep = inline.clone();
    steep["course"] = json!({"segments": [{"length_m": 500, "grade": 0.25}]});
    steep["limits"] = json!({"mean_power_w": 150, "max_power_w": 160});
    let p = problem_of(&post(&router, "/v1/plans", &key, &steep).await, StatusCode::UNPROCESSABLE_ENTITY);
    assert_eq!(p["pointer"], "/limits/max_power_w", "{p}");

    // A small batch, and a bad one refused whole.
    let batch = post(&router, "/v1/batches", &key, &json!({"items": [by_ids, inline]})).await;
    assert_eq!(batch.status, StatusCode::ACCEPTED, "{}", batch.text());
    let batch_url = batch.headers[header::LOCATION].to_str().unwrap().to_owned();
    let done = wait_for_batch(&router, &batch_url, &key).await;
    conforms("Batch", &done);
    for item in done["items"].as_array().unwrap() {
        let plan = get(&router, &format!("/v1/plans/{}", item["plan_id"].as_str().unwrap()), &key).await.json();
        assert_eq!(plan["predicted_time_s"], direct["predicted_time_s"]);
    }
    let bad_batch = post(&router, "/v1/batches", &key, &json!({"items": [{"rider": {"mass_kg": 80}}]})).await;
    assert!(problem_of(&bad_batch, StatusCode::UNPROCESSABLE_ENTITY)["pointer"].as_str().unwrap().starts_with("/items/0"));

    // Deleting.
    assert_eq!(
        call(&router, Method::DELETE, &format!("/v1/riders/{rider_id}"), Some(&key), None, vec![]).await.status,
        StatusCode::NO_CONTENT
    );
    problem_of(&get(&router, &format!("/v1/riders/{rider_id}"), &key).await, StatusCode::NOT_FOUND);

    // Metrics count what happened.
    let metrics = call(&router, Method::GET, "/metrics", None, None, vec![]).await.text();
    assert!(metrics.contains("velopace_plans_computed_total 3"), "{metrics}");
    assert!(metrics.contains(r#"velopace_http_requests_total{method="POST",route="/v1/plans",status="201"} 1"#), "{metrics}");
    assert!(metrics.contains("velopace_queue_depth 0"));
    service.shutdown().await;
}

async fn wait_for_batch(router: &Router, url: &str, key: &str) -> Value {
    for _ in 0..1200 {
        let b = get(router, url, key).await.json();
        if b["status"] == "complete" {
            return b;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    panic!("batch {url} did not finish");
}

/// The router routes exactly what the OpenAPI document lists, and serves the file.
async fn openapi_document_and_router_agree(db: Database) {
    let service = start(&db, 1, 4, 60).await;
    let router = service.router();
    let served = call(&router, Method::GET, "/openapi.json", None, None, vec![]).await;
    assert_eq!(served.text(), OPENAPI_JSON);
    let page = call(&router, Method::GET, "/docs", None, None, vec![]).await;
    assert_eq!(page.status, StatusCode::OK);
    assert_eq!(page.headers[header::CONTENT_TYPE], "text/html; charset=utf-8");
    assert!(page.headers[header::CONTENT_SECURITY_POLICY].to_str().unwrap().contains("default-src 'none'"));
    let html = page.text();
    assert!(html.contains("fetch(\"/openapi.json\")") && !html.contains("http://") && !html.contains("https://"), "self-contained");
    // The web app: its page, and files only of its own.
    let app = call(&router, Method::GET, "/", None, None, vec![]).await;
    assert_eq!(app.headers[header::CONTENT_TYPE], "text/html; charset=utf-8");
    assert!(app.headers[header::CONTENT_SECURITY_POLICY].to_str().unwrap().starts_with("default-src 'none'; script-src 'self'"));
    assert!(app.text().contains(r#"<script src="/app/app.js" defer></script>"#));
    let script = call(&router, Method::GET, "/app/app.js", None, None, vec![]).await;
    assert_eq!(script.headers[header::CONTENT_TYPE], "text/javascript; charset=utf-8");
    for other in ["/app/../Cargo.toml", "/app/app.js.map", "/app/"] {
        assert_eq!(call(&router, Method::GET, other, None, None, vec![]).await.status, StatusCode::NOT_FOUND, "{other}");
    }
    let doc = openapi();
    let methods = [Method::GET, Method::POST, Method::PUT, Method::DELETE, Method::PATCH];
    for (path, item) in doc["paths"].as_object().unwrap() {
        let uri = path.replace("{id}", "x_0").replace("{file}", "app.js");
        for method in &methods {
            let documented = item.get(method.as_str().to_ascii_lowercase()).is_some();
            let reply = call(&router, method.clone(), &uri, None, None, vec![]).await;
            if documented {
                assert_ne!(reply.status, StatusCode::METHOD_NOT_ALLOWED, "{method} {path} is documented but not routed");
                if reply.status == StatusCode::NOT_FOUND {
                    assert_ne!(reply.json()["type"], "/problems/no-such-endpoint", "{method} {path}");
                }
            } else {
                assert_eq!(reply.status, StatusCode::METHOD_NOT_ALLOWED, "{method} {path} is routed but not documented");
            }
        }
    }
    let unknown = call(&router, Method::GET, "/v1/nothing", None, None, vec![]).await;
    assert_eq!(unknown.json()["type"], "/problems/no-such-endpoint");
    service.shutdown().await;
}

/// 64 plan requests at once against one worker and a queue of two: each
/// gets a plan or a 503 with Retry-After, and every plan answered is stored.
async fn a_full_queue_answers_503_and_loses_nothing(db: Database) {
    let (service, key, router) = fresh(&db, 1, 2, 60).await;
    let request = research_request();
    let tasks: Vec<_> = (0..64)
        .map(|_| {
            let (router, key, request) = (router.clone(), key.clone(), request.clone());
            tokio::spawn(async move { post(&router, "/v1/plans", &key, &request).await })
        })
        .collect();
    let (mut planned, mut busy) = (0, 0);
    for t in tasks {
        let reply = t.await.unwrap();
        match reply.status {
            StatusCode::CREATED => planned += 1,
            StatusCode::SERVICE_UNAVAILABLE => {
                assert_eq!(reply.headers[header::RETRY_AFTER], "1");
                problem_of(&reply, StatusCode::SERVICE_UNAVAILABLE);
                busy += 1;
            }
            other => panic!("{other}: {}", reply.text()),
        }
    }
    assert_eq!(planned + busy, 64);
    assert!(planned >= 1 && busy >= 1, "{planned} planned, {busy} busy");
    let stored = get(&router, "/v1/plans", &key).await.json();
    assert_eq!(stored["plans"].as_array().unwrap().len(), planned);
    service.shutdown().await;
}

/// A plan past its time limit is cancelled and reported.
async fn a_plan_past_its_time_limit_is_cancelled(db: Database) {
    let (service, key, router) = fresh(&db, 1, 2, 0).await;
    let request = research_request();
    let reply = post(&router, "/v1/plans", &key, &request).await;
    assert_eq!(problem_of(&reply, StatusCode::GATEWAY_TIMEOUT)["type"], "/problems/plan-timeout");
    assert!(get(&router, "/v1/plans", &key).await.json()["plans"].as_array().unwrap().is_empty());
    service.shutdown().await;
}

/// A batch of 100 plans survives a restart in the middle: after it, every
/// item has exactly one plan and the ones planned before keep theirs.
async fn a_batch_survives_a_restart(db: Database) {
    let (service, key, router) = fresh(&db, 2, 4, 60).await;
    let request = research_request();
    let items: Vec<Value> = (0..100)
        .map(|i| {
            let mut r = request.clone();
            r["limits"]["mean_power_w"] = json!(270 + i % 20);
            r
        })
        .collect();
    let accepted = post(&router, "/v1/batches", &key, &json!({"items": items})).await;
    assert_eq!(accepted.status, StatusCode::ACCEPTED, "{}", accepted.text());
    let url = accepted.headers[header::LOCATION].to_str().unwrap().to_owned();
    let before = loop {
        let b = get(&router, &url, &key).await.json();
        if b["done"].as_u64().unwrap() >= 4 {
            break b;
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    };
    service.shutdown().await;
    let stopped = {
        let service = start(&db, 2, 4, 60).await;
        assert!(service.first_key.is_none(), "a restart makes no new key");
        let router = service.router();
        let at_restart = get(&router, &url, &key).await.json();
        let done = wait_for_batch(&router, &url, &key).await;
        let plans = get(&router, "/v1/plans?limit=500", &key).await.json();
        service.shutdown().await;
        (at_restart, done, plans)
    };
    let (at_restart, done, plans) = stopped;
    assert!(at_restart["pending"].as_u64().unwrap() > 0, "the restart came after the batch: {at_restart}");
    assert_eq!(done["done"], 100, "{done}");
    let ids: std::collections::BTreeSet<&str> = done["items"].as_array().unwrap().iter().map(|i| i["plan_id"].as_str().unwrap()).collect();
    assert_eq!(ids.len(), 100);
    assert_eq!(plans["plans"].as_array().unwrap().len(), 100, "no item planned twice");
    for (b, a) in before["items"].as_array().unwrap().iter().zip(done["items"].as_array().unwrap()) {
        if b["status"] == "done" {
            assert_eq!(b["plan_id"], a["plan_id"]);
        }
    }
}

/// A coach's first real course: the bundled Poreč GPS course under a mean
/// power limit in a wind plans over HTTP with a converged solver and every
/// limit kept.
async fn a_real_gps_course_plans_over_http(db: Database) {
    let (service, key, router) = fresh(&db, 1, 2, 120).await;
    let (_, bundled) = service.first_key.clone().unwrap();
    let (_, porec) = bundled.iter().find(|(name, _)| name.starts_with("porec")).expect("the bundled Poreč course");
    let request = json!({"rider": {"mass_kg": 78, "cda_m2": 0.27}, "course": {"course_id": porec},
                         "environment": {"temperature_c": 20, "wind_speed_mps": 3, "wind_from_deg": 250},
                         "limits": {"mean_power_w": 230}, "options": {"include_profile": false}});
    let reply = post(&router, "/v1/plans", &key, &request).await;
    assert_eq!(reply.status, StatusCode::CREATED, "{}", reply.text());
    let plan = reply.json();
    let plan = plan.get("plan").unwrap_or(&plan);
    assert_eq!(plan["solver"]["converged"], true, "{}", plan["solver"]);
    assert_eq!(plan["solver"]["termination"], "converged");
    assert!(plan.get("warnings").is_none(), "{}", plan["warnings"]);
    assert!(plan["limits"].as_array().unwrap().iter().all(|l| l["satisfied"] == true), "{}", plan["limits"]);
    service.shutdown().await;
}

async fn send(router: &Router, method: Method, uri: &str, key: &str, body: &Value) -> Reply {
    call(router, method, uri, Some(key), Some("application/json"), body.to_string().into_bytes()).await
}

/// The resources an app builds on: keys, riders with default limits,
/// paged and filtered plan lists, renames, deletes, batch lists and cancels.
async fn the_resources_an_app_builds_on(db: Database) {
    let (service, key, router) = fresh(&db, 2, 64, 60).await;

    // Keys: another, named, shown once; the first still works; revoking
    // leaves the last one standing.
    let made = send(&router, Method::POST, "/v1/keys", &key, &json!({"name": "phone app"})).await;
    assert_eq!(made.status, StatusCode::CREATED, "{}", made.text());
    let made = made.json();
    conforms("NewKey", &made);
    let second = made["key"].as_str().unwrap().to_owned();
    let keys = get(&router, "/v1/keys", &second).await.json();
    conforms("KeyList", &keys);
    assert_eq!(keys["keys"].as_array().unwrap().len(), 2);
    assert!(!keys.to_string().contains(&second), "a list never shows a key");
    let first_id = keys["keys"][0]["id"].as_str().unwrap().to_owned();
    let second_id = made["id"].as_str().unwrap().to_owned();
    assert_eq!(
        call(&router, Method::DELETE, &format!("/v1/keys/{first_id}"), Some(&second), None, vec![]).await.status,
        StatusCode::NO_CONTENT
    );
    problem_of(&get(&router, "/v1/keys", &key).await, StatusCode::UNAUTHORIZED);
    let last = call(&router, Method::DELETE, &format!("/v1/keys/{second_id}"), Some(&second), None, vec![]).await;
    assert_eq!(problem_of(&last, StatusCode::CONFLICT)["type"], "/problems/conflict");
    let key = second;

    // A rider with default limits: a plan naming it uses them where it sets none.
    let limits = json!({"mean_power_w": 289.0, "max_power_w": 318.0});
    let body = json!({"name": "Ana", "rider": serde_json::from_str::<Value>(RIDER).unwrap(), "limits": limits});
    let rider = send(&router, Method::POST, "/v1/riders", &key, &body).await;
    assert_eq!(rider.status, StatusCode::CREATED, "{}", rider.text());
    let rider = rider.json();
    assert_eq!(rider["limits"], limits);
    let rider_id = rider["id"].as_str().unwrap().to_owned();
    let bad = send(
        &router,
        Method::POST,
        "/v1/riders",
        &key,
        &json!({"name": "B", "rider": {"mass_kg": 70, "cda_m2": 0.3}, "limits": {"cp_w": 250}}),
    )
    .await;
    assert_eq!(problem_of(&bad, StatusCode::UNPROCESSABLE_ENTITY)["pointer"], "/limits/w_prime_j");
    let courses = get(&router, "/v1/courses", &key).await.json();
    let research =
        courses["courses"].as_array().unwrap().iter().find(|c| c["name"] == "research-10km").unwrap()["id"].as_str().unwrap().to_owned();
    let request = |extra: Value| {
        let mut r = json!({"rider_id": rider_id, "course": {"course_id": research}, "environment": {"air_density_kg_m3": 1.22},
                           "options": {"include_profile": false}});
        for (k, v) in extra.as_object().unwrap() {
            r[k] = v.clone();
        }
        r
    };
    let by_rider = send(&router, Method::POST, "/v1/plans", &key, &request(json!({}))).await;
    assert_eq!(by_rider.status, StatusCode::CREATED, "{}", by_rider.text());
    let by_rider = by_rider.json();
    let limit =
        |plan: &Value, name: &str| plan["limits"].as_array().unwrap().iter().find(|l| l["limit"] == name).map(|l| l["value"].clone());
    assert_eq!(limit(&by_rider, "mean_power_w"), Some(json!(289.0)));
    assert_eq!(limit(&by_rider, "max_power_w"), Some(json!(318.0)));
    // The request's own limit wins; the rider's others still apply.
    let own = send(&router, Method::POST, "/v1/plans", &key, &request(json!({"limits": {"mean_power_w": 250}}))).await.json();
    assert_eq!(limit(&own, "mean_power_w"), Some(json!(250.0)));
    assert_eq!(limit(&own, "max_power_w"), Some(json!(318.0)));
    // An inline plan, for the filters.
    let inline = post(&router, "/v1/plans", &key, &research_request()).await;
    assert_eq!(inline.status, StatusCode::CREATED);

    // Lists: rider and course on every plan, filters, pages.
    let all = get(&router, "/v1/plans", &key).await.json();
    conforms("PlanList", &all);
    assert_eq!(all["plans"].as_array().unwrap().len(), 3);
    assert_eq!(all["next_cursor"], Value::Null);
    let newest = &all["plans"][0];
    assert_eq!(newest["rider_id"], Value::Null);
    assert_eq!(all["plans"][1]["rider_id"], rider_id.as_str());
    assert_eq!(all["plans"][1]["course_id"], research.as_str());
    assert_eq!(all["plans"][1]["predicted_time_s"], own["predicted_time_s"]);
    assert_eq!(all["plans"][1]["summary"], own["summary"]);
    let mine = get(&router, &format!("/v1/plans?rider_id={rider_id}"), &key).await.json();
    assert_eq!(mine["plans"].as_array().unwrap().len(), 2);
    let on_course = get(&router, &format!("/v1/plans?course_id={research}&rider_id={rider_id}"), &key).await.json();
    assert_eq!(on_course["plans"].as_array().unwrap().len(), 2);
    let later = get(&router, "/v1/plans?created_from=2999-01-01T00:00:00Z", &key).await.json();
    assert_eq!(later["plans"].as_array().unwrap().len(), 0);
    let mut seen = Vec::new();
    let mut uri = "/v1/plans?limit=1".to_owned();
    loop {
        let page = get(&router, &uri, &key).await.json();
        let rows = page["plans"].as_array().unwrap();
        assert!(rows.len() <= 1);
        seen.extend(rows.iter().map(|p| p["id"].as_str().unwrap().to_owned()));
        match page["next_cursor"].as_str() {
            Some(c) => uri = format!("/v1/plans?limit=1&cursor={c}"),
            None => break,
        }
    }
    let listed: Vec<String> = all["plans"].as_array().unwrap().iter().map(|p| p["id"].as_str().unwrap().to_owned()).collect();
    assert_eq!(seen, listed, "pages of one walk the whole list in order");
    for bad in
        ["/v1/plans?rider=x", "/v1/plans?limit=0", "/v1/plans?cursor=nonsense", "/v1/plans?created_from=yesterday", "/v1/riders?rider_id=x"]
    {
        problem_of(&get(&router, bad, &key).await, StatusCode::UNPROCESSABLE_ENTITY);
    }

    // Rename a course; delete a plan.
    let renamed = send(&router, Method::PATCH, &format!("/v1/courses/{research}"), &key, &json!({"name": "Hilly 10"})).await;
    assert_eq!(renamed.status, StatusCode::OK, "{}", renamed.text());
    assert_eq!(renamed.json()["name"], "Hilly 10");
    let gone = newest["id"].as_str().unwrap();
    assert_eq!(call(&router, Method::DELETE, &format!("/v1/plans/{gone}"), Some(&key), None, vec![]).await.status, StatusCode::NO_CONTENT);
    problem_of(&get(&router, &format!("/v1/plans/{gone}"), &key).await, StatusCode::NOT_FOUND);

    // Batches: listed, and cancelled before all their items ran.
    let items: Vec<Value> = (0..40).map(|_| request(json!({}))).collect();
    let batch = send(&router, Method::POST, "/v1/batches", &key, &json!({"items": items})).await;
    assert_eq!(batch.status, StatusCode::ACCEPTED, "{}", batch.text());
    let batch_id = batch.json()["id"].as_str().unwrap().to_owned();
    let cancelled = send(&router, Method::POST, &format!("/v1/batches/{batch_id}/cancel"), &key, &json!({})).await;
    assert_eq!(cancelled.status, StatusCode::OK, "{}", cancelled.text());
    let listed = get(&router, "/v1/batches", &key).await.json();
    conforms("BatchList", &listed);
    assert_eq!(listed["batches"][0]["id"], batch_id.as_str());
    let url = format!("/v1/batches/{batch_id}");
    let done = wait_for_batch(&router, &url, &key).await;
    conforms("Batch", &done);
    let count = |s: &str| done[s].as_u64().unwrap();
    assert_eq!(count("done") + count("cancelled"), 40, "{done}");
    assert!(count("cancelled") > 0, "cancelled before the runner reached every item: {done}");
    // Plans a batch made name its rider too.
    let from_batch = get(&router, &format!("/v1/plans?rider_id={rider_id}&limit=500"), &key).await.json();
    assert_eq!(from_batch["plans"].as_array().unwrap().len() as u64, 2 + count("done"));
    service.shutdown().await;
}

/// Every new account gets the bundled example courses.
async fn new_accounts_get_the_bundled_courses(db: Database) {
    let (service, _key, router) = fresh(&db, 1, 4, 60).await;
    let store = Store::connect(&db).await.unwrap();
    let (key, courses) = velopace::service::create_account(&store, "second coach").await.unwrap();
    assert_eq!(courses.len(), 3);
    let listed = get(&router, "/v1/courses", &key).await.json();
    let names: Vec<&str> = listed["courses"].as_array().unwrap().iter().map(|c| c["name"].as_str().unwrap()).collect();
    assert_eq!(names.len(), 3, "{names:?}");
    assert!(names.contains(&"porec-70.3-bike"));
    store.close().await;
    service.shutdown().await;
}

/// A stored plan's exports: each with its content type and file name, and
/// read back as a trainer or spreadsheet reads it — the ERG's work and
/// finish are the cues', MRC is the ERG over FTP, ZWO's steps are the
/// cues, the CSV's rows the intervals; a relative format without an FTP,
/// an unknown format and an unknown plan are refused naming the parameter.
async fn a_stored_plan_exports_for_trainers_and_spreadsheets(db: Database) {
    let (service, key, router) = fresh(&db, 1, 4, 60).await;
    let planned = post(&router, "/v1/plans", &key, &research_request()).await;
    assert_eq!(planned.status, StatusCode::CREATED, "{}", planned.text());
    let plan = planned.json();
    let id = planned.headers[header::LOCATION].to_str().unwrap().rsplit('/').next().unwrap().to_owned();
    let export = |query: &str| {
        let (router, key, id) = (router.clone(), key.clone(), id.clone());
        let query = query.to_owned();
        async move { get(&router, &format!("/v1/plans/{id}/export?{query}"), &key).await }
    };
    let cues = plan["cues"].as_array().unwrap();
    let finish_s = plan["predicted_time_s"].as_f64().unwrap();
    let cue_work_j: f64 = cues
        .iter()
        .enumerate()
        .map(|(k, c)| {
            let end = cues.get(k + 1).map_or(finish_s, |n| n["expected_elapsed_s"].as_f64().unwrap());
            c["target_w"].as_f64().unwrap() * (end - c["expected_elapsed_s"].as_f64().unwrap())
        })
        .sum();
    // (minutes, value) vertices between the data markers.
    let vertices = |text: &str| -> Vec<(f64, f64)> {
        let data = text.split("[COURSE DATA]").nth(1).unwrap().split("[END COURSE DATA]").next().unwrap();
        data.lines()
            .filter(|l| !l.trim().is_empty())
            .map(|l| {
                let v: Vec<f64> = l.split_whitespace().map(|x| x.parse().unwrap()).collect();
                (v[0], v[1])
            })
            .collect()
    };

    let erg = export("format=erg").await;
    assert_eq!(erg.status, StatusCode::OK, "{}", erg.text());
    assert_eq!(erg.headers[header::CONTENT_TYPE], "text/plain; charset=utf-8");
    assert_eq!(erg.headers[header::CONTENT_DISPOSITION], format!("attachment; filename=\"plan-{id}.erg\"").as_str());
    let watts = vertices(&erg.text());
    assert!(erg.text().contains("MINUTES WATTS"));
    let area_j: f64 = watts.windows(2).map(|w| 60.0 * (w[1].0 - w[0].0) * 0.5 * (w[0].1 + w[1].1)).sum();
    assert!((area_j - cue_work_j).abs() < 1e-5 * cue_work_j, "ERG work {area_j} J vs the cues' {cue_work_j} J");
    assert!((watts.last().unwrap().0 * 60.0 - finish_s).abs() < 0.01);
    assert_eq!(watts.len(), 2 * cues.len());

    let mrc = export("format=mrc&ftp_w=290").await;
    assert_eq!(mrc.status, StatusCode::OK);
    assert!(mrc.text().contains("MINUTES PERCENT") && mrc.text().contains("FTP = 290"));
    for (w, p) in watts.iter().zip(vertices(&mrc.text())) {
        assert!(w.0 == p.0 && (p.1 * 2.9 - w.1).abs() < 0.02, "{w:?} vs {p:?}");
    }

    let zwo = export("format=zwo&ftp_w=290").await;
    assert_eq!(zwo.headers[header::CONTENT_TYPE], "application/xml");
    let text = zwo.text();
    let doc = roxmltree::Document::parse(&text).unwrap();
    let steps: Vec<_> = doc.descendants().filter(|n| n.has_tag_name("SteadyState")).collect();
    let seconds: f64 = steps.iter().map(|s| s.attribute("Duration").unwrap().parse::<f64>().unwrap()).sum();
    assert!((seconds - finish_s.round()).abs() < 0.5, "{seconds} s of steps for a {finish_s} s plan");
    for step in &steps {
        let power = step.attribute("Power").unwrap().parse::<f64>().unwrap() * 290.0;
        let message = step.children().find(|n| n.has_tag_name("textevent")).unwrap().attribute("message").unwrap();
        let cue = cues.iter().find(|c| c["text"] == message).expect("each step is a cue");
        assert!((power - cue["target_w"].as_f64().unwrap()).abs() < 0.02);
    }

    let csv = export("format=csv").await;
    assert_eq!(csv.headers[header::CONTENT_TYPE], "text/csv; charset=utf-8");
    let rows: Vec<String> = csv.text().lines().skip(1).map(str::to_owned).collect();
    let intervals = plan["intervals"].as_array().unwrap();
    assert_eq!(rows.len(), intervals.len());
    for (row, interval) in rows.iter().zip(intervals) {
        let power: f64 = row.split(',').nth(3).unwrap().parse().unwrap();
        assert!((power - interval["power_w"].as_f64().unwrap()).abs() <= 0.05);
    }

    let fit = export("format=fit-workout").await;
    assert_eq!(fit.headers[header::CONTENT_TYPE], "application/vnd.ant.fit");
    assert_eq!(fit.headers[header::CONTENT_DISPOSITION], format!("attachment; filename=\"plan-{id}.fit\"").as_str());
    let records = fitparser::from_bytes(&fit.body).expect("a FIT file an independent reader takes");
    let steps: Vec<_> = records.iter().filter(|r| r.kind() == fitparser::profile::MesgNum::WorkoutStep).collect();
    assert_eq!(steps.len(), cues.len());
    let value = |r: &fitparser::FitDataRecord, name: &str| r.fields().iter().find(|f| f.name() == name).unwrap().value().clone();
    let mut distance_m = 0.0;
    for (step, cue) in steps.iter().zip(cues) {
        let fitparser::Value::Float64(d) = value(step, "duration_distance") else { panic!("a distance step") };
        assert!((d - (cue["end_m"].as_f64().unwrap() - cue["start_m"].as_f64().unwrap())).abs() <= 0.005);
        distance_m += d;
        let target = cue["target_w"].as_f64().unwrap() as i64;
        assert_eq!(value(step, "custom_target_power_low"), fitparser::Value::SInt64(1000 + (target - 5).max(0)));
        assert_eq!(value(step, "custom_target_power_high"), fitparser::Value::SInt64(1000 + target + 5));
    }
    assert!((distance_m - plan["course"]["distance_m"].as_f64().unwrap()).abs() < 0.05, "{distance_m} m");

    // The bundled GPS course: a track with the cues as waypoints, each on the road.
    let courses = get(&router, "/v1/courses", &key).await.json();
    let porec = courses["courses"].as_array().unwrap().iter().find(|c| c["name"] == "porec-70.3-bike").unwrap()["id"].clone();
    let request = json!({"rider": serde_json::from_str::<Value>(RIDER).unwrap(), "course": {"course_id": porec},
                         "limits": {"mean_power_w": 230}, "options": {"strategy": "constant", "include_profile": false}});
    let road = post(&router, "/v1/plans", &key, &request).await;
    assert_eq!(road.status, StatusCode::CREATED, "{}", road.text());
    let road_plan = road.json();
    let road_id = road.headers[header::LOCATION].to_str().unwrap().rsplit('/').next().unwrap().to_owned();
    let gpx = get(&router, &format!("/v1/plans/{road_id}/export?format=gpx"), &key).await;
    assert_eq!(gpx.status, StatusCode::OK, "{}", gpx.text());
    assert_eq!(gpx.headers[header::CONTENT_TYPE], "application/gpx+xml");
    let text = gpx.text();
    let doc = roxmltree::Document::parse(&text).unwrap();
    let position = |n: &roxmltree::Node| -> (f64, f64) {
        (n.attribute("lat").unwrap().parse().unwrap(), n.attribute("lon").unwrap().parse().unwrap())
    };
    let track: Vec<(f64, f64)> = doc.descendants().filter(|n| n.has_tag_name("trkpt")).map(|n| position(&n)).collect();
    let waypoints: Vec<_> = doc.descendants().filter(|n| n.has_tag_name("wpt")).collect();
    assert_eq!(waypoints.len(), road_plan["cues"].as_array().unwrap().len());
    assert!(track.len() > 1000, "{} track points", track.len());
    // Each waypoint within a metre of the track (it lies between two of its points).
    for w in &waypoints {
        let (lat, lon) = position(w);
        // Metres east and north of the waypoint.
        let local = |p: (f64, f64)| ((p.1 - lon) * 111_195.0 * lat.to_radians().cos(), (p.0 - lat) * 111_195.0);
        let off = track
            .windows(2)
            .map(|s| {
                let ((ax, ay), (bx, by)) = (local(s[0]), local(s[1]));
                let (dx, dy) = (bx - ax, by - ay);
                let u = if dx * dx + dy * dy > 0.0 { (-(ax * dx + ay * dy) / (dx * dx + dy * dy)).clamp(0.0, 1.0) } else { 0.0 };
                (ax + u * dx).hypot(ay + u * dy)
            })
            .fold(f64::INFINITY, f64::min);
        assert!(off < 0.5, "a waypoint {off} m off the track");
    }
    // The same road as a TCX course: unique course point names of at most
    // 10 characters, each at the time of a track point.
    let tcx = get(&router, &format!("/v1/plans/{road_id}/export?format=tcx-course"), &key).await;
    assert_eq!(tcx.headers[header::CONTENT_TYPE], "application/vnd.garmin.tcx+xml");
    assert_eq!(tcx.headers[header::CONTENT_DISPOSITION], format!("attachment; filename=\"plan-{road_id}.tcx\"").as_str());
    let text = tcx.text();
    let doc = roxmltree::Document::parse(&text).unwrap();
    let child_text = |n: &roxmltree::Node, tag: &str| n.children().find(|c| c.has_tag_name(tag)).and_then(|c| c.text()).unwrap().to_owned();
    let track_times: std::collections::HashSet<String> =
        doc.descendants().filter(|n| n.has_tag_name("Trackpoint")).map(|n| child_text(&n, "Time")).collect();
    let points: Vec<_> = doc.descendants().filter(|n| n.has_tag_name("CoursePoint")).collect();
    assert_eq!(points.len(), road_plan["cues"].as_array().unwrap().len());
    let names: std::collections::HashSet<String> = points.iter().map(|p| child_text(p, "Name")).collect();
    assert!(names.len() == points.len() && names.iter().all(|n| n.chars().count() <= 10), "{names:?}");
    assert!(points.iter().all(|p| track_times.contains(&child_text(p, "Time"))));
    // And as a FIT course, read by an independent decoder.
    let fit = get(&router, &format!("/v1/plans/{road_id}/export?format=fit-course"), &key).await;
    assert_eq!(fit.headers[header::CONTENT_TYPE], "application/vnd.ant.fit");
    let records = fitparser::from_bytes(&fit.body).expect("a FIT course");
    let count = |kind| records.iter().filter(|r| r.kind() == kind).count();
    use fitparser::profile::MesgNum;
    assert_eq!(count(MesgNum::CoursePoint), road_plan["cues"].as_array().unwrap().len());
    assert_eq!(count(MesgNum::Record), track.len());
    let lap = records.iter().find(|r| r.kind() == MesgNum::Lap).unwrap();
    let total = lap.fields().iter().find(|f| f.name() == "total_distance").unwrap().value().clone();
    let fitparser::Value::Float64(total_m) = total else { panic!("{total:?}") };
    assert!((total_m - road_plan["course"]["distance_m"].as_f64().unwrap()).abs() < 0.01);

    let segments = problem_of(&export("format=gpx").await, StatusCode::UNPROCESSABLE_ENTITY);
    assert_eq!(segments["pointer"], "format", "a segments course has no route: {segments}");

    for (query, parameter) in [("format=zwo", "ftp_w"), ("format=mrc&ftp_w=20", "ftp_w"), ("format=fit", "format"), ("", "format")] {
        let refused = problem_of(&export(query).await, StatusCode::UNPROCESSABLE_ENTITY);
        assert_eq!(refused["pointer"], parameter, "{query}: {refused}");
    }
    problem_of(&get(&router, "/v1/plans/p_0000000000000000/export?format=erg", &key).await, StatusCode::NOT_FOUND);
    service.shutdown().await;
    if let Database::Sqlite(path) = &db {
        let _ = std::fs::remove_dir_all(path.parent().unwrap());
    }
}

/// Rides over HTTP: a real FIT uploaded and summarised, predicted from its
/// own power, a stored rider calibrated on it (and the estimate applied),
/// and what is refused, by name.
async fn rides_are_uploaded_predicted_and_calibrate_a_rider(db: Database) {
    let (service, key, router) = fresh(&db, 2, 8, 60).await;
    let fit = std::fs::read(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/edge810-vector-2013-08-16.fit")).unwrap();
    let made = call(&router, Method::POST, "/v1/rides?name=Edge%20810", Some(&key), Some("application/vnd.ant.fit"), fit.clone()).await;
    assert_eq!(made.status, StatusCode::CREATED, "{}", made.text());
    let ride = made.json();
    let id = ride["id"].as_str().unwrap().to_owned();
    assert_eq!(made.headers[header::LOCATION], format!("/v1/rides/{id}").as_str());
    assert_eq!((ride["name"].as_str(), ride["source"].as_str()), (Some("Edge 810"), Some("fit")));
    assert_eq!(ride["summary"]["samples"], 4700);
    assert!((ride["summary"]["figures"]["normalized_power_w"].as_f64().unwrap() - 300.5892).abs() < 1e-3);
    conforms("RideReport", &ride["summary"]);
    assert_eq!(get(&router, "/v1/rides", &key).await.json()["rides"][0]["id"], id.as_str());
    assert_eq!(get(&router, &format!("/v1/rides/{id}"), &key).await.json(), ride);

    // Its bends as the rider took them: the same as `velopace ride corners` finds.
    let corners = get(&router, &format!("/v1/rides/{id}/corners"), &key).await;
    assert_eq!(corners.status, StatusCode::OK, "{}", corners.text());
    let c = corners.json();
    conforms("Corners", &c);
    let bytes = std::fs::read(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/edge810-vector-2013-08-16.fit")).unwrap();
    let local = velopace::ride::corners::of(&velopace::ride::read(velopace::course::formats::FileFormat::Fit, &bytes).unwrap()).unwrap();
    assert_eq!(c["bends"].as_array().unwrap().len(), local.bends.len());
    assert_eq!(c["fit"]["max_lateral_accel_mps2"].as_f64(), local.fit.map(|f| f.max_lateral_accel_mps2));
    assert_eq!(get(&router, "/v1/rides/d_nope/corners", &key).await.status, StatusCode::NOT_FOUND);

    // Predicted from its own power, for a rider given and for a stored one.
    let given = post(&router, &format!("/v1/rides/{id}/prediction"), &key, &json!({"rider": {"mass_kg": 80, "cda_m2": 0.4}})).await;
    assert_eq!(given.status, StatusCode::OK, "{}", given.text());
    let p = given.json();
    conforms("Prediction", &p);
    assert_eq!(p["actual_time_s"], 4647.0);
    assert_eq!(p["splits"].as_array().unwrap().len(), 42);
    let rider = post(&router, "/v1/riders", &key, &json!({"name": "Edge rider", "rider": {"mass_kg": 80, "cda_m2": 0.3}})).await.json();
    let rider_id = rider["id"].as_str().unwrap().to_owned();
    let stored = post(&router, &format!("/v1/rides/{id}/prediction"), &key, &json!({"rider_id": rider_id, "by": "distance"})).await;
    assert_eq!(stored.status, StatusCode::OK, "{}", stored.text());
    assert!(stored.json()["predicted_time_s"].as_f64().unwrap() < p["predicted_time_s"].as_f64().unwrap(), "less drag, faster");

    // The stored rider calibrated on the ride, and the estimate stored on it.
    let calibrated =
        post(&router, &format!("/v1/riders/{rider_id}/calibrations"), &key, &json!({"ride_ids": [id], "wind": true, "apply": true})).await;
    assert_eq!(calibrated.status, StatusCode::OK, "{}", calibrated.text());
    let c = calibrated.json();
    conforms("Calibration", &c);
    assert_eq!(c["applied"], true);
    assert!(c["wind"]["wind_speed_mps"].as_f64().is_some(), "{c}");
    let now = get(&router, &format!("/v1/riders/{rider_id}"), &key).await.json();
    assert_eq!(now["rider"]["cda_m2"], c["cda_m2"]);
    assert_eq!(now["rider"]["crr"], c["crr"]);

    // Refused, by name.
    let text = call(&router, Method::POST, "/v1/rides", Some(&key), Some("text/plain"), b"hello".to_vec()).await;
    assert_eq!(text.status, StatusCode::UNSUPPORTED_MEDIA_TYPE);
    let garbage = call(&router, Method::POST, "/v1/rides", Some(&key), Some("application/vnd.ant.fit"), b"not a fit file".to_vec()).await;
    assert!(problem_of(&garbage, StatusCode::UNPROCESSABLE_ENTITY)["detail"].as_str().unwrap().starts_with("FIT:"));
    let unknown = post(&router, &format!("/v1/riders/{rider_id}/calibrations"), &key, &json!({"ride_ids": [id, "d_nope"]})).await;
    assert_eq!(problem_of(&unknown, StatusCode::UNPROCESSABLE_ENTITY)["pointer"], "/ride_ids/1");
    let heavy = post(&router, &format!("/v1/rides/{id}/prediction"), &key, &json!({"rider": {"mass_kg": 900, "cda_m2": 0.3}})).await;
    assert_eq!(problem_of(&heavy, StatusCode::UNPROCESSABLE_ENTITY)["pointer"], "/rider/mass_kg");
    let both =
        post(&router, &format!("/v1/rides/{id}/prediction"), &key, &json!({"rider_id": rider_id, "rider": {"mass_kg": 80, "cda_m2": 0.3}}))
            .await;
    assert_eq!(both.status, StatusCode::UNPROCESSABLE_ENTITY);
    let missing = post(&router, "/v1/rides/d_nope/prediction", &key, &json!({"rider_id": rider_id})).await;
    assert_eq!(missing.status, StatusCode::NOT_FOUND);
    // Deleted, it is gone.
    assert_eq!(call(&router, Method::DELETE, &format!("/v1/rides/{id}"), Some(&key), None, vec![]).await.status, StatusCode::NO_CONTENT);
    assert_eq!(get(&router, &format!("/v1/rides/{id}"), &key).await.status, StatusCode::NOT_FOUND);
    service.shutdown().await;
}

/// Each test above as two tests: on a fresh SQLite file, and on a fresh
/// PostgreSQL database (skipped, with a message, on a machine without
/// PostgreSQL).
macro_rules! on_both_backends {
    ($($test:ident),* $(,)?) => {
        mod sqlite {
            $(
                #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
                async fn $test() {
                    super::$test(super::Database::Sqlite(super::temp_db(stringify!($test)))).await
                }
            )*
        }
        mod on_postgres {
            $(
                #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
                async fn $test() {
                    if let Some(url) = super::postgres::fresh_database(stringify!($test)).await {
                        super::$test(super::Database::Postgres(url)).await
                    }
                }
            )*
        }
    };
}

on_both_backends!(
    every_endpoint_walked_as_a_client,
    openapi_document_and_router_agree,
    a_full_queue_answers_503_and_loses_nothing,
    a_plan_past_its_time_limit_is_cancelled,
    a_batch_survives_a_restart,
    a_real_gps_course_plans_over_http,
    the_resources_an_app_builds_on,
    new_accounts_get_the_bundled_courses,
    a_stored_plan_exports_for_trainers_and_spreadsheets,
    rides_are_uploaded_predicted_and_calibrate_a_rider,
);
