//! The API document in `openapi/` held to the code: its request and plan
//! schemas are the ones the Rust types generate, every operation carries an
//! example, every example fits its schema, and every request example, sent
//! to the real router on a temporary database, gets the documented answer
//! in the documented shape.
//!
//! After changing a request or plan type, rewrite the generated schemas with
//! `VELOPACE_WRITE_OPENAPI=1 cargo test --test openapi`.

use axum::Router;
use axum::body::Body;
use axum::http::{Method, Request, header};
use serde_json::{Value, json};
use std::time::Duration;
use tower::ServiceExt;
use velopace::service::{Config, Service};

mod schema;

const DOCUMENT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/openapi/openapi.json");
const METHODS: [&str; 5] = ["get", "post", "put", "patch", "delete"];

fn document() -> Value {
    serde_json::from_str(&std::fs::read_to_string(DOCUMENT).unwrap()).unwrap()
}

#[test]
fn the_schemas_are_the_types() {
    let generated = velopace::service::schema::components();
    let mut doc = document();
    if std::env::var_os("VELOPACE_WRITE_OPENAPI").is_some() {
        let schemas = doc["components"]["schemas"].as_object_mut().unwrap();
        for (name, schema) in &generated {
            schemas.insert(name.clone(), schema.clone());
        }
        std::fs::write(DOCUMENT, serde_json::to_string_pretty(&doc).unwrap() + "\n").unwrap();
    }
    for (name, schema) in &generated {
        assert_eq!(
            &doc["components"]["schemas"][name], schema,
            "components.schemas.{name} differs from the Rust types: rewrite it with VELOPACE_WRITE_OPENAPI=1 cargo test --test openapi"
        );
    }
}

/// Every (path, method, operation) of the document.
fn operations(doc: &Value) -> Vec<(String, &'static str, Value)> {
    let mut out = Vec::new();
    for (path, item) in doc["paths"].as_object().unwrap() {
        for method in METHODS {
            if let Some(op) = item.get(method) {
                out.push((path.clone(), method, op.clone()));
            }
        }
    }
    out
}

/// The JSON request example of an operation and its schema.
fn request_example(op: &Value) -> Option<(Value, Value)> {
    let media = op.pointer("/requestBody/content/application~1json")?;
    Some((media.get("example")?.clone(), media["schema"].clone()))
}

#[test]
fn every_operation_has_examples_that_fit_its_schemas() {
    let doc = document();
    let mut broken = Vec::new();
    for (path, method, op) in operations(&doc) {
        let name = format!("{} {path}", method.to_uppercase());
        let mut examples = 0;
        if let Some(media) = op.pointer("/requestBody/content/application~1json") {
            match media.get("example") {
                Some(example) => {
                    examples += 1;
                    for v in schema::violations(&doc, &media["schema"], example) {
                        broken.push(format!("{name} request example{v}"));
                    }
                }
                None => broken.push(format!("{name}: a JSON body without an example")),
            }
        }
        for (status, response) in op["responses"].as_object().unwrap() {
            for (media_type, media) in response["content"].as_object().into_iter().flatten() {
                match media.get("example") {
                    Some(example) => {
                        examples += 1;
                        for v in schema::violations(&doc, &media["schema"], example) {
                            broken.push(format!("{name} {status} {media_type} example{v}"));
                        }
                    }
                    None if status.starts_with('2') && media_type == "application/json" => {
                        broken.push(format!("{name}: a {status} JSON answer without an example"))
                    }
                    None => {}
                }
            }
        }
        let parameters = op["parameters"].as_array().into_iter().chain(doc["paths"][&path]["parameters"].as_array()).flatten();
        examples += parameters.filter(|p| p.get("example").is_some()).count();
        if examples == 0 {
            broken.push(format!("{name}: no example"));
        }
    }
    assert!(broken.is_empty(), "{}", broken.join("\n"));
}

struct Client {
    router: Router,
    key: String,
}

impl Client {
    async fn send(&self, method: &str, uri: &str, body: Option<&Value>) -> (u16, Value) {
        let mut request = Request::builder()
            .method(Method::from_bytes(method.to_uppercase().as_bytes()).unwrap())
            .uri(uri)
            .header(header::AUTHORIZATION, format!("Bearer {}", self.key));
        if body.is_some() {
            request = request.header(header::CONTENT_TYPE, "application/json");
        }
        let body = body.map_or_else(Body::empty, |b| Body::from(b.to_string()));
        let response = self.router.clone().oneshot(request.body(body).unwrap()).await.unwrap();
        let status = response.status().as_u16();
        let bytes = axum::body::to_bytes(response.into_body(), usize::MAX).await.unwrap();
        (status, serde_json::from_slice(&bytes).unwrap_or(Value::Null))
    }
}

/// The ride id the document's examples use.
const EXAMPLE_RIDE_ID: &str = "d_5f0c2a9e81b34d77";

