//! velopace: optimal pacing for road time trials.
//!
//! The crate is a pure core (no I/O, no async) — [`course`], [`physics`],
//! [`sim`], the [`problem`] built from them, the [`strategy`] and
//! [`optimize`] that solve it — between the request document ([`request`],
//! read and checked into a problem) and the [`plan`] document (and its
//! [`export`] as device files), which the CLI and the HTTP shell
//! ([`service`]: storage, workers, HTTP) speak.
//! Data flows one way: request → problem → strategy and optimiser → plan →
//! JSON (docs/model.md says what each computes).

pub mod course;
pub mod export;
pub mod optimize;
pub mod physics;
pub mod plan;
pub mod problem;
pub mod request;
pub mod ride;
pub mod service;
pub mod sim;
pub mod strategy;

/// Standard gravity (m/s²), as docs/model.md fixes it.
pub const G_MPS2: f64 = 9.806_65;
