//! The recipe for voltage-driven tips' inputs: `tripod.input` /
//! `stage.input` and `[voltage]` (DAC rate, range, file, optimal inverse,
//! the lab's preparation). The voltages themselves are computed by the job
//! (`crate::job::voltage`) from this recipe and the nominal plant.

use super::{CouplingSource, DevicePlan, DrivePlan, Plan};
use crate::piezo::feedforward::OptimalSettings;
use crate::scene::{DeviceKind, InputName, Scene};
use std::path::{Path, PathBuf};

/// How the inputs are made.
#[derive(Clone, Debug)]
pub struct InputPlan {
    /// The scene's input method.
    pub method: InputName,
    /// DAC sample rate, Hz (0 = the ideal continuous input).
    pub dac_rate: f64,
    /// DAC samples per period: `dac_rate · T`, rounded.
    pub samples: usize,
    /// `voltage.file`, resolved against the scene file.
    pub file: Option<PathBuf>,
    /// Allowed input range `[low, high]`, V.
    pub range: Option<[f64; 2]>,
    /// Clip to `range` instead of only reporting.
    pub clip: bool,
    /// The optimal inverse's settings.
    pub optimal: OptimalSettings,
    /// `voltage.frf` as written in the scene (for reports).
    pub frf_name: Option<String>,
}

/// Resolve the input recipe (the coupling table's name from the device).
pub fn resolve(scene: &Scene, path: &Path, drive: &DrivePlan, device: &DevicePlan) -> InputPlan {
    let v = &scene.voltage;
    let o = &v.optimal;
    let frf_name = match &device.nominal.actuators.coupling {
        CouplingSource::Measured { name, .. } => Some(name.clone()),
        _ => None,
    };
    InputPlan {
        method: match scene.device {
            DeviceKind::Tripod => scene.tripod.input,
            DeviceKind::Stage => scene.stage.input,
        },
        dac_rate: v.dac_rate,
        samples: (v.dac_rate / drive.frequency).round() as usize,
        file: v.file.as_deref().map(|f| Plan::relative(path, f)),
        range: v.range,
        clip: v.clip,
        optimal: OptimalSettings {
            q_gain: o.q_gain,
            cutoff: o.cutoff,
            pre_periods: o.pre_periods,
            periods: o.periods,
            post_periods: o.post_periods,
            from_data: frf_name.is_some(),
            lab: v.lab.clone(),
        },
        frf_name,
    }
}
