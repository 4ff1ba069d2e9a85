//! The Hessian of the pacing NLP's Lagrangian: each interval's curvature by
//! differences of its exact first derivatives, the rows' own second
//! partials, and the definite stand-ins the SQP falls back on.

use super::{POWER_SCALE_W, PacingNlp, Row, Var, WORK_SCALE_J};
use crate::optimize::qp::Triplets;
use crate::sim::IntervalMap;

/// Smallest curvature kept in the positive-definite stand-in Hessian.
pub(super) const MIN_CURVATURE: f64 = 1e-4;
/// Finite-difference steps for the second derivatives of an interval map.
const HESSIAN_STEP_MPS: f64 = 1e-5;
const HESSIAN_STEP_W: f64 = 1e-3;

/// Second derivatives [vv, vP, PP] of an interval's duration and end speed
/// in its start speed and power, and where they were taken.
#[derive(Debug, Clone, Copy)]
pub(super) struct Curvature {
    speed_mps: f64,
    power_w: f64,
    tau: [f64; 3],
    end_speed: [f64; 3],
    lowest_speed: [f64; 3],
}

/// An interval's curvature is taken again once its start speed or power has
/// moved this far since it was last taken; closer, the old one serves.
const CURVATURE_REUSE_MPS: f64 = 1e-3;
const CURVATURE_REUSE_W: f64 = 0.05;

