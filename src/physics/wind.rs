//! Wind: constant or piecewise along the course distance (docs/model.md).
//! Directions are where the wind comes FROM, degrees clockwise from north.

/// One stretch of wind, holding from `start_m` until the next piece starts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WindPiece {
    pub(crate) start_m: f64,
    pub(crate) speed_mps: f64,
    pub(crate) from_deg: f64,
}

impl WindPiece {
    /// The wind this piece blows.
    pub(crate) fn vector(&self) -> super::WindVector {
        super::WindVector { speed_mps: self.speed_mps, from_deg: self.from_deg }
    }
}

/// The wind field along the course. Pieces are sorted by `start_m`, the first
/// starting at 0 (the request layer guarantees it).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Wind {
    pieces: Vec<WindPiece>,
}

impl Wind {
    /// No wind anywhere.
    pub fn calm() -> Self {
        Self { pieces: Vec::new() }
    }

    /// The same wind over the whole course.
    pub fn constant(speed_mps: f64, from_deg: f64) -> Self {
        Self::by_distance(vec![WindPiece { start_m: 0.0, speed_mps, from_deg }])
    }

    /// Piecewise wind; `pieces` must be sorted by strictly increasing `start_m`
    /// with the first at 0.
    pub(crate) fn by_distance(pieces: Vec<WindPiece>) -> Self {
        debug_assert!(pieces.windows(2).all(|w| w[0].start_m < w[1].start_m));
        Self { pieces }
    }

    /// The wind holding at distance `s_m` (calm before any piece).
    pub(crate) fn at(&self, s_m: f64) -> WindPiece {
        let idx = self.pieces.partition_point(|p| p.start_m <= s_m);
        match idx {
            0 => WindPiece { start_m: 0.0, speed_mps: 0.0, from_deg: 0.0 },
            i => self.pieces[i - 1],
        }
    }

    /// Distances at which the wind changes (the integrator never steps across).
    pub(crate) fn breakpoints_m(&self) -> impl Iterator<Item = f64> + '_ {
        self.pieces.iter().map(|p| p.start_m)
    }

    /// Whether any wind blows at all.
    /// The same wind with every speed times `factor`.
    pub(crate) fn scaled(&self, factor: f64) -> Self {
        Self { pieces: self.pieces.iter().map(|p| WindPiece { speed_mps: p.speed_mps * factor, ..*p }).collect() }
    }

    /// The same wind with every direction turned by `deg` (clockwise).
    pub(crate) fn rotated(&self, deg: f64) -> Self {
        Self { pieces: self.pieces.iter().map(|p| WindPiece { from_deg: (p.from_deg + deg).rem_euclid(360.0), ..*p }).collect() }
    }

    /// Speed and direction when one wind blows over the whole course.
    pub(crate) fn as_constant(&self) -> Option<(f64, f64)> {
        match self.pieces.as_slice() {
            [only] if only.start_m == 0.0 => Some((only.speed_mps, only.from_deg)),
            _ => None,
        }
    }

    pub(crate) fn is_calm(&self) -> bool {
        self.pieces.iter().all(|p| p.speed_mps == 0.0)
    }
}
