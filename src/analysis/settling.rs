//! Settling from rest (MODEL §5): κ is the first drive cycle (cycle 1 being
//! the first) whose sup-norm distance from the steady cycle is at most a
//! threshold fraction (2 %) of the first cycle's distance; the estimate
//! `κ_est` is the smallest integer with `(γ*)^κ ≤ threshold`.

use super::steady::{cycle_distance, SteadyState};

/// Settling figures.
#[derive(Clone, Debug, PartialEq)]
pub struct Settling {
    /// κ, cycles; `None` if the run never came within the threshold.
    pub cycles: Option<usize>,
    /// Sup-norm distance of each cycle from the steady cycle, m/s.
    pub distances: Vec<f64>,
}

/// Count the cycles of the run from rest until it is within `threshold`
/// (relative to cycle 1's distance) of the steady cycle.
pub fn settling(steady: &SteadyState, threshold: f64, samples: usize) -> Settling {
    let period = steady.period;
    let n = (steady.trajectory.t_end() / period).round() as usize;
    let distances: Vec<f64> = (0..n)
        .map(|k| {
            cycle_distance(
                &steady.trajectory,
                k as f64 * period,
                steady.cycle_start,
                period,
                samples,
            )
        })
        .collect();
    let first = distances[0];
    let cycles = distances
        .iter()
        .position(|&d| d <= threshold * first)
        .map(|k| k + 1);
    Settling { cycles, distances }
}

/// `κ_est`: the smallest integer `κ ≥ 1` with `γ^κ ≤ threshold`; `None`
/// when `γ ≥ 1` (no guaranteed convergence).
pub fn settling_estimate(gamma: f64, threshold: f64) -> Option<usize> {
    if gamma >= 1.0 || gamma.is_nan() {
        None
    } else if gamma <= threshold {
        Some(1)
    } else {
        Some((threshold.ln() / gamma.ln()).ceil() as usize)
    }
}
