//! Velocity control by the drive amplitude: the source's proposal
//! (Wilcox & Devasia 2015, "Stability and velocity control for a
//! piezoelectric stepper"; Wilcox 2015, ch. 6 future work).
//!
//! The open-loop steady mean velocity is a function of the amplitude,
//! `v̄ = V(u)`, computed on the nominal plant (what the controller's
//! designer knows) at a few amplitudes: [`AmplitudeMap`]. Its inverse is
//! the feedforward, `u_ff = V⁻¹(v*)`. On top of it a PI acts on the
//! per-cycle measured velocity `v_k = (y_k − y_{k−1})/T`:
//!
//! ```text
//! e_k = v* − v_k,   I_k = I_{k−1} + k_i e_k / V'(u_ff),
//! u_k = u_ff + k_p e_k / V'(u_ff) + I_k        (clamped to ±u_max)
//! ```
//!
//! The gains are divided by the map's slope `V'(u_ff)`, so `k_i` and
//! `k_p` are dimensionless loop gains per cycle. On a plant that reached
//! its steady velocity within one cycle (`v_k = V(u_{k−1})`) the error
//! would obey `e_{k+1} = (1 − k_i) e_k` with `k_p = 0`: stable for
//! `0 < k_i < 2`, losing stability at `k_i = 2` by a period doubling (the
//! multiplier passes −1). The real plant carries its transients over
//! several cycles (the tripod's legs ring down by ~0.89 per cycle), and
//! [`super::step_map`] finds its actual multipliers and critical gain.
//!
//! Anti-windup: the integrator does not move on a cycle whose command
//! saturates.

use super::{Command, Controller, Reading};

/// The open-loop v̄(u) map of the nominal plant, on a grid of amplitudes.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct AmplitudeMap {
    /// Amplitude scales, ascending.
    pub amplitude: Vec<f64>,
    /// Steady mean velocity at each, m/s.
    pub velocity: Vec<f64>,
}

impl AmplitudeMap {
    /// The map from `(u, v̄)` points (any order).
    pub fn new(mut points: Vec<(f64, f64)>) -> Self {
        points.sort_by(|a, b| a.0.total_cmp(&b.0));
        let (amplitude, velocity) = points.into_iter().unzip();
        AmplitudeMap {
            amplitude,
            velocity,
        }
    }

    /// The branch the inverse uses: the longest run of grid points on
    /// which v̄ strictly increases with u (below the stepping threshold a
    /// stepper's v̄ is flat or erratic), as an index range.
    pub fn branch(&self) -> std::ops::Range<usize> {
        let n = self.velocity.len();
        let (mut best, mut start) = (0..n.min(1), 0);
        for k in 1..=n {
            if k == n || self.velocity[k] <= self.velocity[k - 1] {
                if k - start > best.len() {
                    best = start..k;
                }
                start = k;
            }
        }
        best
    }

    /// The velocity range the inverse covers, m/s.
    pub fn range(&self) -> (f64, f64) {
        let b = self.branch();
        (self.velocity[b.start], self.velocity[b.end - 1])
    }

    /// The inverse at `v` m/s, beyond the branch's ends extrapolated along
    /// its end segments: the amplitude a stepping loop asks for when the
    /// plant is slower or faster than the map (callers clamp it).
    pub fn inverse_extrapolated(&self, v: f64) -> Option<f64> {
        if let Some((u, _)) = self.inverse(v) {
            return Some(u);
        }
        let b = self.branch();
        if b.len() < 2 {
            return None;
        }
        let (u, w) = (&self.amplitude[b.clone()], &self.velocity[b]);
        let n = u.len();
        let (k0, k1) = if v < w[0] { (0, 1) } else { (n - 2, n - 1) };
        let slope = (w[k1] - w[k0]) / (u[k1] - u[k0]);
        Some(u[k0] + (v - w[k0]) / slope)
    }

    /// v̄ at amplitude `u` by linear interpolation on the grid (constant
    /// beyond its ends).
    pub fn velocity_at(&self, u: f64) -> f64 {
        let (a, w) = (&self.amplitude, &self.velocity);
        let n = a.len();
        if u <= a[0] || n == 1 {
            return w[0];
        }
        if u >= a[n - 1] {
            return w[n - 1];
        }
        let k = a.partition_point(|&x| x <= u).clamp(1, n - 1);
        w[k - 1] + (w[k] - w[k - 1]) * (u - a[k - 1]) / (a[k] - a[k - 1])
    }

    /// The inverse at `v` m/s, by linear interpolation on [`Self::branch`]:
    /// `(u, dv̄/du)`; `None` outside its range.
    pub fn inverse(&self, v: f64) -> Option<(f64, f64)> {
        let b = self.branch();
        if b.len() < 2 {
            return None;
        }
        let (u, w) = (&self.amplitude[b.clone()], &self.velocity[b]);
        if !(w[0]..=w[w.len() - 1]).contains(&v) {
            return None;
        }
        let k = w.partition_point(|&x| x <= v).clamp(1, w.len() - 1);
        let slope = (w[k] - w[k - 1]) / (u[k] - u[k - 1]);
        Some((u[k - 1] + (v - w[k - 1]) / slope, slope))
    }
}

