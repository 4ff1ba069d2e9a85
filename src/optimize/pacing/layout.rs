//! Where each variable of the pacing NLP sits in its vector, fixed once per
//! NLP: the powers, then by kind the states at boundaries 1..=K (speeds to
//! K − 1), each kind in its own unit, so that every entry is of order one.

use super::{BALANCE_SCALE_J, POWER_SCALE_W, WORK_SCALE_J};

/// Which state a variable is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub(crate) enum Var {
    Power(usize),
    Speed(usize),
    /// The speed after bend j (counted over the whole course) where its
    /// braking cap can bind: min(unbraked arrival, cap), see [`Piece`](crate::sim::Piece).
    Exit(usize),
    Time(usize),
    Work(usize),
    Balance(usize),
    /// ∫ Pbar30⁴ dt up to a boundary (normalized power).
    Np(usize),
    /// Interval k's recovery power r ≥ max(0, CP − P) ([`Kink::Smooth`];
    /// with branches r is 0 or CP − P by the branch), in the smooth form
    /// of the Skiba step (see [`balance_step`]): W′ recovers at the rate of
    /// r and falls at the rate of P − CP + r. With r = max(0, CP − P) that is
    /// the model's step; any larger r only lowers the balance, so the
    /// constraint set in the powers is exactly the model's, without its kink.
    Recovery(usize),
}

/// A point of the NLP in physical units; index k is boundary k (0 = start).
#[derive(Debug, Clone)]
pub(crate) struct Point {
    pub(crate) powers_w: Vec<f64>,
    /// Speeds at boundaries 0..K−1.
    pub(crate) speeds_mps: Vec<f64>,
    /// Speeds after the bends that are variables ([`Var::Exit`]).
    pub(crate) exits_mps: Vec<f64>,
    /// Elapsed times at boundaries 0..=K.
    pub(crate) times_s: Vec<f64>,
    /// Work done by boundaries 0..=K (empty when not tracked).
    pub(crate) work_j: Vec<f64>,
    /// W′ balance at boundaries 0..=K (empty without CP/W′).
    pub(crate) balances_j: Vec<f64>,
    /// ∫ Pbar30⁴ dt up to boundaries 0..=K, W⁴·s (empty without an NP limit).
    pub(crate) np_integral_w4s: Vec<f64>,
    /// Each interval's recovery power, W (empty without CP/W′).
    pub(crate) recovery_w: Vec<f64>,
}

impl Point {
    /// Time-weighted mean power of the ride, W: Σ P_k·τ_k / t_K.
    pub(crate) fn mean_power_w(&self) -> f64 {
        let work_j: f64 = self.powers_w.iter().zip(self.times_s.windows(2)).map(|(p, t)| p * (t[1] - t[0])).sum();
        work_j / self.times_s[self.times_s.len() - 1]
    }
}

#[cfg(test)]
impl Point {
    /// The boundary times and work of intervals lasting `tau` s at `p` W (tests).
    pub(crate) fn of_trace(tau: &[f64], p: &[f64]) -> Self {
        let (mut times_s, mut work_j) = (vec![0.0], vec![0.0]);
        for (t, w) in tau.iter().zip(p) {
            times_s.push(times_s[times_s.len() - 1] + t);
            work_j.push(work_j[work_j.len() - 1] + t * w);
        }
        Point {
            powers_w: p.to_vec(),
            speeds_mps: vec![10.0; p.len()],
            exits_mps: Vec::new(),
            times_s,
            work_j,
            balances_j: Vec::new(),
            np_integral_w4s: Vec::new(),
            recovery_w: Vec::new(),
        }
    }

    /// This point with one power, time or work state moved by `d` (tests).
    pub(crate) fn nudged(&self, var: Var, d: f64) -> Self {
        let mut q = self.clone();
        match var {
            Var::Power(n) => q.powers_w[n] += d,
            Var::Time(n) => q.times_s[n] += d,
            Var::Work(n) => q.work_j[n] += d,
            other => unreachable!("{other:?} is not nudged in tests"),
        }
        q
    }
}

