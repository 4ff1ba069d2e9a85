//! The pacing problem of docs/model.md as an NLP in multiple-shooting form.
//!
//! Variables: the power of every cue interval and, at every cue boundary,
//! the speed, the elapsed time, the work done, with a CP/W′ pair the W′
//! balance (and per interval its recovery power, see [`Var::Recovery`]), and
//! with an NP limit the integral ∫ Pbar30⁴ dt. Each interval is ridden on its own by the [`Shooter`], which
//! gives its end speed and duration with exact derivatives; the boundary
//! states are tied together by equality rows. The objective is the finish
//! time t_K and every limit is a short row in a few neighbouring boundary
//! states — mean power is e_K − M·t_K ≤ 0, a 30 s window reads e and t at
//! its two ends — so the Jacobian and the Hessian are sparse and banded.

mod hessian;
mod layout;
mod np;
mod rows;
mod start;
mod terms;
mod windows;
mod wprime;

use super::qp::Triplets;
use super::sqp::{Derivatives, Nlp, Values};
use crate::problem::Limits;
use crate::sim::{IntervalMap, Shooter, SimError};
use hessian::Curvature;
use layout::{Block, Layout, with_start};
pub(crate) use layout::{Point, Var};
use np::interval_integral;
pub(crate) use rows::Row;
use rows::rows_for;
use start::MeanPowerPrice;
use wprime::balance_step;
pub(crate) use wprime::{Branch, Kink};

/// Power variables are in units of this many watts.
pub(crate) const POWER_SCALE_W: f64 = 100.0;
/// No plan has the rider slower than this at a change of gradient or a
/// cue (or than its starting plan, where that is slower and the interval's
/// own power limits could not lift the rider clear of it). The pacing problem's
/// time-weighted mean power pays for every second of crawling with power
/// to spend elsewhere, so over a steep crest or up a finishing ramp its
/// optimum creeps towards the stall at 0.5 m/s, where the model ends and no
/// optimum is attained; below 1 m/s the propulsive force is capped, a kink.
/// The floor keeps the answer a true optimum of a well-posed problem
/// (docs/real-roads.md measures what it costs against that infimum), 1 %
/// above the cap so that the RK4 stages of a step that ends on the floor
/// stay clear of the kink.
pub const SPEED_FLOOR_MPS: f64 = 1.01;
/// How far below its starting plan's lowest speed an interval's floor lies,
/// where that plan is slower than [`SPEED_FLOOR_MPS`].
const FLOOR_MARGIN_MPS: f64 = 0.01;
/// How far below 0 W a trial power may lie and still be ridden.
const POWER_FLOOR_SLACK_W: f64 = 1e-3;
/// W′ balance variables are in kJ.
const BALANCE_SCALE_J: f64 = 1000.0;
/// Work variables are in units of this many joules (seconds at 300 W).
const WORK_SCALE_J: f64 = 300.0;
/// Smallest move of a settling start speed (m/s): a plan ridden from a
/// start this far off its fixed point moves its finish by ~10⁻⁹ s and a
/// binding W′ floor by ~10⁻⁷ J.
const SETTLE_STEP_MPS: f64 = 1e-8;