impl PacingNlp<'_> {
    /// The exact Hessian of the Lagrangian: per interval, the second
    /// derivatives of end speed and duration (forward differences of the
    /// exact first derivatives) weighted by the multipliers of the Speed,
    /// Clock and work-link rows, plus the rows' explicit bilinear terms.
    pub(super) fn exact_hessian(&mut self, x: &[f64], multipliers: &[f64]) -> Triplets {
        let k = self.intervals;
        let pt = self.unpack(x);
        let (mut z_end, mut z_clock, mut z_energy, mut z_floor) = (vec![0.0; k], vec![0.0; k], vec![0.0; k], vec![0.0; k]);
        let mut z_exit = vec![0.0; self.exit_pieces.len()];
        for (r, row) in self.rows.iter().enumerate() {
            match *row {
                // Each row's sign on the end speed it reads.
                Row::Speed(i) => z_end[i] = multipliers[r],
                Row::SpeedBelow(i) => z_end[i] = -multipliers[r],
                Row::Exit(_, j) => z_exit[j] = -multipliers[r],
                Row::SpeedFloor(i) => z_floor[i] = multipliers[r],
                Row::Clock(i) => z_clock[i] = multipliers[r],
                Row::WorkLink(i) => z_energy[i] = multipliers[r] / WORK_SCALE_J,
                _ => {}
            }
        }
        let (mut blocks, mut convex) = (Triplets::default(), Triplets::default());
        for (p, piece) in self.shooter.pieces().iter().enumerate() {
            let i = piece.interval;
            let (entry, power) = (self.entry_var(p), pt.powers_w[i]);
            let v = self.entry_speed_mps(&pt, p);
            let vc = self.layout.col(entry);
            let base = self.maps[p];
            let c = match self.curvature[p] {
                Some(c) if (c.speed_mps - v).abs() < CURVATURE_REUSE_MPS && (c.power_w - power).abs() < CURVATURE_REUSE_W => c,
                _ => {
                    let c = self.map_curvature(p, v, power, vc.is_some(), &base);
                    self.curvature[p] = Some(c);
                    c
                }
            };
            let last = p + 1 == self.shooter.pieces_of(i).end;
            let w_end = match self.exit_of_piece[p] {
                Some(j) => z_exit[j],
                None if last => z_end[i],
                None => 0.0,
            };
            let w_low = if self.lowest_piece[i] == p { -z_floor[i] } else { 0.0 };
            // Weight on ∇²τ: Clock plus WorkLink (P·τ); WorkLink adds P–τ cross terms.
            let w_tau = z_clock[i] + z_energy[i] * power;
            let mut block = [0.0; 3];
            for (n, b) in block.iter_mut().enumerate() {
                *b = w_tau * c.tau[n] + w_end * c.end_speed[n] + w_low * c.lowest_speed[n];
            }
            block[1] += z_energy[i] * base.d_duration[0];
            block[2] += 2.0 * z_energy[i] * base.d_duration[1];
            let (vv, vp, pp) = (block[0], block[1] * POWER_SCALE_W, block[2] * POWER_SCALE_W * POWER_SCALE_W);
            let pc = i;
            let Some(vc) = vc else {
                blocks.push(pc, pc, pp);
                convex.push(pc, pc, pp.max(MIN_CURVATURE));
                continue;
            };
            let [a, b, c] = lift_eigenvalues(vv, vp, pp, MIN_CURVATURE);
            for (h, [a, b, c]) in [(&mut blocks, [vv, vp, pp]), (&mut convex, [a, b, c])] {
                h.push(pc.min(vc), pc.max(vc), b);
                h.push(pc, pc, c);
                h.push(vc, vc, a);
            }
        }
        // The time, work, balance and NP states enter only linearly or
        // bilinearly: a small floor keeps the stand-in definite. It is on
        // each interval's increment of a state, not on the state itself: a
        // floor on each absolute state would tie every later one to where
        // it is, so that a power early in the ride, which moves them all,
        // would be held back (and the QPs' changes would sweep from the
        // finish to the start over many iterations).
        for chain in [Var::Time, Var::Work, Var::Balance, Var::Np] {
            for n in 1..=k {
                let Some(c) = self.layout.col(chain(n)) else { continue };
                // ε·[(s_n − s_{n−1})² + (s_{n+1} − s_n)²]/2's second partials in s_n.
                match self.layout.col(chain(n + 1)) {
                    Some(next) => {
                        convex.push(c, c, 2.0 * MIN_CURVATURE);
                        convex.push(c, next, -MIN_CURVATURE);
                    }
                    None => convex.push(c, c, MIN_CURVATURE),
                }
            }
        }
        // The recovery powers (the smooth model's) get the same floor in the
        // stand-in. A recovery power whose balance no floor downstream
        // presses on is free along r (P fixed): the same floor in the model
        // itself damps that drift (a proximal term; it leaves the NLP's
        // answer alone).
        for i in 0..k {
            if let Some(c) = self.layout.col(Var::Recovery(i)) {
                convex.push(c, c, MIN_CURVATURE);
                blocks.push(c, c, MIN_CURVATURE);
            }
        }
        let mut exact = Triplets::default();
        for &(r, a, b, v) in &self.second {
            // Each partial is one entry of the symmetric Hessian, kept in the upper triangle.
            exact.push(a.min(b), a.max(b), multipliers[r] * v);
        }
        for (r, c, v) in blocks.entries() {
            exact.push(r, c, v);
        }
        self.stand_in = convex;
        self.blocks = blocks;
        self.rows_psd = None;
        exact
    }

    /// Forward differences of the exact first derivatives of piece `p` at
    /// (v, P); in the entry speed only if it is a variable (`entry_free`).
    pub(super) fn map_curvature(&self, p: usize, v: f64, power: f64, entry_free: bool, base: &IntervalMap) -> Curvature {
        let by_power = self.shooter.ride_piece(p, v, power + HESSIAN_STEP_W).unwrap_or(*base);
        // An entry speed at the braking envelope is differenced from below:
        // above it the entry is capped, and the map flat in it.
        let hv = if v + HESSIAN_STEP_MPS > self.shooter.entry_cap_mps(p) { -HESSIAN_STEP_MPS } else { HESSIAN_STEP_MPS };
        let by_speed = if entry_free { self.shooter.ride_piece(p, v + hv, power).unwrap_or(*base) } else { *base };
        let second = |f: fn(&IntervalMap) -> [f64; 2]| {
            let (g, gp, gv) = (f(base), f(&by_power), f(&by_speed));
            let vv = (gv[0] - g[0]) / hv;
            let pp = (gp[1] - g[1]) / HESSIAN_STEP_W;
            let vp = if entry_free { 0.5 * ((gp[0] - g[0]) / HESSIAN_STEP_W + (gv[1] - g[1]) / hv) } else { 0.0 };
            [vv, vp, pp]
        };
        Curvature {
            speed_mps: v,
            power_w: power,
            tau: second(|m| m.d_duration),
            end_speed: second(|m| m.d_end_speed),
            lowest_speed: second(|m| m.d_lowest_speed),
        }
    }
}

