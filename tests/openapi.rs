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
    let ids = [("/v1/riders/", rider["id"].clone()), ("/v1/courses/", course["courses"][0]["id"].clone())];
    let mut sent = 0;
    for (path, method, op) in operations(&doc) {
        let Some((example, _)) = request_example(&op) else { continue };
        let uri = match ids.iter().find(|(prefix, _)| path.starts_with(prefix)) {
            Some((_, id)) if path.contains("{id}") => path.replace("{id}", id.as_str().unwrap()),
            _ => path.clone(),
        };
        assert!(!uri.contains('{'), "no resource for {path}");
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