/// The pacing NLP for one problem and one start speed.
pub(crate) struct PacingNlp<'a> {
    shooter: &'a Shooter,
    intervals: usize,
    start_speed_mps: f64,
    limits: Limits,
    rows: Vec<Row>,
    n_eq: usize,
    /// Where each variable sits in the vector.
    layout: Layout,
    /// Piece maps at the last point whose derivatives were taken.
    maps: Vec<IntervalMap>,
    /// Per piece, the bend speed its end is ([`Var::Exit`]), if it ends at a bend.
    exit_of_piece: Vec<Option<usize>>,
    /// Per bend speed, the piece that ends at it.
    exit_pieces: Vec<usize>,
    /// Per interval, its slowest piece at the last point evaluated (the one
    /// its [`Row::SpeedFloor`] reads).
    lowest_piece: Vec<usize>,
    /// Explicit second partials of the rows at that point: (row, a, b, value), scaled.
    second: Vec<(usize, usize, usize, f64)>,
    /// The last point evaluated, with its values and derivatives.
    last: Option<(Vec<f64>, Values, Derivatives)>,
    /// Each piece's map curvature, where it was last taken.
    curvature: Vec<Option<Curvature>>,
    /// Whether recovery powers are variables ([`Kink::Smooth`] with CP/W′).
    smooth: bool,
    /// Each interval's W′ branch ([`Kink::Branches`] with CP/W′; else empty).
    branches: Vec<Branch>,
    /// Multipliers to start the SQP from (a resumed or re-run solve).
    warm_multipliers: Option<Vec<f64>>,
    /// The start speed for a mean power, while the start speed follows the plan.
    settle: bool,
    /// The stand-in Hessian's interval blocks and floors at the last
    /// [`Nlp::hessian`] (the rows' part is added only when
    /// [`Nlp::stand_in`] is asked for).
    stand_in: Triplets,
    /// The last Hessian's interval blocks, exact (for [`Nlp::partly_convex`]).
    blocks: Triplets,
    /// The positive semidefinite parts of the rows' own curvature under the
    /// last Hessian's multipliers, once the partly convex Hessian or the
    /// stand-in has asked for them (both add the same ones).
    rows_psd: Option<Triplets>,
    /// Per boundary, the intervals its 30 s windows are read in (see
    /// [`PacingNlp::relayout`]; empty: where they lie at each point).
    window_intervals: Vec<(usize, usize)>,
    /// Whether the windows are read where they lie at each point, for good.
    windows_free: bool,
    /// Each interval's [`Row::SpeedFloor`], m/s.
    speed_floors_mps: Vec<f64>,
    /// Whether the next point evaluated sets the floors ([`PacingNlp::fit_speed_floors`]).
    fit_floors: bool,
    /// Whether the start speed is the default one, tied to the plan's mean
    /// power ([`PacingNlp::tie_start`]).
    tied: bool,
    /// Then the objective's price on mean power ([`start`]); `None` until
    /// the first point is evaluated.
    price: Option<MeanPowerPrice>,
    /// How the rows move with the start speed at the last point evaluated:
    /// (row, ∂c/∂v₀ in the row's scaled units per m/s).
    start_partials: Vec<(usize, f64)>,
}

impl<'a> PacingNlp<'a> {
    pub(crate) fn new(shooter: &'a Shooter, start_speed_mps: f64, limits: Limits, kink: Kink) -> Self {
        let k = shooter.interval_count();
        let smooth = kink == Kink::Smooth && limits.w_prime.is_some();
        let mut exit_of_piece = Vec::with_capacity(shooter.pieces().len());
        let mut exit_pieces = Vec::new();
        for (p, piece) in shooter.pieces().iter().enumerate() {
            exit_of_piece.push(piece.at_bend.then_some(exit_pieces.len()));
            if piece.at_bend {
                exit_pieces.push(p);
            }
        }
        let exit_intervals: Vec<usize> = exit_pieces.iter().map(|&p| shooter.pieces()[p].interval).collect();
        // A boundary whose braking cap can bind is a node: its speed is
        // bounded by the unbraked arrival and the cap, not tied to one map.
        let node_boundaries: Vec<bool> =
            (0..k.saturating_sub(1)).map(|i| shooter.pieces()[shooter.pieces_of(i).end - 1].node_end).collect();
        let layout =
            Layout::new(k, exit_intervals.len(), limits.needs_work_states(), limits.w_prime.is_some(), smooth, limits.normalized_power_w);
        let (rows, n_eq) = rows_for(k, &limits, smooth, &node_boundaries, &exit_intervals);
        Self {
            shooter,
            intervals: k,
            start_speed_mps,
            limits,
            rows,
            n_eq,
            layout,
            maps: Vec::new(),
            curvature: vec![None; exit_of_piece.len()],
            exit_of_piece,
            exit_pieces,
            lowest_piece: vec![0; k],
            second: Vec::new(),
            last: None,
            speed_floors_mps: vec![SPEED_FLOOR_MPS; k],
            fit_floors: false,
            smooth,
            branches: Vec::new(),
            warm_multipliers: None,
            settle: false,
            stand_in: Triplets::default(),
            blocks: Triplets::default(),
            rows_psd: None,
            window_intervals: Vec::new(),
            windows_free: false,
            tied: false,
            price: None,
            start_partials: Vec::new(),
        }
    }