impl PacingNlp<'_> {
    /// `base` plus the positive semidefinite part of each row's own
    /// curvature under `multipliers` (those of the last Hessian), taken
    /// once per Hessian.
    pub(super) fn with_rows_psd(&mut self, mut base: Triplets, multipliers: &[f64]) -> Triplets {
        let second = &self.second;
        let psd = self
            .rows_psd
            .get_or_insert_with(|| second.chunk_by(|x, y| x.0 == y.0).flat_map(|group| psd_block(group, multipliers)).collect());
        for (a, b, v) in psd.entries() {
            base.push(a, b, v);
        }
        base
    }
}

/// The positive semidefinite part of one row's curvature (its explicit
/// second partials `group`, weighted by the row's multiplier), as
/// upper-triangle entries.
fn psd_block(group: &[(usize, usize, usize, f64)], multipliers: &[f64]) -> Vec<(usize, usize, f64)> {
    let mut cols: Vec<usize> = group.iter().flat_map(|&(_, a, b, _)| [a, b]).collect();
    cols.sort_unstable();
    cols.dedup();
    let n = cols.len();
    let at = |c: usize| cols.partition_point(|&x| x < c);
    let mut block = vec![0.0; n * n];
    for &(r, a, b, v) in group {
        let (i, j) = (at(a), at(b));
        block[i * n + j] += multipliers[r] * v;
        if i != j {
            block[j * n + i] += multipliers[r] * v;
        }
    }
    let psd = crate::optimize::convexify::psd_part(&block, n);
    let mut entries = Vec::with_capacity(n * (n + 1) / 2);
    for i in 0..n {
        for j in i..n {
            entries.push((cols[i], cols[j], psd[i * n + j]));
        }
    }
    entries
}

/// The symmetric 2×2 [[a, b], [b, c]] with its eigenvalues below `floor`
/// raised to it (eigenvectors kept).
fn lift_eigenvalues(a: f64, b: f64, c: f64, floor: f64) -> [f64; 3] {
    let mean = 0.5 * (a + c);
    let radius = (0.25 * (a - c).powi(2) + b * b).sqrt();
    let (lo, hi) = (mean - radius, mean + radius);
    if lo >= floor {
        return [a, b, c];
    }
    if radius < 1e-300 {
        return [floor.max(a), 0.0, floor.max(c)];
    }
    // Eigenvector of hi: (b, hi − a) or (hi − c, b).
    let (ex, ey) = if (hi - a).abs() + b.abs() > (hi - c).abs() + b.abs() { (b, hi - a) } else { (hi - c, b) };
    let norm = (ex * ex + ey * ey).sqrt();
    let (ux, uy) = (ex / norm, ey / norm);
    let (l1, l2) = (hi.max(floor), lo.max(floor));
    // l1·u uᵀ + l2·(I − u uᵀ).
    [l2 + (l1 - l2) * ux * ux, (l1 - l2) * ux * uy, l2 + (l1 - l2) * uy * uy]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lifting_keeps_definite_blocks_and_fixes_indefinite_ones() {
        assert_eq!(lift_eigenvalues(2.0, 0.5, 1.0, 1e-3), [2.0, 0.5, 1.0]);
        let [a, b, c] = lift_eigenvalues(1.0, 2.0, 1.0, 0.1);
        // Eigenvalues of the original: 3 and −1 → 3 and 0.1.
        let (mean, radius) = (0.5 * (a + c), (0.25 * (a - c).powi(2) + b * b).sqrt());
        assert!((mean + radius - 3.0).abs() < 1e-12 && (mean - radius - 0.1).abs() < 1e-12);
    }
}

#[cfg(test)]
mod lagrangian_tests {
    use super::super::Kink;
    use super::*;
    use crate::course::{Course, SegmentSpec};
    use crate::optimize::sqp::Nlp;
    use crate::physics::{Rider, Wind};
    use crate::problem::Limits;
    use crate::sim::SimOptions;
    use crate::sim::{Shooter, WPrime};

