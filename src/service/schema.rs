//! The API document's component schemas for the request and plan documents,
//! generated from the Rust types the service reads and writes, so that
//! `openapi/openapi.json` cannot drift from them (a test holds the file to
//! [`components`]).

use crate::plan::Plan;
use crate::request::{LimitsDoc, PlanRequest};
use schemars::generate::{SchemaGenerator, SchemaSettings};
use serde_json::{Map, Value, json};

/// Where the API document keeps its schemas.
const DEFINITIONS: &str = "/components/schemas";

/// Every generated component schema by name: the request document (as the
/// CLI reads it, `PlanRequest`, and as `POST /v1/plans` reads it,
/// `PlanRequestBody`), the plan, a ride's summary, calibration and
/// prediction, and the types they are made of.
pub fn components() -> Map<String, Value> {
    let mut reading = generator(SchemaSettings::draft2020_12().for_deserialize());
    reading.subschema_for::<PlanRequest>();
    reading.subschema_for::<LimitsDoc>();
    let mut writing = generator(SchemaSettings::draft2020_12().for_serialize());
    writing.subschema_for::<Plan>();
    writing.subschema_for::<crate::ride::RideReport>();
    writing.subschema_for::<crate::ride::Calibration>();
    writing.subschema_for::<crate::ride::Prediction>();
    writing.subschema_for::<crate::ride::corners::Corners>();

    let mut out = reading.take_definitions(true);
    for (name, schema) in writing.take_definitions(true) {
        // A type both read and written must have one shape; the request
        // types are only read and the plan's only written, so none does.
        assert!(!out.contains_key(&name), "{name} is both read and written");
        out.insert(name, schema);
    }
    let body = request_body(&out["PlanRequest"]);
    out.insert("PlanRequestBody".into(), body);
    out.insert("StoredCourse".into(), stored_course());
    for schema in out.values_mut() {
        drop_foreign_formats(schema);
    }
    out
}

/// Removes the `format`s schemars writes that OpenAPI does not define
/// (`uint`, `uint32`, …: the bound `minimum: 0` says it already), so that
/// clients and fuzzers meet only formats they know.
fn drop_foreign_formats(schema: &mut Value) {
    const KNOWN: [&str; 6] = ["int32", "int64", "float", "double", "date-time", "binary"];
    match schema {
        Value::Object(members) => {
            if members.get("format").and_then(Value::as_str).is_some_and(|f| !KNOWN.contains(&f)) {
                members.remove("format");
            }
            members.values_mut().for_each(drop_foreign_formats);
        }
        Value::Array(items) => items.iter_mut().for_each(drop_foreign_formats),
        _ => {}
    }
}

fn generator(settings: SchemaSettings) -> SchemaGenerator {
    settings
        .with(|s| {
            s.definitions_path = DEFINITIONS.into();
            s.meta_schema = None;
        })
        .into_generator()
}

/// The request document as the HTTP API reads it: the rider may be named
/// by `rider_id`, the course by `{"course_id": …}`, both stored ones.
fn request_body(request: &Value) -> Value {
    let mut body = request.clone();
    let object = body.as_object_mut().expect("a struct's schema is an object");
    object.insert(
        "description".into(),
        json!("A plan request: the request document, where `rider_id` may name a stored rider instead of `rider` and `course` may be `{\"course_id\": …}`, a stored course. `course.file` is for the command line only."),
    );
    if let Some(required) = object.get_mut("required").and_then(Value::as_array_mut) {
        required.retain(|name| name != "rider");
    }
    let properties = object.get_mut("properties").and_then(Value::as_object_mut).expect("the request has members");
    properties.insert(
        "rider_id".into(),
        json!({"type": "string", "description": "A stored rider of this account, instead of `rider`; its default limits fill in the limits the request does not set."}),
    );
    properties.insert(
        "course".into(),
        json!({"anyOf": [{"$ref": format!("#{DEFINITIONS}/CourseDoc")}, {"$ref": format!("#{DEFINITIONS}/StoredCourse")}]}),
    );
    body
}

fn stored_course() -> Value {
    json!({
        "type": "object",
        "description": "A course stored in this account, by its id.",
        "required": ["course_id"],
        "properties": {"course_id": {"type": "string"}},
        "additionalProperties": false
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_request_schema_names_every_member_and_refuses_others() {
        let schemas = components();
        let request = &schemas["PlanRequest"];
        for member in ["rider", "course", "environment", "limits", "options", "power"] {
            assert!(request["properties"].get(member).is_some(), "{member}");
        }
        assert_eq!(request["additionalProperties"], json!(false));
        assert_eq!(request["required"], json!(["rider", "course"]));
        let body = &schemas["PlanRequestBody"];
        assert_eq!(body["required"], json!(["course"]));
        assert!(body["properties"]["rider_id"].is_object());
        let rider = &schemas["RiderDoc"];
        assert_eq!(rider["required"], json!(["mass_kg"]));
        assert!(rider["properties"]["mass_kg"]["description"].as_str().is_some_and(|d| d.contains("kg")));
    }

    #[test]
    fn the_plan_schema_requires_what_is_always_written() {
        let schemas = components();
        let plan = &schemas["Plan"];
        let required: Vec<&str> = plan["required"].as_array().unwrap().iter().filter_map(Value::as_str).collect();
        for member in ["strategy", "predicted_time_s", "summary", "course", "limits", "intervals", "cues"] {
            assert!(required.contains(&member), "{member}");
        }
        for optional in ["profile", "solver", "warnings", "baselines", "target_speed_mps"] {
            assert!(!required.contains(&optional), "{optional}");
        }
        assert!(schemas["Interval"]["properties"].get("braking").is_none(), "not written");
        assert!(schemas["Termination"].to_string().contains("line_search_stalled"));
    }
}