    /// The start speed is the default one, the flat steady speed at the
    /// plan's own mean power: the objective prices mean power by what it
    /// gains through the start ([`start`]), repriced at every accepted point.
    /// The first price is set at the first point evaluated, under the
    /// multipliers the run starts from.
    pub(crate) fn tie_start(&mut self) {
        self.tied = true;
    }

    /// Ties the start as `other` does, at `other`'s price.
    pub(crate) fn tie_start_as(&mut self, other: &PacingNlp<'_>) {
        (self.tied, self.price) = (other.tied, other.price);
    }

    /// The objective at `pt` and its gradient.
    fn objective(&self, pt: &Point) -> (f64, Vec<f64>) {
        match self.price {
            Some(price) => (price.objective(pt), price.gradient(pt, &self.layout)),
            None => (pt.times_s[self.intervals], MeanPowerPrice::default().gradient(pt, &self.layout)),
        }
    }

    /// The price on mean power at `pt` under `multipliers` ([`start`]).
    fn priced(&self, pt: &Point, multipliers: &[f64]) -> MeanPowerPrice {
        MeanPowerPrice::at(pt.mean_power_w(), &self.start_partials, multipliers, |p| self.shooter.flat_steady_speed_mps(p))
    }

    /// Rides from `start_speed_mps` from now on (the variables keep their
    /// layout: the start speed is not one of them).
    pub(crate) fn set_start_speed(&mut self, start_speed_mps: f64) {
        self.start_speed_mps = start_speed_mps;
        self.last = None;
    }

    /// The speed the first interval starts at.
    pub(crate) fn start_speed_mps(&self) -> f64 {
        self.start_speed_mps
    }

    /// From now on, moves the start speed to the flat steady speed at the mean power of every
    /// point the SQP accepts ([`Nlp::refresh`]), so that it converges with
    /// the plan to the fixed point it depends on.
    pub(crate) fn settle_start(&mut self) {
        self.settle = true;
    }

    /// What each constraint row stands for.
    pub(crate) fn rows(&self) -> &[Row] {
        &self.rows
    }

    /// The multipliers the next SQP run starts from instead of the default guess.
    pub(crate) fn warm_multipliers(&mut self, multipliers: Vec<f64>) {
        self.warm_multipliers = Some(multipliers);
    }

    /// Has the next point evaluated (the starting plan of the next run) set
    /// each interval's speed floor: [`SPEED_FLOOR_MPS`], or just under the
    /// interval's lowest speed there where that is slower and the interval
    /// ridden at its power ceiling would be too ([`PacingNlp::clears_floor`]),
    /// so that a climb the limits only let the rider crawl up stays
    /// feasible. (Taken from that point's own rides, which the run needs
    /// anyway.)
    pub(crate) fn fit_speed_floors(&mut self) {
        self.fit_floors = true;
        self.last = None;
    }

    /// Each interval's speed floor, m/s.
    pub(crate) fn speed_floors_mps(&self) -> &[f64] {
        &self.speed_floors_mps
    }

    /// Takes the speed floors of another model of the same course.
    pub(crate) fn set_speed_floors(&mut self, floors_mps: &[f64]) {
        self.speed_floors_mps = floors_mps.to_vec();
        self.fit_floors = false;
        self.last = None;
    }

    /// The variable vector of a point.
    pub(crate) fn pack(&self, point: &Point) -> Vec<f64> {
        self.layout.pack(point)
    }