    /// The Hessian the SQP is given is the Lagrangian's: central differences
    /// of ∇f + Jᵀz, at a point off the dynamics, for every kind of row.
    #[test]
    fn the_hessian_is_the_lagrangians() {
        let seg = |length_m: f64, grade: f64, corner_radius_m| SegmentSpec {
            length_m,
            grade,
            heading_deg: Some(30.0),
            crr: None,
            corner_radius_m,
        };
        // Bends inside intervals 3 and 6, their exit speeds variables of their own.
        let course =
            Course::from_segments(&[seg(300.0, 0.02, Some(20.0)), seg(250.0, -0.03, Some(30.0)), seg(330.0, 0.05, None)]).expect("course");
        let rider = Rider::with_defaults(75.0, 0.26);
        let env = crate::physics::Environment { air_density_kg_m3: 1.2, wind: Wind::constant(3.0, 250.0) };
        let cues: Vec<f64> = (1..11).map(|i| 80.0 * i as f64).collect();
        let shooter = Shooter::new(&course, &rider, &env, &cues, &SimOptions::with_start_speed(9.0));
        let limits = Limits {
            mean_power_w: None,
            work_j: None,
            normalized_power_w: Some(240.0),
            max_power_w: Some(500.0),
            min_power_w: 0.0,
            peak_30s_w: Some(330.0),
            w_prime: Some(WPrime { cp_w: 250.0, w_prime_j: 15_000.0 }),
            max_step_w: None,
        };
        let mut nlp = PacingNlp::new(&shooter, 9.0, limits, Kink::Smooth);
        assert_eq!(nlp.exit_pieces.len(), 2, "the bends are nodes");
        let powers: Vec<f64> = (0..nlp.intervals).map(|i| 200.0 + 40.0 * ((i as f64) * 1.3).sin()).collect();
        let point = nlp.consistent_point(&powers).expect("ride");
        let mut x = nlp.pack(&point);
        for (i, xi) in x.iter_mut().enumerate() {
            *xi += 1e-3 * ((i as f64) * 0.7).cos();
        }
        let m = nlp.rows().len();
        let z: Vec<f64> = (0..m).map(|r| 0.3 + 0.5 * ((r as f64) * 1.1).sin()).collect();
        let n = nlp.dimension();
        let lagrangian_gradient = |nlp: &mut PacingNlp, x: &[f64]| {
            let (_, d) = nlp.evaluate(x).expect("domain");
            let mut g = d.gradient.clone();
            d.jacobian.mul_transpose_add(&z, &mut g);
            g
        };
        nlp.evaluate(&x).expect("domain");
        let upper = nlp.hessian(&x, &z);
        let mut exact = vec![0.0; n * n];
        for (r, c, v) in upper.entries() {
            exact[r * n + c] += v;
            if r != c {
                exact[c * n + r] += v;
            }
        }
        // The proximal floor on the recovery powers is the model's own (see `hessian`).
        for i in 0..nlp.intervals {
            if let Some(c) = nlp.layout.col(Var::Recovery(i)) {
                exact[c * n + c] -= MIN_CURVATURE;
            }
        }
        let h = 1e-6;
        let mut worst = (0.0_f64, 0, 0, 0.0, 0.0);
        for j in 0..n {
            let (mut up, mut down) = (x.clone(), x.clone());
            up[j] += h;
            down[j] -= h;
            let (gu, gd) = (lagrangian_gradient(&mut nlp, &up), lagrangian_gradient(&mut nlp, &down));
            for i in 0..n {
                let fd = (gu[i] - gd[i]) / (2.0 * h);
                let err = (fd - exact[i * n + j]).abs() / (1.0 + fd.abs());
                if err > worst.0 {
                    worst = (err, i, j, exact[i * n + j], fd);
                }
            }
        }
        assert!(worst.0 < 1e-4, "H[{}][{}] = {} vs {} by differences", worst.1, worst.2, worst.3, worst.4);
    }
}
