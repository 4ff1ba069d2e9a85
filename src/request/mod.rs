//! The request document of docs/model.md, as the CLI and the HTTP API receive it.
//!
//! [`parse`] turns JSON text into a [`PlanRequest`] (unknown fields refused),
//! and [`PlanRequest::into_problem`] validates every number and builds the
//! core's [`Problem`](crate::problem::Problem). Every error names the offending field by JSON pointer.

mod doc;
mod validate;

pub(crate) use doc::*;
pub use validate::no_files;

use thiserror::Error;

/// A request that cannot be taken, and where in the document the fault is.
#[derive(Debug, Clone, Error, PartialEq)]
#[error("{pointer}: {message}")]
pub struct RequestError {
    /// JSON pointer (RFC 6901) of the offending member; "" for the whole document.
    pub pointer: String,
    pub message: String,
}

impl RequestError {
    pub(crate) fn new(pointer: impl Into<String>, message: impl Into<String>) -> Self {
        Self { pointer: pointer.into(), message: message.into() }
    }
}

/// Parses a request document, refusing unknown fields, wrong types and
/// non-finite numbers with the JSON pointer of the member at fault.
pub fn parse(text: &str) -> Result<PlanRequest, RequestError> {
    parse_document(text)
}

/// Parses any document of the API the same way (pointer-named errors).
pub(crate) fn parse_document<T: serde::de::DeserializeOwned>(text: &str) -> Result<T, RequestError> {
    let mut de = serde_json::Deserializer::from_str(text);
    let document: T = serde_path_to_error::deserialize(&mut de).map_err(|e| {
        let pointer = pointer_of(e.path());
        RequestError::new(pointer, e.into_inner().to_string())
    })?;
    de.end().map_err(|e| RequestError::new("", e.to_string()))?;
    Ok(document)
}

fn pointer_of(path: &serde_path_to_error::Path) -> String {
    use serde_path_to_error::Segment;
    let mut out = String::new();
    for seg in path.iter() {
        match seg {
            Segment::Seq { index } => out.push_str(&format!("/{index}")),
            Segment::Map { key } => out.push_str(&format!("/{}", key.replace('~', "~0").replace('/', "~1"))),
            Segment::Enum { variant } => out.push_str(&format!("/{variant}")),
            Segment::Unknown => {}
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    const GOOD: &str = r#"{"rider": {"mass_kg": 80, "cda_m2": 0.258},
        "course": {"segments": [{"length_m": 1000, "grade": 0.05, "heading_deg": 0}]},
        "power": {"constant_w": 289}}"#;

    #[test]
    fn a_good_document_parses() {
        let r = parse(GOOD).unwrap();
        assert_eq!(r.rider.mass_kg, 80.0);
    }

    #[test]
    fn unknown_fields_are_named() {
        let err = parse(&GOOD.replace("\"cda_m2\"", "\"cda\"")).unwrap_err();
        assert_eq!(err.pointer, "/rider/cda");
        assert!(err.message.contains("unknown field"), "{err}");
    }

    #[test]
    fn wrong_types_are_named_with_their_index() {
        let err = parse(&GOOD.replace("\"grade\": 0.05", "\"grade\": \"steep\"")).unwrap_err();
        assert_eq!(err.pointer, "/course/segments/0/grade");
    }

    #[test]
    fn nan_is_not_json() {
        let err = parse(&GOOD.replace("289", "NaN")).unwrap_err();
        assert_eq!(err.pointer, "/power/constant_w");
    }

    #[test]
    fn missing_required_fields_are_reported() {
        let err = parse(r#"{"rider": {"cda_m2": 0.3}, "course": {"segments": []}}"#).unwrap_err();
        assert_eq!(err.pointer, "/rider");
        assert!(err.message.contains("mass_kg"), "{err}");
    }

    #[test]
    fn trailing_garbage_is_refused() {
        assert!(parse(&format!("{GOOD} x")).is_err());
    }
}
