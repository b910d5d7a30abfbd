//! True motion → the scene's instrument chain: what a lab's sensors would
//! have made of a run (MODEL §7). Steady runs are periodic, so the record
//! (and the warm-up before it) is the steady cycle repeated, the position
//! advancing by `v̄ T` per period; a release (the ramp) is filmed from the
//! release on.

use crate::analysis::SteadyState;
use crate::instrument::{Measured, MeasuredSeries};
use crate::plan::Plan;

/// A measured run: the summary and the series beside the true position.
#[derive(Clone, Debug, PartialEq)]
pub struct MeasuredRun {
    /// The summary's `measured` object.
    pub summary: Measured,
    /// The series on the instrument's samples.
    pub series: MeasuredSeries,
}

/// Position along one steady period repeated forever: `cycle(s)` on
/// `[0, T]`, advancing by `mean_velocity · T` per period, m.
pub fn periodic_position(
    cycle: impl Fn(f64) -> f64,
    period: f64,
    mean_velocity: f64,
) -> impl Fn(f64) -> f64 {
    move |t: f64| {
        let k = (t / period).floor();
        cycle(t - k * period) + k * mean_velocity * period
    }
}

/// Measure a periodic steady motion `position` (m, defined for every t)
/// through the scene's instrument, if it has one. The record starts after
/// the warm-up, at a whole number of periods.
pub fn measure_periodic(plan: &Plan, position: &dyn Fn(f64) -> f64) -> Option<MeasuredRun> {
    let instrument = plan.instrument.as_ref()?;
    let period = plan.period();
    let (warm, _) = instrument.span(period);
    let start = (warm / period).ceil() * period;
    let (summary, series) = instrument.measure(position, start, period);
    Some(MeasuredRun { summary, series })
}

/// The reduced-order steady cycle of a run from rest seen through the
/// plan's instrument.
pub fn measure_rom(plan: &Plan, steady: &SteadyState, mean_velocity: f64) -> Option<MeasuredRun> {
    let tr = &steady.trajectory;
    let t0 = steady.cycle_start;
    let y0 = tr.state(t0).y;
    // The orbit repeated (one cycle when converged).
    let orbit = steady.period * steady.orbit.cycles as f64;
    let position = periodic_position(|s| tr.state(t0 + s).y - y0, orbit, mean_velocity);
    measure_periodic(plan, &position)
}

/// A uniformly sampled run (`y[k]` at `k dt`; its last cycle `[start,
/// start + n]` in samples) seen through the instrument: the run's own last
/// `warm-up + record` periods when it is that long (a 3-D run keeps what
/// is not periodic, and a looped input its loop), else its last cycle
/// repeated.
pub fn measure_samples(
    plan: &Plan,
    y: &[f64],
    dt: f64,
    start: usize,
    n: usize,
) -> Option<MeasuredRun> {
    let instrument = plan.instrument.as_ref()?;
    let period = n as f64 * dt;
    let (warm, record) = instrument.span(period);
    let end = (y.len() - 1) as f64 * dt;
    if instrument.video.is_none() && warm + record <= end + 1e-9 * period {
        let at = |t: f64| {
            let x = (t / dt).clamp(0.0, (y.len() - 1) as f64);
            let k = (x.floor() as usize).min(y.len() - 2);
            let w = x - k as f64;
            y[k] * (1.0 - w) + y[k + 1] * w
        };
        let (summary, series) = instrument.measure(&at, end - record, period);
        return Some(MeasuredRun { summary, series });
    }
    let mean = (y[start + n] - y[start]) / period;
    let cycle = |s: f64| {
        let x = (s / dt).clamp(0.0, n as f64);
        let k = (x.floor() as usize).min(n - 1);
        let w = x - k as f64;
        y[start + k] * (1.0 - w) + y[start + k + 1] * w - y[start]
    };
    let position = periodic_position(cycle, period, mean);
    measure_periodic(plan, &position)
}
