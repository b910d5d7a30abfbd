//! The MODEL §5 quantities for a uniformly sampled run (the 3-D engine):
//! the last drive cycle is the steady one, and the run from rest shows an
//! *observed* per-cycle decay of the distance to it. (That decay is not the
//! map's γ: the engine's own Poincaré maps are `crate::engine::poincare`.)

use super::metrics::CycleMetrics;

/// Velocity samples `v[k]` at `t = k dt`, positions `y[k]`, and per step
/// the share of its time each contact stuck.
pub struct Series<'a> {
    /// Step, s.
    pub dt: f64,
    /// Drive period, s.
    pub period: f64,
    /// Position along y, m.
    pub y: &'a [f64],
    /// Velocity along y, m/s.
    pub v: &'a [f64],
    /// Per step from sample k to k + 1, `contacts + 1` values: the share
    /// of the step in which any contact stuck, then each contact's.
    pub stick: &'a [f64],
    /// Per step from sample k to k + 1: the lowest and highest velocity
    /// along y inside it (the ends of the pieces an event-located step was
    /// cut into), m/s; empty = the samples `v` are all there is.
    pub v_range: &'a [[f64; 2]],
    /// Number of contacts.
    pub contacts: usize,
}

/// Observed settling and contraction of a run from rest.
#[derive(Clone, Debug, PartialEq)]
pub struct ObservedSettling {
    /// κ: first cycle (1-based) within `threshold` of cycle 1's distance.
    pub cycles: Option<usize>,
    /// Median of the per-cycle ratios `d_{k+1}/d_k` before κ (observed γ).
    pub rate: f64,
    /// Largest of those ratios (observed γ*).
    pub worst_rate: f64,
    /// Sup-norm distance of each cycle from the last one, m/s.
    pub distances: Vec<f64>,
    /// Whether the run ended in a steady cycle: the last two cycles differ
    /// by at most `threshold` of the first cycle's distance from the last
    /// (with fewer than three cycles there is nothing to compare: false).
    pub steady: bool,
}

impl Series<'_> {
    /// Samples per drive period.
    pub fn steps_per_cycle(&self) -> usize {
        (self.period / self.dt).round() as usize
    }

    fn cycles(&self) -> usize {
        (self.v.len() - 1) / self.steps_per_cycle()
    }

    /// Metrics of the last full cycle.
    pub fn last_cycle(&self) -> CycleMetrics {
        let n = self.steps_per_cycle();
        let end = self.cycles() * n;
        let start = end - n;
        let mean = (self.y[end] - self.y[start]) / self.period;
        let window = start..=end;
        let inside = self.v_range.get(start..end).unwrap_or(&[]);
        let (lo, hi) = self.v[window.clone()]
            .iter()
            .map(|&x| [x, x])
            .chain(inside.iter().copied())
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), [l, h]| {
                (a.min(l), b.max(h))
            });
        let detrended = window
            .clone()
            .map(|k| self.y[k] - mean * (k - start) as f64 * self.dt);
        let (ylo, yhi) = detrended.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| {
            (a.min(x), b.max(x))
        });
        let stride = self.contacts + 1;
        let shares = &self.stick[start * stride..end * stride];
        let mean_of = |j: usize| shares.iter().skip(j).step_by(stride).sum::<f64>() / n as f64;
        let any = mean_of(0);
        let per = (1..stride).map(mean_of).collect();
        CycleMetrics {
            mean_velocity: mean,
            p2p_velocity: hi - lo,
            p2p_position: yhi - ylo,
            stick_fraction: any,
            contact_stick_fraction: per,
        }
    }

    /// Velocity at the start of the last cycle (the fixed point of the
    /// period map at τ = 0), m/s.
    pub fn fixed_point(&self) -> f64 {
        let n = self.steps_per_cycle();
        self.v[(self.cycles() - 1) * n]
    }

    /// Settling toward the last cycle, with the observed decay rates.
    pub fn settling(&self, threshold: f64) -> ObservedSettling {
        let n = self.steps_per_cycle();
        let cycles = self.cycles();
        let last = (cycles - 1) * n;
        let distances: Vec<f64> = (0..cycles)
            .map(|c| {
                (0..=n)
                    .map(|k| (self.v[c * n + k] - self.v[last + k]).abs())
                    .fold(0.0, f64::max)
            })
            .collect();
        let kappa = distances
            .iter()
            .position(|&d| d <= threshold * distances[0])
            .map(|k| k + 1);
        let upto = kappa.unwrap_or(cycles).max(2);
        let mut ratios: Vec<f64> = distances[..upto]
            .windows(2)
            .filter(|w| w[0] > 0.0)
            .map(|w| w[1] / w[0])
            .collect();
        ratios.sort_by(f64::total_cmp);
        let rate = ratios.get(ratios.len() / 2).copied().unwrap_or(0.0);
        let worst_rate = ratios.last().copied().unwrap_or(0.0);
        let steady = cycles >= 3 && distances[cycles - 2] <= threshold * distances[0];
        ObservedSettling {
            cycles: kappa,
            rate,
            worst_rate,
            distances,
            steady,
        }
    }
}