    /// The point of a variable vector: the start states are fixed (the
    /// start speed, 0 s, 0 J, a full W′, 0), and with W′ branches the
    /// recovery powers follow from each interval's branch.
    pub(crate) fn unpack(&self, x: &[f64]) -> Point {
        let l = &self.layout;
        let powers_w: Vec<f64> = l.states(x, Block::Power).iter().map(|p| p * POWER_SCALE_W).collect();
        let speeds_mps = with_start(self.start_speed_mps, l.states(x, Block::Speed), 1.0);
        let exits_mps = l.states(x, Block::Exit).to_vec();
        let times_s = with_start(0.0, l.states(x, Block::Time), 1.0);
        let work_j = if l.has(Block::Work) { with_start(0.0, l.states(x, Block::Work), WORK_SCALE_J) } else { Vec::new() };
        let (balances_j, recovery_w) = match &self.limits.w_prime {
            Some(wp) => {
                let balances = with_start(wp.w_prime_j, l.states(x, Block::Balance), BALANCE_SCALE_J);
                let recovery = if self.smooth {
                    l.states(x, Block::Recovery).iter().map(|r| r * POWER_SCALE_W).collect()
                } else {
                    self.branches.iter().zip(&powers_w).map(|(b, p)| if *b == Branch::Recovery { wp.cp_w - p } else { 0.0 }).collect()
                };
                (balances, recovery)
            }
            None => (Vec::new(), Vec::new()),
        };
        let np_integral_w4s = if l.has(Block::Np) { with_start(0.0, l.states(x, Block::Np), l.np_scale()) } else { Vec::new() };
        Point { powers_w, speeds_mps, exits_mps, times_s, work_j, balances_j, np_integral_w4s, recovery_w }
    }

    /// The variable piece `p` is entered at: its interval's start speed, or
    /// the speed after the bend before it.
    pub(super) fn entry_var(&self, p: usize) -> Var {
        match p.checked_sub(1).and_then(|q| self.exit_of_piece[q]) {
            Some(j) => Var::Exit(j),
            None => Var::Speed(self.shooter.pieces()[p].interval),
        }
    }

    /// The speed piece `p` is entered at, at `pt`.
    fn entry_speed_mps(&self, pt: &Point, p: usize) -> f64 {
        match self.entry_var(p) {
            Var::Exit(j) => pt.exits_mps[j],
            _ => pt.speeds_mps[self.shooter.pieces()[p].interval],
        }
    }

    /// The consistent point for `powers_w`: every state by riding the
    /// intervals in order, recovery powers max(0, CP − P) (the model's step).
    pub(crate) fn consistent_point(&self, powers_w: &[f64]) -> Result<Point, SimError> {
        let recovery_w = self.limits.w_prime.map(|wp| powers_w.iter().map(|p| (wp.cp_w - p).max(0.0)).collect()).unwrap_or_default();
        self.ridden(powers_w, recovery_w)
    }

    /// Every state ridden from these powers and recovery powers (one each
    /// per interval; the latter empty without CP/W′).
    fn ridden(&self, powers_w: &[f64], recovery_w: Vec<f64>) -> Result<Point, SimError> {
        let k = self.intervals;
        let (mut speeds_mps, mut times_s, mut work_j) = (vec![self.start_speed_mps], vec![0.0], vec![0.0]);
        let mut exits_mps = Vec::with_capacity(self.exit_pieces.len());
        let mut balances_j = self.limits.w_prime.map(|wp| vec![wp.w_prime_j]).unwrap_or_default();
        let mut v = self.start_speed_mps;
        for (i, &p) in powers_w.iter().enumerate() {
            let mut tau = 0.0;
            for piece in self.shooter.pieces_of(i) {
                let (end, duration) = self.shooter.piece_end(piece, v, p)?;
                if self.exit_of_piece[piece].is_some() {
                    exits_mps.push(end);
                }
                (v, tau) = (end, tau + duration);
            }
            if i + 1 < k {
                speeds_mps.push(v);
            }
            times_s.push(times_s[i] + tau);
            work_j.push(work_j[i] + p * tau);
            if let Some(wp) = &self.limits.w_prime {
                balances_j.push(balance_step(wp, balances_j[i], p, recovery_w[i], tau).value);
            }
        }
        let mut point = Point {
            powers_w: powers_w.to_vec(),
            speeds_mps,
            exits_mps,
            times_s,
            work_j,
            balances_j,
            np_integral_w4s: Vec::new(),
            recovery_w,
        };
        if self.limits.normalized_power_w.is_some() {
            let mut np_integral_w4s = vec![0.0];
            for i in 0..k {
                np_integral_w4s.push(np_integral_w4s[i] + interval_integral(&point, i).value);
            }
            point.np_integral_w4s = np_integral_w4s;
        }
        if !self.layout.has(Block::Work) {
            point.work_j.clear();
        }
        Ok(point)
    }

