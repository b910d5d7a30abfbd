//! Average velocity and oscillation of one steady cycle (MODEL §5).

use crate::rom::Trajectory;

/// Figures of one drive cycle.
#[derive(Clone, Debug, PartialEq)]
pub struct CycleMetrics {
    /// `v̄ = (y(t₀+T) − y(t₀))/T`, m/s.
    pub mean_velocity: f64,
    /// Peak-to-peak body velocity, m/s (exact extremes).
    pub p2p_velocity: f64,
    /// Peak-to-peak of the detrended position `y(t) − v̄ (t − t₀)`, m
    /// (extremes at the exact instants where `v = v̄`).
    pub p2p_position: f64,
    /// Fraction of the cycle during which any contact sticks.
    pub stick_fraction: f64,
    /// Fraction of the cycle during which each contact sticks.
    pub contact_stick_fraction: Vec<f64>,
}

/// Metrics of the cycle `[t0, t0 + period]` of `tr`.
pub fn cycle_metrics(tr: &Trajectory, t0: f64, period: f64) -> CycleMetrics {
    let t1 = t0 + period;
    let mean_velocity = (tr.state(t1).y - tr.state(t0).y) / period;
    let (v_lo, v_hi) = tr.velocity_range(t0, t1);
    let detrended = |t: f64| tr.state(t).y - mean_velocity * (t - t0);
    let mut candidates = tr.velocity_crossings(mean_velocity, t0, t1);
    candidates.extend([t0, t1]);
    let (y_lo, y_hi) = candidates
        .iter()
        .map(|&t| detrended(t))
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), y| {
            (lo.min(y), hi.max(y))
        });
    let n = tr.system.contacts.len();
    let mut contact_stick = vec![0.0; n];
    let mut any = 0.0;
    for (s0, s1, seg) in tr.segments_in(t0, t1) {
        let mut stuck = false;
        for (i, s) in seg.states.iter().enumerate() {
            if s.is_stick() {
                contact_stick[i] += s1 - s0;
                stuck = true;
            }
        }
        if stuck {
            any += s1 - s0;
        }
    }
    CycleMetrics {
        mean_velocity,
        p2p_velocity: v_hi - v_lo,
        p2p_position: y_hi - y_lo,
        stick_fraction: any / period,
        contact_stick_fraction: contact_stick.iter().map(|d| d / period).collect(),
    }
}
