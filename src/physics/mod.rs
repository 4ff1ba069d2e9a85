//! The rider–bicycle–environment model of docs/model.md (Martin et al. 1998 form).
//!
//! Everything here is a plain function of numbers already validated at the
//! request boundary: no I/O, no allocation on the hot path.

pub(crate) mod air;
pub(crate) mod forces;
pub(crate) mod rider;
pub(crate) mod wind;

pub use forces::{ForceBreakdown, ForceModel, RoadConditions, WindVector};
pub use rider::{DragModel, Rider};
pub use wind::{Wind, WindPiece};

/// The air the rider moves through: density and wind.
#[derive(Debug, Clone, PartialEq)]
pub struct Environment {
    pub air_density_kg_m3: f64,
    pub wind: Wind,
}

impl Default for Environment {
    /// Still air at the documented default density.
    fn default() -> Self {
        Self { air_density_kg_m3: air::DEFAULT_AIR_DENSITY_KG_M3, wind: Wind::calm() }
    }
}
