//! Dual against single mode (MODEL §4): the same scene run in the 3-D
//! engine at its phase φ (dual mode, φ = ½ cancels the oscillation) and at
//! φ = 0 (both actuators together: a single stepper with twice the
//! friction), with the ratio of the peak-to-peak stage-velocity
//! oscillations. Voltage-driven scenes recompute their inputs for φ = 0.

use super::engine::{run_3d, EngineReport};
use super::JobError;
use crate::plan::Plan;
use crate::scene::DeviceKind;
use serde::Serialize;

/// One mode's figures.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct ModeFigures {
    /// Phase of actuator 2, periods.
    pub phase: f64,
    /// 3-D steady mean velocity, m/s.
    pub mean_velocity: f64,
    /// 3-D peak-to-peak velocity over the steady cycle, m/s.
    pub p2p_velocity: f64,
    /// Whether the 3-D run's last cycle is steady.
    pub steady: bool,
    /// Model B's mean velocity with the same tips (prescribed or with
    /// stack dynamics), m/s.
    pub rom_mean_velocity: Option<f64>,
    /// Model B's p2p velocity, m/s.
    pub rom_p2p_velocity: Option<f64>,
    /// The 3-D run through the scene's instrument chain.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub measured: Option<crate::instrument::Measured>,
    /// Model B through the instrument chain.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rom_measured: Option<crate::instrument::Measured>,
}

/// The `modes` summary.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct ModesSummary {
    /// Scene name.
    pub scene: String,
    /// Dual mode (the scene's phase).
    pub dual: ModeFigures,
    /// Single mode (φ = 0).
    pub single: ModeFigures,
    /// 3-D p2p velocity, dual over single.
    pub p2p_ratio: f64,
    /// Model B's ratio.
    pub rom_p2p_ratio: Option<f64>,
    /// The measured (3-D through the instrument) p2p velocity, dual over single.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub measured_p2p_ratio: Option<f64>,
}

/// Both runs and the summary.
pub struct ModesReport {
    /// The scene's own phase.
    pub dual: EngineReport,
    /// φ = 0.
    pub single: EngineReport,
    /// Figures.
    pub summary: ModesSummary,
}

fn figures(r: &EngineReport, phase: f64) -> ModeFigures {
    ModeFigures {
        phase,
        mean_velocity: r.summary.core.mean_velocity,
        p2p_velocity: r.summary.core.p2p_velocity,
        steady: r.summary.steady,
        rom_mean_velocity: r.summary.rom.as_ref().map(|c| c.mean_velocity),
        rom_p2p_velocity: r.summary.rom.as_ref().map(|c| c.p2p_velocity),
        measured: r.summary.measured.clone(),
        rom_measured: r
            .rom
            .as_ref()
            .and_then(|rom| rom.measured.as_ref())
            .map(|m| m.summary.clone()),
    }
}

/// Run a scene in dual mode (`dual`, its own phase) and single mode
/// (`single`, the same scene at φ = 0: [`Plan::single_mode`]).
pub fn run_modes(
    dual: &Plan,
    single: &Plan,
    mut progress: impl FnMut(f64),
) -> Result<ModesReport, JobError> {
    let kind = dual.device.kind();
    if kind != DeviceKind::Stage || dual.drive.phase == 0.0 || single.drive.phase != 0.0 {
        return Err(JobError::Engine(format!(
            "{}: modes compares a two-actuator stage in dual mode (drive.phase ≠ 0, e.g. 0.5) with φ = 0; this scene is {} with drive.phase = {}",
            dual.source.display(),
            if kind == DeviceKind::Stage { "a stage" } else { "a tripod" },
            dual.drive.phase
        )));
    }
    let phase = dual.drive.phase;
    let dual = run_3d(dual, |f| progress(0.5 * f))?;
    let single = run_3d(single, |f| progress(0.5 + 0.5 * f))?;
    let d = figures(&dual, phase);
    let s = figures(&single, 0.0);
    let rom_p2p_ratio = match (d.rom_p2p_velocity, s.rom_p2p_velocity) {
        (Some(a), Some(b)) if b > 0.0 => Some(a / b),
        _ => None,
    };
    let measured_p2p_ratio = match (&d.measured, &s.measured) {
        (Some(a), Some(b)) if b.p2p_velocity > 0.0 => Some(a.p2p_velocity / b.p2p_velocity),
        _ => None,
    };
    let summary = ModesSummary {
        measured_p2p_ratio,
        scene: dual.summary.scene.clone(),
        p2p_ratio: d.p2p_velocity / s.p2p_velocity,
        rom_p2p_ratio,
        dual: d,
        single: s,
    };
    Ok(ModesReport {
        dual,
        single,
        summary,
    })
}