/// Gains and limits of [`VelocityPi`].
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct VelocityGains {
    /// Proportional loop gain per cycle (dimensionless).
    pub kp: f64,
    /// Integral loop gain per cycle (dimensionless).
    pub ki: f64,
    /// Largest |amplitude scale| commanded.
    pub limit: f64,
}

/// Feedforward from the inverse map plus PI on the measured velocity.
#[derive(Clone, Debug, PartialEq)]
pub struct VelocityPi {
    target: f64,
    period: f64,
    gains: VelocityGains,
    feedforward: f64,
    slope: f64,
    integral: f64,
    last: Option<f64>,
}

impl VelocityPi {
    /// Hold `target` m/s with drive period `period` s, feedforward
    /// `feedforward` (amplitude scale) and map slope `slope` (m/s per unit
    /// amplitude) there.
    pub fn new(
        target: f64,
        period: f64,
        feedforward: f64,
        slope: f64,
        gains: VelocityGains,
    ) -> Self {
        VelocityPi {
            target,
            period,
            gains,
            feedforward,
            slope,
            integral: 0.0,
            last: None,
        }
    }

    /// The same law with other gains (the step map's gain scan).
    pub fn with_gains(&self, gains: VelocityGains) -> Self {
        VelocityPi {
            gains,
            ..self.clone()
        }
    }

    /// The gains.
    pub fn gains(&self) -> VelocityGains {
        self.gains
    }

    /// The feedforward amplitude scale.
    pub fn feedforward(&self) -> f64 {
        self.feedforward
    }
}

impl Controller for VelocityPi {
    fn update(&mut self, r: &Reading) -> Command {
        let error = match self.last {
            Some(last) => self.target - (r.position - last) / self.period,
            None => 0.0,
        };
        self.last = Some(r.position);
        let integral = self.integral + self.gains.ki * error / self.slope;
        let u = self.feedforward + self.gains.kp * error / self.slope + integral;
        let limited = u.clamp(-self.gains.limit, self.gains.limit);
        if limited == u {
            self.integral = integral;
        }
        Command::step(limited, 0.0)
    }

    fn state(&self) -> Vec<f64> {
        vec![self.integral, self.last.unwrap_or(f64::NAN)]
    }

    fn set_state(&mut self, state: &[f64]) {
        self.integral = state[0];
        self.last = (!state[1].is_nan()).then_some(state[1]);
    }

    fn state_scale(&self) -> Option<Vec<f64>> {
        // The integral in amplitude units; the stored reading as a position
        // (the distance one cycle covers at the target).
        Some(vec![0.01, (self.target * self.period).abs().max(1e-9)])
    }

    fn shift(&mut self, dy: f64) {
        if let Some(l) = &mut self.last {
            *l += dy;
        }
    }

    fn translation_invariant(&self) -> bool {
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn inverse_interpolates_on_the_increasing_branch() {
        // A flat start (below threshold), then v̄ = 2u − 1 exactly.
        let map = AmplitudeMap::new(vec![
            (0.2, 0.0),
            (0.3, 0.0),
            (0.5, 0.0),
            (1.0, 1.0),
            (1.5, 2.0),
        ]);
        assert_eq!(map.branch(), 2..5);
        let (u, s) = map.inverse(1.5).unwrap();
        assert!((u - 1.25).abs() < 1e-15 && (s - 2.0).abs() < 1e-15);
        assert!(map.inverse(2.5).is_none());
    }

    /// On a static plant `v_k = s (u_{k−1} − u*) + v*`, the integral law
    /// removes the fraction k_i of the error per cycle (module docs).
    #[test]
    fn integral_law_on_a_static_plant_contracts_by_one_minus_ki() {
        let (s, period, target) = (0.04, 0.01, 0.015);
        let gains = VelocityGains {
            kp: 0.0,
            ki: 0.6,
            limit: 10.0,
        };
        // Feedforward off by 0.1 in amplitude: u* = ff + 0.1.
        let ff = 0.8;
        let mut c = VelocityPi::new(target, period, ff, s, gains);
        let mut y = 0.0;
        let mut errors = Vec::new();
        for k in 0..12 {
            let cmd = c.update(&Reading {
                time: k as f64 * period,
                position: y,
                cycle: k,
            });
            // The cycle just played moved at the static plant's velocity.
            let v = s * (cmd.amplitude - (ff + 0.1)) + target;
            errors.push(target - v);
            y += v * period;
        }
        for k in 0..11 {
            let ratio = errors[k + 1] / errors[k];
            assert!((ratio - 0.4).abs() < 1e-9, "cycle {k}: ratio {ratio}");
        }
    }
}
