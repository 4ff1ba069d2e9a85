//! A JSON Schema check for the tests, of the keywords the API document uses
//! (2020-12, as OpenAPI 3.1 reads it): `$ref` within the document, `allOf`,
//! `anyOf`, `oneOf`, `type`, `enum`, `const`, `properties`, `required`,
//! `additionalProperties`, `items`, `prefixItems`, item counts, numeric
//! bounds (inclusive and exclusive minimum) and string lengths. Any other keyword is a test failure, so that
//! a schema never passes by a keyword this check does not read.

use serde_json::Value;

const READ: &[&str] = &[
    "$ref",
    "allOf",
    "anyOf",
    "oneOf",
    "type",
    "enum",
    "const",
    "properties",
    "required",
    "additionalProperties",
    "items",
    "prefixItems",
    "minItems",
    "maxItems",
    "minimum",
    "maximum",
    "exclusiveMinimum",
    "minLength",
    "maxLength",
    "format",
    "description",
    "title",
    "default",
    "example",
    "examples",
    "readOnly",
];

/// Every place where `value` breaks `schema`, as "pointer: reason"; `doc`
/// is the document `$ref`s point into.
pub fn violations(doc: &Value, schema: &Value, value: &Value) -> Vec<String> {
    let mut out = Vec::new();
    check(doc, schema, value, "", &mut out);
    out
}

fn check(doc: &Value, schema: &Value, value: &Value, at: &str, out: &mut Vec<String>) {
    let object = match schema {
        Value::Bool(true) => return,
        Value::Bool(false) => return out.push(format!("{at}: nothing is allowed here")),
        Value::Object(object) => object,
        other => return out.push(format!("{at}: not a schema: {other}")),
    };
    for keyword in object.keys() {
        assert!(READ.contains(&keyword.as_str()), "schema keyword {keyword} at {at} is not checked by the tests");
    }
    if let Some(reference) = object.get("$ref").and_then(Value::as_str) {
        let target = reference.strip_prefix('#').and_then(|p| doc.pointer(p));
        match target {
            Some(target) => check(doc, target, value, at, out),
            None => out.push(format!("{at}: unresolved $ref {reference}")),
        }
    }
    if let Some(all) = object.get("allOf").and_then(Value::as_array) {
        for part in all {
            check(doc, part, value, at, out);
        }
    }
    if let Some(any) = object.get("anyOf").and_then(Value::as_array) {
        let fits = any.iter().filter(|part| violations(doc, part, value).is_empty()).count();
        if fits == 0 {
            out.push(format!("{at}: fits none of anyOf"));
        }
    }
    if let Some(one) = object.get("oneOf").and_then(Value::as_array) {
        let fits = one.iter().filter(|part| violations(doc, part, value).is_empty()).count();
        if fits != 1 {
            out.push(format!("{at}: fits {fits} of oneOf, not exactly one"));
        }
    }
    if let Some(types) = object.get("type") {
        let names: Vec<&str> = match types {
            Value::String(name) => vec![name.as_str()],
            Value::Array(names) => names.iter().filter_map(Value::as_str).collect(),
            _ => vec![],
        };
        if !names.iter().any(|name| is_type(value, name)) {
            out.push(format!("{at}: {} is not of type {types}", short(value)));
        }
    }
    if let Some(allowed) = object.get("enum").and_then(Value::as_array)
        && !allowed.contains(value)
    {
        out.push(format!("{at}: {} is not one of {}", short(value), Value::Array(allowed.clone())));
    }
    if let Some(constant) = object.get("const")
        && constant != value
    {
        out.push(format!("{at}: {} is not {constant}", short(value)));
    }
    match value {
        Value::Object(members) => {
            let properties = object.get("properties").and_then(Value::as_object);
            for name in object.get("required").and_then(Value::as_array).into_iter().flatten().filter_map(Value::as_str) {
                if !members.contains_key(name) {
                    out.push(format!("{at}: {name} is required"));
                }
            }
            for (name, member) in members {
                let here = format!("{at}/{name}");
                match properties.and_then(|p| p.get(name)) {
                    Some(property) => check(doc, property, member, &here, out),
                    None => {
                        if let Some(extra) = object.get("additionalProperties") {
                            check(doc, extra, member, &here, out);
                        }
                    }
                }
            }
        }
        Value::Array(items) => {
            let prefix = object.get("prefixItems").and_then(Value::as_array).map_or(&[][..], Vec::as_slice);
            for (i, item) in items.iter().enumerate() {
                let here = format!("{at}/{i}");
                if let Some(item_schema) = prefix.get(i).or_else(|| object.get("items")) {
                    check(doc, item_schema, item, &here, out);
                }
            }
            let count = items.len() as u64;
            if object.get("minItems").and_then(Value::as_u64).is_some_and(|min| count < min) {
                out.push(format!("{at}: {count} items, fewer than minItems"));
            }
            if object.get("maxItems").and_then(Value::as_u64).is_some_and(|max| count > max) {
                out.push(format!("{at}: {count} items, more than maxItems"));
            }
        }
        Value::Number(number) => {
            let x = number.as_f64().unwrap_or(f64::NAN);
            if object.get("minimum").and_then(Value::as_f64).is_some_and(|min| x < min) {
                out.push(format!("{at}: {x} is below the minimum"));
            }
            if object.get("exclusiveMinimum").and_then(Value::as_f64).is_some_and(|min| x <= min) {
                out.push(format!("{at}: {x} is not above the exclusive minimum"));
            }
            if object.get("maximum").and_then(Value::as_f64).is_some_and(|max| x > max) {
                out.push(format!("{at}: {x} is above the maximum"));
            }
        }
        Value::String(text) => {
            let length = text.chars().count() as u64;
            if object.get("minLength").and_then(Value::as_u64).is_some_and(|min| length < min) {
                out.push(format!("{at}: shorter than minLength"));
            }
            if object.get("maxLength").and_then(Value::as_u64).is_some_and(|max| length > max) {
                out.push(format!("{at}: longer than maxLength"));
            }
        }
        _ => {}
    }
}

