//! velopace: optimal pacing for road time trials.
//!
//! The crate is a pure core (no I/O, no async) — [`course`], [`physics`],
//! [`sim`] — wrapped by the request and plan documents (docs/model.md)
//! ([`request`], [`plan`]) that the CLI and the HTTP shell ([`service`]:
//! storage, workers, HTTP) speak.
//! Data flows one way: request → course + rider → simulation → plan → JSON.

pub mod course;
pub mod optimize;
pub mod physics;
pub mod plan;
pub mod request;
pub mod service;
pub mod sim;
pub mod strategy;

/// Standard gravity (m/s²), as docs/model.md fixes it.
pub const G_MPS2: f64 = 9.806_65;