    /// Every piece's map at `pt`, with its derivatives when `track`; `None`
    /// where the rider stalls.
    fn ride_maps(&self, pt: &Point, track: bool) -> Option<Vec<IntervalMap>> {
        let mut maps = Vec::with_capacity(self.exit_of_piece.len());
        for (piece, at) in self.shooter.pieces().iter().zip(0..) {
            let (v, p) = (self.entry_speed_mps(pt, at), pt.powers_w[piece.interval]);
            // The QP keeps a power floor of 0 W only to its own tolerance: a
            // coasting interval may be stepped to −10⁻⁹ W, which the model
            // rides as it would 0 W (the floor's row does the rest).
            if !(v.is_finite() && p.is_finite()) || p < -POWER_FLOOR_SLACK_W {
                return None;
            }
            let map = if track { self.shooter.ride_piece(at, v, p) } else { self.shooter.piece_map(at, v, p) };
            maps.push(map.ok()?);
        }
        Some(maps)
    }

    /// Each interval's slowest piece in `maps`, the one its speed floor reads.
    fn lowest_pieces(&self, maps: &[IntervalMap]) -> Vec<usize> {
        (0..self.intervals)
            .map(|i| {
                let pieces = self.shooter.pieces_of(i);
                pieces.clone().min_by(|&a, &b| maps[a].lowest_speed_mps.total_cmp(&maps[b].lowest_speed_mps)).unwrap_or(pieces.start)
            })
            .collect()
    }

    /// Whether interval `i`, entered at `entry_mps` and ridden at the most
    /// power its limits allow it alone (`max_power_w`, `peak_30s_w`; without
    /// either, any), stays clear of the speed floor. Then a starting plan
    /// that crawls there below the floor is only a poor guess, and the floor
    /// stays where it is: lowered under 1 m/s it would let the SQP's path
    /// run along the propulsive force's cap there, a kink on which its line
    /// search stalls (a starting plan that coasts into a hairpin at the
    /// foot of a climb, and crawls up from it at 41 W).
    fn clears_floor(&self, i: usize, entry_mps: f64) -> bool {
        let Some(ceiling_w) = [self.limits.max_power_w, self.limits.peak_30s_w].into_iter().flatten().reduce(f64::min) else {
            return true;
        };
        let mut speed_mps = entry_mps;
        for p in self.shooter.pieces_of(i) {
            let Ok(map) = self.shooter.piece_map(p, speed_mps, ceiling_w) else {
                return false;
            };
            if map.lowest_speed_mps - FLOOR_MARGIN_MPS < SPEED_FLOOR_MPS {
                return false;
            }
            let piece = &self.shooter.pieces()[p];
            // A node's end speed is the unbraked arrival; the next piece starts braked.
            speed_mps = if piece.node_end { map.end_speed_mps.min(piece.end_cap_mps) } else { map.end_speed_mps };
        }
        true
    }

