//! Sticking sets over one steady cycle (MODEL §5). The potential set of a
//! contact is where static friction could hold the body on that tip, i.e.
//! where the holding force `|M u̇(t) − F_ext|` is below `μ_s N` (for model A
//! this is `|ÿ_p| < μ_s g`; for model B it ignores the other contact's
//! kinetic force, and takes the loads at zero net friction when they follow
//! the stage's geometry). The actual set `S*` is where the body really
//! sticks.

use crate::poly::intervals_below;
use crate::rom::Trajectory;
use serde::Serialize;

/// Potential and actual sticking intervals of each contact, as
/// `(start, end)` in seconds from the cycle start.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct StickingSets {
    /// Potential sticking set `S` of each contact.
    pub potential: Vec<Vec<(f64, f64)>>,
    /// Actual sticking set `S*` of each contact.
    pub actual: Vec<Vec<(f64, f64)>>,
    /// Measure of `S` over the period, per contact.
    pub potential_fraction: Vec<f64>,
    /// Measure of `S*` over the period, per contact.
    pub actual_fraction: Vec<f64>,
}

/// Sticking sets of the cycle `[t0, t0 + period]`.
pub fn sticking_sets(tr: &Trajectory, t0: f64, period: f64) -> StickingSets {
    let sys = &tr.system;
    let potential: Vec<Vec<(f64, f64)>> = sys
        .contacts
        .iter()
        .map(|c| {
            let mut out: Vec<(f64, f64)> = Vec::new();
            let mut t = t0;
            while t < t0 + period {
                let piece = c.tip.piece(t + 1e-12 * period);
                let end = piece.end.min(t0 + period);
                let hold = piece
                    .position
                    .derivative()
                    .derivative()
                    .scaled(sys.mass)
                    .add_linear(-sys.external_force, 0.0);
                for (a, b) in
                    intervals_below(&hold, c.static_limit(), t - piece.start, end - piece.start)
                {
                    push_merged(&mut out, piece.start + a - t0, piece.start + b - t0);
                }
                t = end;
            }
            out
        })
        .collect();
    let mut actual = vec![Vec::new(); sys.contacts.len()];
    for (s0, s1, seg) in tr.segments_in(t0, t0 + period) {
        for (i, s) in seg.states.iter().enumerate() {
            if s.is_stick() {
                push_merged(&mut actual[i], s0 - t0, s1 - t0);
            }
        }
    }
    let measure = |sets: &Vec<Vec<(f64, f64)>>| -> Vec<f64> {
        sets.iter()
            .map(|s| s.iter().map(|(a, b)| b - a).sum::<f64>() / period)
            .collect()
    };
    StickingSets {
        potential_fraction: measure(&potential),
        actual_fraction: measure(&actual),
        potential,
        actual,
    }
}

/// Append `[a, b]`, joining it to the last interval when they touch.
fn push_merged(out: &mut Vec<(f64, f64)>, a: f64, b: f64) {
    match out.last_mut() {
        Some(last) if (a - last.1).abs() <= 1e-12 * (1.0 + b.abs()) => last.1 = b,
        _ => out.push((a, b)),
    }
}
