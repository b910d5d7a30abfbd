//! A body released at rest on a tilted track, undriven (the friction ramp of
//! MODEL §7A): the 1-D Coulomb law with no tips. It stays if static
//! friction can hold it, `tan|θ| ≤ μ_s`; otherwise it slides downhill with
//! the constant acceleration `g (sin|θ| − μ_k cos θ)`, so the distance
//! travelled is `½ a (t − t_r)²` after the release at `t_r`.

use super::GRAVITY;

/// The release of a body on a track tilted by `tilt` (rad).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Release {
    /// Track tilt, rad (either sign: the body slides downhill).
    pub tilt: f64,
    /// Kinetic friction coefficient.
    pub mu_k: f64,
    /// Static friction coefficient.
    pub mu_s: f64,
    /// Release time, s.
    pub time: f64,
}

impl Release {
    /// Downhill acceleration, m/s² (0 if static friction holds).
    pub fn acceleration(&self) -> f64 {
        let (s, c) = (self.tilt.abs().sin(), self.tilt.cos());
        if s <= self.mu_s * c {
            return 0.0;
        }
        GRAVITY * (s - self.mu_k * c).max(0.0)
    }

    /// Distance travelled downhill at `t`, m.
    pub fn distance(&self, t: f64) -> f64 {
        let dt = (t - self.time).max(0.0);
        0.5 * self.acceleration() * dt * dt
    }

    /// `μ_k` from a fitted downhill acceleration `a` (MODEL §7A's
    /// `μ_k = (sin θ − a/g)/cos θ`).
    pub fn kinetic_coefficient(tilt: f64, a: f64) -> f64 {
        (tilt.abs().sin() - a / GRAVITY) / tilt.cos()
    }
}
