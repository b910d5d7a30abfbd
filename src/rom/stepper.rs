//! Reduced-order model A (MODEL §3): the tripod T-body stepper.
//!
//! All three legs get the same signal and share the load, so the 1-D model
//! has one combined contact carrying the body's weight. The tip deflection
//! `y_p` is relative to the body, so the sphere is at rest on the track when
//! `ẏ_b = −ẏ_p`: the contact's "tip velocity" is the reversed waveform.

use super::system::{Contact, FrictionSystem, GRAVITY};
use crate::waveform::Waveform;

/// Parameters of model A with prescribed tip motion.
#[derive(Clone, Copy, Debug)]
pub struct StepperParams {
    /// Total moving mass `M_t` (body and legs), kg.
    pub total_mass: f64,
    /// Kinetic friction coefficient.
    pub mu_k: f64,
    /// Static friction coefficient.
    pub mu_s: f64,
    /// Track tilt, rad; positive raises the +y end.
    pub tilt: f64,
    /// Tip deflection relative to the body.
    pub drive: Waveform,
}

/// The 1-D friction system of model A.
pub fn stepper_system(p: &StepperParams) -> FrictionSystem {
    FrictionSystem {
        mass: p.total_mass,
        external_force: -p.total_mass * GRAVITY * p.tilt.sin(),
        contacts: vec![Contact {
            tip: p.drive.reversed(),
            normal_load: p.total_mass * GRAVITY * p.tilt.cos(),
            load_transfer: 0.0,
            mu_k: p.mu_k,
            mu_s: p.mu_s,
        }],
    }
}

/// Bound on the steady peak-to-peak body velocity, `μ_k g / (2 f)` (MODEL §5), m/s.
pub fn velocity_oscillation_bound(mu_k: f64, frequency: f64) -> f64 {
    mu_k * GRAVITY / (2.0 * frequency)
}

/// Bound on the steady peak-to-peak body position oscillation,
/// `μ_k g / (16 f²)` (MODEL §5), m.
pub fn position_oscillation_bound(mu_k: f64, frequency: f64) -> f64 {
    mu_k * GRAVITY / (16.0 * frequency * frequency)
}