/// A kind of variable: one block of the vector.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Block {
    Power,
    Speed,
    Exit,
    Time,
    Work,
    Balance,
    Recovery,
    Np,
}

/// The blocks in the order they lie in the vector.
const BLOCKS: [Block; 8] = [Block::Power, Block::Speed, Block::Exit, Block::Time, Block::Work, Block::Balance, Block::Recovery, Block::Np];

/// Each block's first column and length (length 0: not in this NLP), and
/// the unit of the NP integral.
#[derive(Debug, Clone, Copy)]
pub(super) struct Layout {
    intervals: usize,
    blocks: [(usize, usize); 8],
    np_scale: f64,
}

impl Layout {
    /// The layout over `k` intervals and `exits` bend speeds with the
    /// optional blocks that are on: work states, W′ balances, recovery
    /// powers, and the NP integral with its limit (whose fourth power is its unit).
    pub(super) fn new(k: usize, exits: usize, work: bool, balance: bool, recovery: bool, np_limit_w: Option<f64>) -> Self {
        let lengths = [
            k,
            k - 1,
            exits,
            k,
            if work { k } else { 0 },
            if balance { k } else { 0 },
            if recovery { k } else { 0 },
            if np_limit_w.is_some() { k } else { 0 },
        ];
        let mut blocks = [(0, 0); 8];
        let mut at = 0;
        for (block, length) in blocks.iter_mut().zip(lengths) {
            *block = (at, length);
            at += length;
        }
        Self { intervals: k, blocks, np_scale: np_limit_w.map_or(1.0, |n| n.powi(4)) }
    }

    fn block(&self, block: Block) -> (usize, usize) {
        self.blocks[block as usize]
    }

    /// Whether this NLP has the variables of `block`.
    pub(super) fn has(&self, block: Block) -> bool {
        self.block(block).1 > 0
    }

    /// Number of variables.
    pub(super) fn dimension(&self) -> usize {
        let (start, length) = self.blocks[7];
        start + length
    }

    /// The NP integral's unit, W⁴·s (1 without an NP limit).
    pub(super) fn np_scale(&self) -> f64 {
        self.np_scale
    }

