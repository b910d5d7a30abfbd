//! `[drive]`: the tip waveform of MODEL §2 and the phase of signal 2.

use super::PlanError;
use crate::scene::{DeviceKind, Scene};
use crate::waveform::Waveform;

/// The drive as designed.
#[derive(Clone, Debug)]
pub struct DrivePlan {
    /// Tip deflection of signal 1 (direction applied), m.
    pub waveform: Waveform,
    /// Drive frequency f, Hz.
    pub frequency: f64,
    /// Phase of signal 2, periods (the design value, before
    /// `imperfections.phase_error`).
    pub phase: f64,
    /// Desired tip deflection per signal (signal 2 shifted by the phase), m.
    pub desired: Vec<Waveform>,
    /// The same waveform at zero stroke (tips held still), for a release.
    pub still: Waveform,
}

impl DrivePlan {
    /// Drive period T = 1/f, s.
    pub fn period(&self) -> f64 {
        1.0 / self.frequency
    }
}

/// Read `drive.*`.
pub fn resolve(scene: &Scene) -> Result<DrivePlan, PlanError> {
    let d = &scene.drive;
    let w = Waveform::poly5(d.frequency, d.skew, d.amplitude)?;
    let waveform = if d.direction < 0.0 { w.reversed() } else { w };
    let desired = match scene.device {
        DeviceKind::Tripod => vec![waveform],
        DeviceKind::Stage => vec![waveform, waveform.with_phase(d.phase)],
    };
    Ok(DrivePlan {
        waveform,
        frequency: d.frequency,
        phase: d.phase,
        desired,
        still: Waveform::poly5(d.frequency, d.skew, 0.0)?,
    })
}
