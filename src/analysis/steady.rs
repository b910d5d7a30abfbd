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
///
/// A device whose input loops over several drive periods
/// ([`Device::loop_periods`]) repeats only once per loop: its "cycle" is
/// the loop (and `samples` are per drive period).
pub fn from_rest(
    device: &Device,
    max_cycles: usize,
    tolerance: f64,
    samples: usize,
) -> Result<SteadyState, IntegrationError> {
    let loops = device.loop_periods();
    let period = device.period() * loops as f64;
    let samples = samples * loops;
    let max_cycles = (max_cycles / loops).max(3);
    let trajectory = run_until_steady(
        device,
        max_cycles,
        period,
        |tr, k| {
            cycle_distance(
                tr,
                (k - 2) as f64 * period,
                (k - 1) as f64 * period,
                period,
                samples,
            )
        },
        tolerance,
    )?;
    let (lo, hi) = device.system().tip_velocity_range();
    let scale = (hi - lo).max(f64::MIN_POSITIVE);
    let mut steady = (max_cycles, false);
    let available = ((trajectory.t_end() / period).round() as usize).min(max_cycles);
    for k in 2..=available {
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

/// Run from rest for at most `max_cycles` cycles of `period`. A device with
/// voltage-driven tips is run in chunks and stops one chunk after the first
/// cycle within `tolerance` of its predecessor (`distance(tr, k)` compares
/// cycles k − 1 and k): the legs need ~140 of the 400 cycles a tripod scene
/// allows. Prescribed tips (exact, cheap) run the whole span in one piece.
fn run_until_steady(
    device: &Device,
    max_cycles: usize,
    period: f64,
    distance: impl Fn(&crate::rom::Trajectory, usize) -> f64,
    tolerance: f64,
) -> Result<crate::rom::Trajectory, IntegrationError> {
    let end = max_cycles as f64 * period;
    if matches!(device, Device::Prescribed(_)) {
        return device.simulate(0.0, end, 0.0, None);
    }
    let (lo, hi) = device.system().tip_velocity_range();
    let scale = (hi - lo).max(f64::MIN_POSITIVE);
    const CHUNK: usize = 8;
    let mut tr = device.simulate(0.0, (CHUNK.min(max_cycles)) as f64 * period, 0.0, None)?;
    let mut done = CHUNK.min(max_cycles);
    let mut checked = 2;
    // Two cycles past the steady one are kept (the shifted Poincaré maps
    // read the tip state over two periods from the steady cycle's start).
    let mut found: Option<usize> = None;
    loop {
        while found.is_none() && checked <= done {
            if distance(&tr, checked) <= tolerance * scale {
                found = Some(checked);
            }
            checked += 1;
        }
        if done >= max_cycles || found.is_some_and(|k| done >= k + 2) {
            return Ok(tr);
        }
        let next = (done + CHUNK).min(max_cycles);
        let t0 = done as f64 * period;
        let v0 = tr.state(t0).v;
        let more = device.simulate(t0, next as f64 * period, v0, Some(&tr))?;
        tr.append(more);
        done = next;
    }
}