    /// Block `block` of `x` (empty when this NLP has none).
    pub(super) fn states<'x>(&self, x: &'x [f64], block: Block) -> &'x [f64] {
        let (start, length) = self.block(block);
        &x[start..start + length]
    }

    /// Column of a variable; `None` for the fixed start states (boundary 0)
    /// and for variables this NLP does not have.
    pub(super) fn col(&self, var: Var) -> Option<usize> {
        let (block, index) = match var {
            Var::Power(i) => (Block::Power, i),
            Var::Recovery(i) => (Block::Recovery, i),
            Var::Exit(j) => (Block::Exit, j),
            Var::Speed(0) | Var::Time(0) | Var::Work(0) | Var::Balance(0) | Var::Np(0) => return None,
            Var::Speed(n) => (Block::Speed, n - 1),
            Var::Time(n) => (Block::Time, n - 1),
            Var::Work(n) => (Block::Work, n - 1),
            Var::Balance(n) => (Block::Balance, n - 1),
            Var::Np(n) => (Block::Np, n - 1),
        };
        let (start, length) = self.block(block);
        (index < length).then_some(start + index)
    }

    /// Physical units of one scaled variable.
    pub(super) fn unit(&self, var: Var) -> f64 {
        match var {
            Var::Power(_) | Var::Recovery(_) => POWER_SCALE_W,
            Var::Speed(_) | Var::Exit(_) | Var::Time(_) => 1.0,
            Var::Work(_) => WORK_SCALE_J,
            Var::Balance(_) => BALANCE_SCALE_J,
            Var::Np(_) => self.np_scale,
        }
    }

    /// The variable in column `col`.
    pub(super) fn var_at(&self, col: usize) -> Option<Var> {
        let (b, &(start, _)) = self.blocks.iter().enumerate().rev().find(|(_, (start, length))| *length > 0 && col >= *start)?;
        let i = col - start;
        Some(match BLOCKS[b] {
            Block::Power => Var::Power(i),
            Block::Recovery => Var::Recovery(i),
            Block::Speed => Var::Speed(i + 1),
            Block::Exit => Var::Exit(i),
            Block::Time => Var::Time(i + 1),
            Block::Work => Var::Work(i + 1),
            Block::Balance => Var::Balance(i + 1),
            Block::Np => Var::Np(i + 1),
        })
        .filter(|_| col < self.dimension())
    }

    /// The variable vector of a point (its start states dropped).
    pub(super) fn pack(&self, point: &Point) -> Vec<f64> {
        let mut x: Vec<f64> = point.powers_w.iter().map(|p| p / POWER_SCALE_W).collect();
        x.extend_from_slice(&point.speeds_mps[1..]);
        x.extend_from_slice(&point.exits_mps);
        x.extend_from_slice(&point.times_s[1..]);
        if self.has(Block::Work) {
            x.extend(point.work_j[1..].iter().map(|w| w / WORK_SCALE_J));
        }
        if self.has(Block::Balance) {
            x.extend(point.balances_j[1..].iter().map(|b| b / BALANCE_SCALE_J));
        }
        if self.has(Block::Recovery) {
            x.extend(point.recovery_w.iter().map(|r| r / POWER_SCALE_W));
        }
        if self.has(Block::Np) {
            x.extend(point.np_integral_w4s[1..].iter().map(|q| q / self.np_scale));
        }
        x
    }

    /// Each column's place when the variables are interleaved by boundary
    /// (P_k, v_k, t_k, e_k, b_k, r_k, q_k, then the bend speeds of interval
    /// k, whose interval `exit_intervals` gives): the order that keeps the
    /// KKT matrix banded.
    pub(super) fn band_position(&self, exit_intervals: &[usize]) -> Vec<usize> {
        let k = self.intervals;
        let mut key = vec![0; self.dimension()];
        for n in 0..=k {
            let vars = [Var::Power(n), Var::Speed(n), Var::Time(n), Var::Work(n), Var::Balance(n), Var::Recovery(n), Var::Np(n)];
            for (slot, var) in [0, 1, 2, 3, 4, 5, 6].into_iter().zip(vars) {
                if let Some(c) = self.col(var) {
                    key[c] = 8 * n + slot;
                }
            }
        }
        for (j, &i) in exit_intervals.iter().enumerate() {
            if let Some(c) = self.col(Var::Exit(j)) {
                key[c] = 8 * i + 7;
            }
        }
        let mut order: Vec<usize> = (0..key.len()).collect();
        order.sort_by_key(|&v| key[v]);
        let mut position = vec![0; key.len()];
        for (place, &v) in order.iter().enumerate() {
            position[v] = place;
        }
        position
    }
}

/// `first`, then `scaled` times `unit`: a state at every boundary from its
/// fixed start and its variables.
pub(super) fn with_start(first: f64, scaled: &[f64], unit: f64) -> Vec<f64> {
    let mut v = vec![first];
    v.extend(scaled.iter().map(|s| s * unit));
    v
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every column has one variable, which maps back to it; start states
    /// and absent blocks have none.
    #[test]
    fn columns_and_variables_correspond() {
        for (work, balance, recovery, np) in
            [(false, false, false, None), (true, false, false, None), (true, true, true, Some(240.0)), (false, true, false, None)]
        {
            let l = Layout::new(5, 2, work, balance, recovery, np);
            let expected = 3 * 5 - 1 + 2 + 5 * [work, balance, recovery, np.is_some()].iter().filter(|&&on| on).count();
            assert_eq!(l.dimension(), expected);
            for c in 0..l.dimension() {
                let var = l.var_at(c).expect("a variable");
                assert_eq!(l.col(var), Some(c), "{var:?}");
            }
            assert_eq!(l.var_at(l.dimension()), None);
            assert_eq!(l.col(Var::Time(0)), None);
            assert_eq!(l.col(Var::Work(3)).is_some(), work);
            assert_eq!(l.col(Var::Recovery(3)).is_some(), recovery);
            let mut places = l.band_position(&[1, 3]);
            places.sort_unstable();
            assert_eq!(places, (0..l.dimension()).collect::<Vec<_>>());
        }
    }
}