    /// Values and derivatives at `x`; `None` where the rider stalls.
    fn evaluate(&mut self, x: &[f64]) -> Option<(Values, Derivatives)> {
        let pt = self.unpack(x);
        let maps = self.ride_maps(&pt, true)?;
        self.lowest_piece = self.lowest_pieces(&maps);
        if std::mem::take(&mut self.fit_floors) {
            for (i, &p) in self.lowest_piece.iter().enumerate() {
                let lowest_mps = maps[p].lowest_speed_mps;
                self.speed_floors_mps[i] = if lowest_mps - FLOOR_MARGIN_MPS >= SPEED_FLOOR_MPS || self.clears_floor(i, pt.speeds_mps[i]) {
                    SPEED_FLOOR_MPS
                } else {
                    lowest_mps - FLOOR_MARGIN_MPS
                };
            }
        }
        let mut constraints = Vec::with_capacity(self.rows.len());
        let mut jacobian = Triplets::default();
        let mut second = Vec::new();
        self.start_partials.clear();
        for (r, &row) in self.rows.iter().enumerate() {
            let terms = self.row_terms(row, &pt, &maps);
            let scale = row.scale(self.layout.np_scale());
            constraints.push(terms.value / scale);
            for (var, partial) in terms.grad {
                if let Some(c) = self.layout.col(var) {
                    jacobian.push(r, c, partial * self.layout.unit(var) / scale);
                } else if var == Var::Speed(0) {
                    self.start_partials.push((r, partial / scale));
                }
            }
            for (a, b, partial) in terms.hess {
                if let (Some(ca), Some(cb)) = (self.layout.col(a), self.layout.col(b)) {
                    second.push((r, ca, cb, partial * self.layout.unit(a) * self.layout.unit(b) / scale));
                }
            }
        }
        if self.tied && self.price.is_none() {
            self.price = Some(self.priced(&pt, &self.initial_multipliers()));
        }
        let (objective, gradient) = self.objective(&pt);
        let values = Values { objective, constraints };
        self.maps = maps;
        self.second = second;
        Some((values, Derivatives { gradient, jacobian }))
    }
}

