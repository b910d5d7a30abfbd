//! Steady-state detection: run from rest and find the first drive cycle that
//! repeats the previous one to a tolerance.

use crate::rom::{Device, IntegrationError, Trajectory};

/// A run from rest and where its periodic steady state begins.
#[derive(Clone, Debug)]
pub struct SteadyState {
    /// The run from rest, `t ∈ [0, cycles · T]`.
    pub trajectory: Trajectory,
    /// Start time of the steady cycle, s (a multiple of the period).
    pub cycle_start: f64,
    /// Drive period, s.
    pub period: f64,
    /// Whether two consecutive cycles agreed within the tolerance.
    pub converged: bool,
    /// Index (1-based) of the steady cycle.
    pub cycle_index: usize,
}

impl SteadyState {
    /// Body velocity at time `s` into the steady cycle.
    pub fn velocity(&self, s: f64) -> f64 {
        self.trajectory.state(self.cycle_start + s).v
    }
}

/// Sup-norm distance between the body velocity on two cycles starting at
/// `a` and `b`, sampled at `samples` points plus the start.
pub fn cycle_distance(tr: &Trajectory, a: f64, b: f64, period: f64, samples: usize) -> f64 {
    (0..=samples)
        .map(|k| {
            let s = period * k as f64 / samples as f64;
            (tr.state(a + s).v - tr.state(b + s).v).abs()
        })
        .fold(0.0, f64::max)
}

/// Run `device` from rest for `max_cycles` periods and locate the first cycle
/// whose velocity differs from the previous cycle's by at most
/// `tolerance × (peak tip speed)` anywhere (sampled at `samples` points).
pub fn from_rest(
    device: &Device,
    max_cycles: usize,
    tolerance: f64,
    samples: usize,
) -> Result<SteadyState, IntegrationError> {
    let period = device.period();
    let trajectory = device.simulate(0.0, max_cycles as f64 * period, 0.0, None)?;
    let (lo, hi) = device.system().tip_velocity_range();
    let scale = (hi - lo).max(f64::MIN_POSITIVE);
    let mut steady = (max_cycles, false);
    for k in 2..=max_cycles {
        let d = cycle_distance(
            &trajectory,
            (k - 2) as f64 * period,
            (k - 1) as f64 * period,
            period,
            samples,
        );
        if d <= tolerance * scale {
            steady = (k, true);
            break;
        }
    }
    Ok(SteadyState {
        cycle_start: (steady.0 - 1) as f64 * period,
        period,
        converged: steady.1,
        cycle_index: steady.0,
        trajectory,
    })
}
