//! Position scanning (MODEL §5): a triangular scan made by reversing the
//! drive (y_p ↔ −y_p) each time the position reaches ±y_trans, with the
//! overscan past each turning point and the cycles the velocity takes to
//! settle into the reversed steady cycle.

use super::steady::SteadyState;
use crate::rom::{Device, IntegrationError};
use serde::Serialize;

/// One leg of a scan: from a reversal to the next.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct ScanLeg {
    /// Time of the reversal that starts the leg, s.
    pub start: f64,
    /// Position at that time, m (the turning point ∓y_trans; 0 for the first leg).
    pub start_position: f64,
    /// +1 (toward +y_trans) or −1.
    pub direction: f64,
    /// How far the position went past the turning point before turning
    /// back, m (0 for the first leg, which starts at rest).
    pub overscan: f64,
    /// `overscan / (2 y_trans)`: the fraction of the scan range.
    pub overscan_fraction: f64,
    /// Drive cycles after the reversal until the velocity is within
    /// `threshold` of its first-cycle distance from the reversed steady
    /// cycle (MODEL §5's κ, from the reversal instead of from rest).
    pub settle_cycles: Option<usize>,
}

/// A finished scan: the legs and the sampled motion.
#[derive(Clone, Debug)]
pub struct Scan {
    /// Turning positions ±y_trans, m.
    pub y_trans: f64,
    /// The legs.
    pub legs: Vec<ScanLeg>,
    /// Samples `(t, y, v, direction)`.
    pub samples: Vec<[f64; 4]>,
}

/// Why a scan did not finish.
#[derive(Debug, thiserror::Error)]
pub enum ScanError {
    /// The integrator failed.
    #[error(transparent)]
    Integration(#[from] IntegrationError),
    /// The device never reached a turning point.
    #[error("the position did not reach {target:e} m within {cycles} drive cycles of the reversal at t = {start} s (v̄ too small or the wrong sign for the scan)")]
    NoTurn {
        /// The turning point it was heading for.
        target: f64,
        /// Cycles tried.
        cycles: usize,
        /// Start of the leg.
        start: f64,
    },
}

/// Run a scan of `legs` legs with `forward` (the scene's drive) and
/// `backward` (the same device with the drive reversed), whose steady
/// cycles are `steady` (forward, backward); settling counts use
/// `threshold` (MODEL §5: 0.02). `samples_per_cycle` sets the output.
pub fn scan(
    devices: [&Device; 2],
    steady: [&SteadyState; 2],
    y_trans: f64,
    legs: usize,
    threshold: f64,
    samples_per_cycle: usize,
) -> Result<Scan, ScanError> {
    let period = devices[0].period();
    let max_cycles = 10_000;
    let (mut t, mut y, mut v) = (0.0, 0.0, 0.0);
    let mut out = Scan {
        y_trans,
        legs: Vec::new(),
        samples: Vec::new(),
    };
    // Voltage-driven tips carry their state across cycles and reversals:
    // each cycle starts from where the last one left the tips.
    let mut last: Option<crate::rom::Trajectory> = None;
    for leg in 0..legs {
        let k = leg % 2; // 0: forward toward +y_trans, 1: backward
        let direction = if k == 0 { 1.0 } else { -1.0 };
        let target = direction * y_trans;
        let (start, start_position) = (t, y);
        let (mut peak, mut distances) = (0.0f64, Vec::new());
        let mut turned = false;
        for _ in 0..max_cycles {
            let tr = devices[k].simulate(t, t + period, v, last.as_ref())?;
            let y0 = y - tr.state(t).y;
            let at = |s: f64| y0 + tr.state(s).y;
            // Distance of this cycle from the leg's steady cycle.
            let d = (0..=samples_per_cycle)
                .map(|i| {
                    let s = t + period * i as f64 / samples_per_cycle as f64;
                    (tr.state(s).v - steady_velocity(steady[k], s)).abs()
                })
                .fold(0.0, f64::max);
            distances.push(d);
            let grid: Vec<f64> = (0..=samples_per_cycle)
                .map(|i| t + period * i as f64 / samples_per_cycle as f64)
                .collect();
            let crossing = grid
                .windows(2)
                .find(|w| direction * (at(w[1]) - target) >= 0.0);
            let end = match crossing {
                Some(w) => bisect(|s| direction * (at(s) - target), w[0], w[1]),
                None => t + period,
            };
            for &s in grid.iter().filter(|&&s| s < end) {
                let yy = at(s);
                if leg > 0 {
                    // Past the turning point −direction·y_trans that began the leg.
                    peak = peak.max(-direction * yy - y_trans);
                }
                out.samples.push([s, yy, tr.state(s).v, direction]);
            }
            y = at(end);
            v = tr.state(end).v;
            t = end;
            last = Some(tr);
            if crossing.is_some() {
                turned = true;
                break;
            }
        }
        if !turned {
            return Err(ScanError::NoTurn {
                target,
                cycles: max_cycles,
                start,
            });
        }
        let first = distances.first().copied().unwrap_or(0.0);
        let settle_cycles = distances.iter().position(|&d| d <= threshold * first);
        out.legs.push(ScanLeg {
            start,
            start_position,
            direction,
            overscan: peak,
            overscan_fraction: peak / (2.0 * y_trans),
            settle_cycles,
        });
    }
    Ok(out)
}

/// The steady-cycle velocity at absolute time `t` (the steady cycle starts
/// at a multiple of the period).
fn steady_velocity(s: &SteadyState, t: f64) -> f64 {
    s.velocity(t.rem_euclid(s.period))
}

/// Root of `f` in `[a, b]` with `f(a) < 0 ≤ f(b)`, to 1e-15 s.
fn bisect(f: impl Fn(f64) -> f64, mut a: f64, mut b: f64) -> f64 {
    for _ in 0..80 {
        let m = 0.5 * (a + b);
        if f(m) >= 0.0 {
            b = m;
        } else {
            a = m;
        }
        if b - a < 1e-15 {
            break;
        }
    }
    b
}