impl Nlp for PacingNlp<'_> {
    fn dimension(&self) -> usize {
        self.layout.dimension()
    }

    fn equality_count(&self) -> usize {
        self.n_eq
    }

    fn inequality_count(&self) -> usize {
        self.rows.len() - self.n_eq
    }

    /// Trial points are evaluated with derivatives: most full steps are
    /// accepted, and then [`Nlp::derivatives`] finds them ready.
    fn values(&mut self, x: &[f64]) -> Option<Values> {
        let (values, derivs) = self.evaluate(x)?;
        self.last = Some((x.to_vec(), values.clone(), derivs));
        Some(values)
    }

    /// Clock rows start at 1: each second of an interval is a second of the
    /// finish time (the exact multipliers when no limit binds).
    fn initial_multipliers(&self) -> Vec<f64> {
        if let Some(z) = &self.warm_multipliers {
            return z.clone();
        }
        self.rows.iter().map(|r| if matches!(r, Row::Clock(_)) { 1.0 } else { 0.0 }).collect()
    }

    /// Ridden without derivatives (a longer step is rarely the one taken);
    /// the state the next Hessian and [`Nlp::derivatives`] read (the last
    /// evaluated point's) is left as it is.
    fn probe(&mut self, x: &[f64]) -> Option<Values> {
        let pt = self.unpack(x);
        let maps = self.ride_maps(&pt, false)?;
        let lowest = self.lowest_pieces(&maps);
        let kept = std::mem::replace(&mut self.lowest_piece, lowest);
        let scale = self.layout.np_scale();
        let constraints = self.rows.iter().map(|&row| self.row_terms(row, &pt, &maps).value / row.scale(scale)).collect();
        self.lowest_piece = kept;
        Some(Values { objective: self.objective(&pt).0, constraints })
    }

    fn derivatives(&mut self, x: &[f64]) -> Option<(Values, Derivatives)> {
        if let Some((at, mut values, mut derivs)) = self.last.take() {
            if at == x {
                // Priced again since: the objective moves with the price.
                (values.objective, derivs.gradient) = self.objective(&self.unpack(x));
                return Some((values, derivs));
            }
        }
        self.evaluate(x)
    }

    /// With a settling start ([`PacingNlp::settle_start`]), the start speed
    /// for the mean power at `x`, if it moved by `SETTLE_STEP_MPS` or more
    /// (each move costs the point's derivatives again). The states at `x`
    /// then miss the new start by a little, which the next step's equality
    /// rows take up. With the start tied to the mean power, the price on
    /// mean power is set again at `x` under `multipliers` ([`start`]).
    fn refresh(&mut self, x: &[f64], multipliers: &[f64]) {
        let pt = self.unpack(x);
        if self.tied {
            self.price = Some(self.priced(&pt, multipliers));
        }
        if !self.settle {
            return;
        }
        let start = self.shooter.flat_steady_speed_mps(pt.mean_power_w());
        if start.is_finite() && (start - self.start_speed_mps).abs() >= SETTLE_STEP_MPS {
            self.set_start_speed(start);
        }
    }

    fn local_row(&self, row: usize) -> bool {
        self.rows[row].is_local()
    }

    /// Speed floors bind rarely, and an interval's lowest speed moves a lot
    /// from step to step.
    fn screened_by_slack(&self, row: usize) -> bool {
        matches!(self.rows[row], Row::SpeedFloor(_))
    }

    fn row_label(&self, row: usize) -> String {
        format!("{:?}", self.rows[row])
    }

    fn var_label(&self, col: usize) -> String {
        self.layout.var_at(col).map_or_else(|| format!("x{col}"), |v| format!("{v:?}"))
    }

    /// The states ridden from the powers (and recovery powers) of `x`;
    /// with branches, the balance by the model's step.
    fn corrected(&mut self, x: &[f64]) -> Option<Vec<f64>> {
        let trial = self.unpack(x);
        let point = if self.smooth { self.ridden(&trial.powers_w, trial.recovery_w) } else { self.consistent_point(&trial.powers_w) };
        Some(self.pack(&point.ok()?))
    }

    /// Interleaved by boundary: P_k, v_k, t_k, e_k, b_k, r_k.
    fn band_position(&self) -> Vec<usize> {
        let exit_intervals: Vec<usize> = self.exit_pieces.iter().map(|&p| self.shooter.pieces()[p].interval).collect();
        self.layout.band_position(&exit_intervals)
    }

    /// The exact Hessian of the Lagrangian ([`PacingNlp::exact_hessian`]).
    fn hessian(&mut self, x: &[f64], multipliers: &[f64]) -> Triplets {
        let mut h = self.exact_hessian(x, multipliers);
        if let Some(price) = self.price {
            price.add_hessian(&self.unpack(x), &self.layout, &mut h);
        }
        h
    }

    /// The last Hessian's interval blocks as they are, with each row's own
    /// curvature through its positive semidefinite part.
    fn partly_convex(&mut self, multipliers: &[f64]) -> Option<Triplets> {
        let blocks = self.blocks.clone();
        Some(self.with_rows_psd(blocks, multipliers))
    }

    /// The powers, the speeds after bends (which only inequalities bound)
    /// and, in the smooth W′ model, the recovery powers.
    fn controls(&self) -> Vec<usize> {
        let (powers, recoveries) = ((0..self.intervals).map(Var::Power), (0..self.intervals).map(Var::Recovery));
        let exits = (0..self.exit_pieces.len()).map(Var::Exit);
        powers.chain(exits).chain(recoveries).filter_map(|var| self.layout.col(var)).collect()
    }

    /// The last Hessian's interval blocks with their eigenvalues lifted to a
    /// floor, a floor on the states' increments, and each row's own
    /// curvature through its positive semidefinite part (a balance step's is
    /// indefinite in b, P and τ, a window's in P and t).
    fn stand_in(&mut self, multipliers: &[f64]) -> Triplets {
        let convex = self.stand_in.clone();
        self.with_rows_psd(convex, multipliers)
    }
}