/// Each request example, sent as a client would (to a resource of its own
/// where the path names one), answers the operation's success status with
/// a body that fits the documented schema.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_request_example_gets_the_documented_answer() {
    let dir = std::env::temp_dir().join(format!("velopace-openapi-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let service =
        Service::start(Config { workers: 1, queue: 8, plan_time_limit: Duration::from_secs(120), ..Config::new(dir.join("velopace.db")) })
            .await
            .unwrap();
    let (key, _) = service.first_key.clone().unwrap();
    let client = Client { router: service.router(), key };
    let doc = document();
    // A resource of each kind for the paths that name one.
    let rider = client.send("post", "/v1/riders", Some(&json!({"name": "r", "rider": {"mass_kg": 70, "cda_m2": 0.25}}))).await.1;
    let course = client.send("get", "/v1/courses", None).await.1;
    let gpx = std::fs::read(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/urbanbiker-2019-04-18-first-400.gpx")).unwrap();
    let upload = Request::builder()
        .method(Method::POST)
        .uri("/v1/rides")
        .header(header::AUTHORIZATION, format!("Bearer {}", client.key))
        .header(header::CONTENT_TYPE, "application/gpx+xml")
        .body(Body::from(gpx))
        .unwrap();
    let uploaded = client.router.clone().oneshot(upload).await.unwrap();
    let ride: Value = serde_json::from_slice(&axum::body::to_bytes(uploaded.into_body(), usize::MAX).await.unwrap()).unwrap();
    let ride_id = ride["id"].as_str().unwrap().to_owned();
    let ids =
        [("/v1/riders/", rider["id"].clone()), ("/v1/courses/", course["courses"][0]["id"].clone()), ("/v1/rides/", ride["id"].clone())];
    let mut sent = 0;
    for (path, method, op) in operations(&doc) {
        let Some((example, _)) = request_example(&op) else { continue };
        let uri = match ids.iter().find(|(prefix, _)| path.starts_with(prefix)) {
            Some((_, id)) if path.contains("{id}") => path.replace("{id}", id.as_str().unwrap()),
            _ => path.clone(),
        };
        assert!(!uri.contains('{'), "no resource for {path}");
        // The examples' ride id stands for the ride uploaded here.
        let example: Value = serde_json::from_str(&example.to_string().replace(EXAMPLE_RIDE_ID, &ride_id)).unwrap();
        let (status, body) = client.send(method, &uri, Some(&example)).await;
        let documented = &op["responses"][status.to_string()];
        assert!(status < 300 && documented.is_object(), "{method} {path}: {status} {body}");
        if let Some(schema) = documented.pointer("/content/application~1json/schema") {
            let broken = schema::violations(&doc, schema, &body);
            assert!(broken.is_empty(), "{method} {path} answer:\n{}", broken.join("\n"));
        }
        sent += 1;
    }
    assert!(sent >= 7, "{sent} request examples");
    service.shutdown().await;
}

/// Every numeric member of the request document that the schema bounds:
/// its pointer (array members at index 0), minimum, maximum and exclusive
/// minimum.
type Bounded = (String, Option<f64>, Option<f64>, Option<f64>);

fn bounded_members(doc: &Value, schema: &Value, at: &str, out: &mut Vec<Bounded>) {
    if let Some(target) = schema.get("$ref").and_then(Value::as_str).and_then(|r| doc.pointer(&r[1..])) {
        return bounded_members(doc, target, at, out);
    }
    for alternative in schema.get("anyOf").and_then(Value::as_array).into_iter().flatten() {
        bounded_members(doc, alternative, at, out);
    }
    for (name, member) in schema.get("properties").and_then(Value::as_object).into_iter().flatten() {
        bounded_members(doc, member, &format!("{at}/{name}"), out);
    }
    if let Some(items) = schema.get("items") {
        bounded_members(doc, items, &format!("{at}/0"), out);
    }
    for (k, item) in schema.get("prefixItems").and_then(Value::as_array).into_iter().flatten().enumerate() {
        bounded_members(doc, item, &format!("{at}/{k}"), out);
    }
    let bound = |key: &str| schema.get(key).and_then(Value::as_f64);
    let (min, max, above) = (bound("minimum"), bound("maximum"), bound("exclusiveMinimum"));
    if min.is_some() || max.is_some() || above.is_some() {
        out.push((at.to_owned(), min, max, above));
    }
}

/// Where validation refuses `request`, if it does: pointer and message.
fn refusal(request: &Value) -> Option<(String, String)> {
    let parsed = velopace::request::parse(&request.to_string()).map_err(|e| (e.pointer.clone(), e.message.clone()));
    let problem = parsed.and_then(|r| r.into_problem(&velopace::request::no_files).map_err(|e| (e.pointer, e.message)));
    problem.err()
}

/// The document's bounds are the validator's: each bounded member at its
/// bound is not refused for its range, and just past it is refused, naming
/// the member (or, for a track point's position, the point).
#[test]
fn the_schema_bounds_are_the_validators() {
    let doc = document();
    let mut members = Vec::new();
    bounded_members(&doc, &json!({"$ref": "#/components/schemas/PlanRequest"}), "", &mut members);
    assert!(members.len() >= 40, "{} bounded members", members.len());
    let segments = json!([{"length_m": 1000, "grade": 0.01, "heading_deg": 90, "crr": 0.004, "corner_radius_m": 20},
                          {"length_m": 1000, "grade": 0, "heading_deg": 90}]);
    let bases = [
        json!({"rider": {"mass_kg": 75, "cda_m2": 0.25, "crr": 0.004, "drivetrain_efficiency": 0.97, "wheel_inertia_kg_m2": 0.1,
                         "wheel_radius_m": 0.3, "max_lean_deg": 40, "max_lateral_accel_mps2": 1.5, "max_brake_mps2": 4},
               "course": {"segments": segments},
               "environment": {"air_density_kg_m3": 1.2, "wind_speed_mps": 2, "wind_from_deg": 90},
               "limits": {"mean_power_w": 250, "max_power_w": 400, "min_power_w": 0, "peak_30s_w": 500, "cp_w": 260, "w_prime_j": 20000,
                          "max_step_w": 200, "work_j": 1e6, "normalized_power_w": 300},
               "options": {"cue_interval_m": 100, "start_speed_mps": 8, "max_step_m": 10, "strategy": "constant"}}),
        json!({"rider": {"mass_kg": 75, "cda_yaw_table": [{"yaw_deg": 0, "cda_m2": 0.25}, {"yaw_deg": 20, "cda_m2": 0.22}]},
               "course": {"profile": [{"distance_m": 0, "elevation_m": 100, "heading_deg": 0}, {"distance_m": 1000, "elevation_m": 110}]},
               "environment": {"temperature_c": 20, "pressure_hpa": 1000, "relative_humidity_pct": 50,
                               "wind_by_distance": [{"start_m": 0, "wind_speed_mps": 2, "wind_from_deg": 90}]},
               "power": {"constant_w": 250}}),
        json!({"rider": {"mass_kg": 75, "cda_m2": 0.25},
               "course": {"points": [{"lat": 45, "lon": 13, "ele_m": 100}, {"lat": 45.01, "lon": 13, "ele_m": 105}],
                          "resample_m": 10, "smoothing_sigma_m": 50},
               "environment": {"temperature_c": 15, "altitude_m": 200},
               "limits": {"mean_power_w": 250}}),
        json!({"rider": {"mass_kg": 75, "cda_m2": 0.25}, "course": {"segments": segments},
               "options": {"cue_interval_m": 1000}, "power": {"per_interval_w": [250, 250]}}),
        json!({"rider": {"mass_kg": 75, "cda_m2": 0.25}, "course": {"segments": segments}, "power": {"by_distance_w": [[0, 250]]}}),
        json!({"rider": {"mass_kg": 75, "cda_m2": 0.25}, "course": {"segments": segments}, "power": {"by_time_w": [[0, 250]]}}),
    ];
    for base in &bases {
        assert_eq!(refusal(base), None, "a base request is valid: {base}");
    }
    let mut broken = Vec::new();
    for (pointer, min, max, above) in &members {
        let Some(base) = bases.iter().find(|b| b.pointer(pointer).is_some()) else {
            broken.push(format!("{pointer}: no base request holds it"));
            continue;
        };
        let parent = &pointer[..pointer.rfind('/').unwrap()];
        let with = |value: f64| {
            let mut request = base.clone();
            *request.pointer_mut(pointer).unwrap() = json!(value);
            refusal(&request)
        };
        let names_it = |refused: &Option<(String, String)>| refused.as_ref().is_some_and(|(p, _)| p == pointer || p == parent);
        let range_refusal = |refused: &Option<(String, String)>| refused.as_ref().is_some_and(|(p, m)| p == pointer && m.contains("(got "));
        let step = |b: f64| 1e-6 * b.abs().max(1.0);
        for (bound, past) in [(min, min.map(|b| b - step(b))), (max, max.map(|b| b + step(b)))] {
            let (Some(bound), Some(past)) = (bound, past) else { continue };
            if range_refusal(&with(*bound)) {
                broken.push(format!("{pointer}: {bound} is in the document's range but refused"));
            }
            if !names_it(&with(past)) {
                broken.push(format!("{pointer}: {past} is past the document's bound {bound} but not refused there"));
            }
        }
        if let Some(above) = above {
            if !names_it(&with(*above)) {
                broken.push(format!("{pointer}: {above} is excluded by the document but not refused there"));
            }
            if range_refusal(&with(above + step(*above))) {
                broken.push(format!("{pointer}: just above {above} is in the document's range but refused"));
            }
        }
    }
    assert!(broken.is_empty(), "{}", broken.join("\n"));
}
