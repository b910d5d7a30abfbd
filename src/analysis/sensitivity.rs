//! Parameter sensitivity (MODEL §5): the steady-state velocity error
//! `e_ss = 100 (v̄_per − v̄_est)/v̄_est` when the plant has a parameter off by
//! a few percent but the input was computed for nominal values.

use serde::Serialize;

/// One perturbed run.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SensitivityEntry {
    /// Scene key that was perturbed.
    pub key: String,
    /// Relative change applied (e.g. +0.05).
    pub change: f64,
    /// Average velocity of the perturbed plant, m/s.
    pub mean_velocity: f64,
    /// `e_ss`, percent.
    pub e_ss: f64,
}

/// `e_ss = 100 (v̄_per − v̄_est)/v̄_est`, percent.
pub fn steady_state_error(perturbed: f64, nominal: f64) -> f64 {
    100.0 * (perturbed - nominal) / nominal
}