fn is_type(value: &Value, name: &str) -> bool {
    match name {
        "object" => value.is_object(),
        "array" => value.is_array(),
        "string" => value.is_string(),
        "boolean" => value.is_boolean(),
        "null" => value.is_null(),
        "number" => value.is_number(),
        "integer" => value.as_i64().is_some() || value.as_u64().is_some() || value.as_f64().is_some_and(|x| x.fract() == 0.0),
        _ => false,
    }
}

fn short(value: &Value) -> String {
    let text = value.to_string();
    if text.chars().count() > 80 { format!("{}…", text.chars().take(80).collect::<String>()) } else { text }
}

#[test]
fn the_check_reads_what_it_claims() {
    use serde_json::json;
    let doc = json!({"components": {"schemas": {"N": {"type": "integer", "minimum": 0}}}});
    let schema = json!({"type": "object", "required": ["a"], "additionalProperties": false,
        "properties": {"a": {"$ref": "#/components/schemas/N"}, "b": {"type": ["string", "null"], "maxLength": 2},
                       "c": {"type": "array", "prefixItems": [{"type": "number"}], "items": {"type": "string"}, "maxItems": 2},
                       "d": {"anyOf": [{"enum": ["x"]}, {"const": 1}]}}});
    assert!(violations(&doc, &schema, &json!({"a": 3, "b": null, "c": [1.5, "s"], "d": 1})).is_empty());
    let broken = violations(&doc, &schema, &json!({"b": "long", "c": ["s", 1, 2], "d": "y", "e": 0}));
    let text = broken.join("\n");
    for expected in ["a is required", "/b: longer", "/c/0:", "/c/1:", "/c: 3 items", "/d: fits none", "/e: nothing"] {
        assert!(text.contains(expected), "{expected} in {text}");
    }
    assert_eq!(violations(&doc, &schema, &json!({"a": -1}))[0], "/a: -1 is below the minimum");
}
