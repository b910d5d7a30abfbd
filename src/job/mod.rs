//! The jobs the commands run; the CLI only formats. Here the reduced-order
//! job (scene → device → steady state → analysis, `piezostep rom` and
//! `poincare`); [`engine`] holds the 3-D job (`piezostep run`).

pub mod engine;
pub mod lab;
pub mod measure;
pub mod modes;
pub mod voltage;

use crate::analysis::{
    self, Approach, CycleMetrics, PoincareMap, SensitivityEntry, Settling, SteadyState,
    StickingSets,
};
use crate::piezo::{Coupling, SampledSignal};
use crate::rom::dynamic::{ContactTip, ModalSystem, ModalTip, TipFrame};
use crate::rom::stage::{half_period_velocity, stage_system, StageParams};
use crate::rom::stepper::{
    position_oscillation_bound, stepper_system, velocity_oscillation_bound, StepperParams,
};
use crate::rom::tip::VoltageInput;
use crate::rom::{Device, IntegrationError};
use crate::scene::{DeviceKind, Scene, SceneError, TipMode};
use crate::waveform::{Waveform, WaveformError};
use rayon::prelude::*;
use serde::Serialize;
use std::path::Path;
use thiserror::Error;

/// Why a job failed.
#[derive(Debug, Error)]
pub enum JobError {
    /// The scene is unusable.
    #[error(transparent)]
    Scene(#[from] SceneError),
    /// The waveform parameters are out of range.
    #[error("drive: {0}")]
    Waveform(#[from] WaveformError),
    /// The integrator failed.
    #[error("simulation failed: {0}")]
    Integration(#[from] IntegrationError),
    /// The Poincaré analysis failed.
    #[error("Poincaré analysis failed: {0}")]
    Poincare(#[from] analysis::poincare::PoincareError),
    /// The URDF model is unusable.
    #[error(transparent)]
    Urdf(#[from] crate::model::UrdfError),
    /// The model cannot be built into the engine.
    #[error(transparent)]
    Build(#[from] crate::engine::build::BuildError),
    /// The scene does not describe a 3-D run.
    #[error("{0}")]
    Engine(String),
}

/// The drive waveform of actuator 1.
pub fn drive_waveform(scene: &Scene) -> Result<Waveform, WaveformError> {
    let d = &scene.drive;
    let w = Waveform::poly5(d.frequency, d.skew, d.amplitude)?;
    Ok(if d.direction < 0.0 { w.reversed() } else { w })
}

/// Model A parameters of a tripod scene.
pub fn stepper_params(scene: &Scene) -> Result<StepperParams, WaveformError> {
    Ok(StepperParams {
        total_mass: scene.tripod.total_mass,
        mu_k: scene.friction.mu_k,
        mu_s: scene.friction.mu_s,
        tilt: scene.track.tilt,
        drive: drive_waveform(scene)?,
    })
}

/// Model B parameters of a stage scene.
pub fn stage_params(scene: &Scene) -> Result<StageParams, WaveformError> {
    Ok(StageParams {
        mass: scene.stage.mass,
        mu_k: scene.friction.mu_k,
        mu_s: scene.friction.mu_s,
        tilt: scene.track.tilt,
        contact_angle: scene.stage.contact_angle,
        preload: scene.stage.preload,
        com_offset_y: scene.imperfections.com_offset[1],
        stack_spacing: scene.stage.stack_spacing,
        friction_scale: match scene
            .engine
            .as_ref()
            .and_then(|e| e.friction_scale.as_deref())
        {
            Some([a, b, ..]) => [*a, *b],
            _ => [1.0, 1.0],
        },
        drive: drive_waveform(scene)?,
        phase: scene.drive.phase,
    })
}

/// Build the device of `plant` (read from `path`). Voltage-driven tips play
/// `inputs`, one per signal (the feedforward of the nominal scene, held
/// fixed in the sensitivity study); without inputs the tips follow the
/// desired waveform.
pub fn build_device(
    plant: &Scene,
    path: &Path,
    inputs: Option<&[VoltageInput]>,
) -> Result<Device, JobError> {
    let plant = &actual_plant(plant);
    let played = inputs.map(|i| actual_inputs(plant, i));
    let inputs = played.as_deref();
    let modes = rom_tip_modes(plant);
    match (plant.device, inputs) {
        (DeviceKind::Tripod, Some(inputs)) if modes[0] == TipMode::Voltage => {
            Ok(crate::rom::voltage_stepper(
                &stepper_params(plant)?,
                voltage::leg_model(plant),
                inputs[0].clone(),
            ))
        }
        (DeviceKind::Stage, Some(inputs)) if modes.contains(&TipMode::Voltage) => {
            voltage_stage(plant, path, inputs, &modes)
        }
        (DeviceKind::Tripod, _) => Ok(Device::Prescribed(stepper_system(&stepper_params(plant)?))),
        (DeviceKind::Stage, _) => Ok(Device::Prescribed(stage_system(&stage_params(plant)?))),
    }
}

/// For the jobs that analyse a periodic steady state (`rom`, `run`): the
/// device's kinetic friction must hold it on its tilted track. If the pull
/// along the slope, |F_ext| = M g |sin θ|, reaches Σ μ_k N (the model's own
/// contacts: loads, wedge and wear included), a sliding body runs away
/// downhill and there is no steady state, so the scene is refused by name
/// instead of failing in the analysis. The scene itself stays valid (the
/// integrators and the engine take it); a released slide is not checked.
pub fn check_held_on_track(scene: &Scene, path: &Path) -> Result<(), JobError> {
    if scene.release.is_some() {
        return Ok(());
    }
    let system = match scene.device {
        DeviceKind::Tripod => stepper_system(&stepper_params(scene)?),
        DeviceKind::Stage => stage_system(&stage_params(scene)?),
    };
    let (pull, capacity) = (system.external_force.abs(), system.kinetic_capacity());
    if pull < capacity {
        return Ok(());
    }
    Err(SceneError::Invalid {
        path: path.to_path_buf(),
        key: "track.tilt".into(),
        value: scene.track.tilt.to_string(),
        allowed: format!(
            "a tilt that kinetic friction holds: M g |sin θ| = {pull:.3e} N must be below μ_k × contact load = {capacity:.3e} N (steeper, the body slides away downhill and there is no steady state; a released slide is a [release] scene)"
        ),
    }
    .into())
}

/// The plant as built: the scene with its `[imperfections]` applied to the
/// actuators (natural frequency and voltage gain per actuator) and, for
/// prescribed tips, the phase error added to the drive's phase. The
/// feedforward is designed from the nominal scene, so it does not see them.
pub fn actual_plant(scene: &Scene) -> Scene {
    let m = &scene.imperfections;
    if m.is_ideal() {
        return scene.clone();
    }
    let mut plant = scene.clone();
    plant.tripod.leg.omega *= m.omega_scale[0];
    plant.tripod.leg.k3 *= m.gain[0];
    for i in 0..2 {
        plant.stage.stack.omega[i] *= m.omega_scale[i];
        plant.voltage.coupling[i] += m.coupling[i];
    }
    // One shared dc_gain in the schema: the mismatch enters through each
    // stack's model (see voltage::stack_model).
    if !rom_tip_modes(scene).contains(&TipMode::Voltage) {
        plant.drive.phase = (scene.drive.phase + m.phase_error).rem_euclid(1.0);
    }
    plant
}

/// The voltages as the actuators receive them: actuator 2's input late by
/// `imperfections.phase_error` periods, and clipped by the amplifier's
/// output limits.
pub fn actual_inputs(plant: &Scene, inputs: &[VoltageInput]) -> Vec<VoltageInput> {
    let m = &plant.imperfections;
    inputs
        .iter()
        .enumerate()
        .map(|(i, input)| match input {
            VoltageInput::Sampled(s) => {
                let shift = if i == 1 {
                    m.phase_error * s.period
                } else {
                    0.0
                };
                let mut values: Vec<f64> = (0..s.values.len())
                    .map(|k| s.at(k as f64 * s.spacing() + shift))
                    .collect();
                if let Some([lo, hi]) = m.amplifier_limit {
                    values.iter_mut().for_each(|v| *v = v.clamp(lo, hi));
                }
                VoltageInput::Sampled(SampledSignal {
                    period: s.period,
                    values,
                })
            }
            VoltageInput::Continuous(_) => input.clone(),
        })
        .collect()
}

/// The tip mode of each contact of the reduced-order model: the tripod's
/// lumped legs follow `tripod.tip`; each of the stage's stacks follows
/// `engine.tips` where the scene sets it, else `stage.tip`.
pub fn rom_tip_modes(scene: &Scene) -> Vec<TipMode> {
    match scene.device {
        DeviceKind::Tripod => vec![scene.tripod.tip],
        DeviceKind::Stage => scene
            .engine
            .as_ref()
            .and_then(|e| e.tips.clone())
            .filter(|t| t.len() == 2)
            .unwrap_or(vec![scene.stage.tip; 2]),
    }
}

/// Model B with stack dynamics (MODEL §4) for the stacks `modes` marks
/// voltage-driven, with the coupled-in motion of the other stack.
fn voltage_stage(
    plant: &Scene,
    path: &Path,
    inputs: &[VoltageInput],
    modes: &[TipMode],
) -> Result<Device, JobError> {
    let actuators = voltage::actuator_plant(plant, path)?;
    let cross = match (&actuators.coupling, sampled(inputs)) {
        (Coupling::None, _) | (_, None) => vec![None; inputs.len()],
        (_, Some(played)) => actuators
            .cross_motion(&played)
            .into_iter()
            .map(|[_, velocity]| Some(velocity))
            .collect(),
    };
    let tips = (0..2)
        .map(|i| match modes[i] {
            TipMode::Kinematic => ContactTip::Prescribed,
            TipMode::Voltage => ContactTip::Modal(Box::new(ModalTip {
                model: voltage::stack_model(plant, i),
                input: inputs[i].clone(),
                frame: TipFrame::Base,
                load_share: -1.0,
                cross: cross[i].clone(),
            })),
        })
        .collect();
    let system = stage_system(&stage_params(plant)?);
    Ok(Device::Voltage(Box::new(ModalSystem::new(system, tips))))
}

/// The DAC samples of every input (`None` if one is continuous).
fn sampled(inputs: &[VoltageInput]) -> Option<Vec<SampledSignal>> {
    inputs
        .iter()
        .map(|i| match i {
            VoltageInput::Sampled(s) => Some(s.clone()),
            VoltageInput::Continuous(_) => None,
        })
        .collect()
}

/// The device of a scene (at `path`) with its own nominal feedforward
/// inputs (one per signal; `None` with prescribed tips).
pub fn scene_device(
    scene: &Scene,
    path: &Path,
) -> Result<(Device, Option<Vec<VoltageInput>>), JobError> {
    let inputs = if rom_tip_modes(scene).contains(&TipMode::Voltage) {
        Some(voltage::plan_inputs(scene, path, voltage::input_name(scene))?.inputs)
    } else {
        None
    };
    Ok((build_device(scene, path, inputs.as_deref())?, inputs))
}

/// Analytic reference values the run can be compared with.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct Bounds {
    /// Model A: `μ_k g/(2f)`, m/s.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub p2p_velocity_max: Option<f64>,
    /// Model A: `μ_k g/(16f²)`, m.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub p2p_position_max: Option<f64>,
    /// Model B: the constant velocity φ = 1/2 sustains (MODEL §4), m/s.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub half_period_velocity: Option<f64>,
}

/// Everything the reduced-order job computes.
#[derive(Clone, Debug)]
pub struct RomReport {
    /// The device that was simulated.
    pub device: Device,
    /// Run from rest and its steady cycle.
    pub steady: SteadyState,
    /// Figures of the steady cycle.
    pub metrics: CycleMetrics,
    /// Poincaré maps; `maps[0]` is at τ = 0 (the period start, `−t_n`).
    pub maps: Vec<PoincareMap>,
    /// Velocity region of the maps, m/s.
    pub region: (f64, f64),
    /// Settling from rest.
    pub settling: Settling,
    /// κ_est from γ*.
    pub settling_estimate: Option<usize>,
    /// Sticking sets of the steady cycle.
    pub sticking: StickingSets,
    /// Parameter sensitivity.
    pub sensitivity: Vec<SensitivityEntry>,
    /// Analytic references.
    pub bounds: Bounds,
    /// The steady cycle seen through the scene's instrument chain.
    pub measured: Option<measure::MeasuredRun>,
}

impl RomReport {
    /// γ at τ = 0.
    pub fn contraction(&self) -> f64 {
        self.maps[0].contraction
    }
    /// γ*: the slowest rate over the shifted maps.
    pub fn contraction_worst(&self) -> f64 {
        self.maps.iter().map(|m| m.contraction).fold(0.0, f64::max)
    }
}

/// Steady state and cycle figures of a scene (no maps, no sensitivity).
pub fn steady_metrics(
    device: &Device,
    scene: &Scene,
    approach: Approach,
) -> Result<(SteadyState, CycleMetrics), JobError> {
    let sim = &scene.simulation;
    let steady = analysis::steady_state(
        device,
        sim.max_cycles,
        sim.steady_tolerance,
        sim.samples_per_cycle,
        approach,
    )?;
    let metrics = analysis::cycle_metrics(&steady.trajectory, steady.cycle_start, steady.period);
    Ok((steady, metrics))
}

/// The steady cycle of a scene's reduced-order model and what its
/// instrument makes of it (no maps, no sensitivity): the cheap evaluation
/// calibration and validation repeat.
pub fn steady_measured(
    scene: &Scene,
    path: &Path,
) -> Result<(CycleMetrics, Option<measure::MeasuredRun>), JobError> {
    let (device, _) = scene_device(scene, path)?;
    let (steady, metrics) = steady_metrics(&device, scene, Approach::Shooting)?;
    let measured = measure::measure_rom(scene, &steady, metrics.mean_velocity);
    Ok((metrics, measured))
}

/// The Poincaré maps of a scene around its steady state.
pub fn maps(
    device: &Device,
    scene: &Scene,
    steady: &SteadyState,
    points: usize,
    progress: impl FnMut(),
) -> Result<(Vec<PoincareMap>, (f64, f64)), JobError> {
    let region = scene
        .analysis
        .poincare_region
        .map(|[a, b]| (a, b))
        .unwrap_or_else(|| default_region(device, steady));
    // Voltage-driven tips start each map from the steady cycle's tip state.
    let reference = shift_reference(steady);
    let maps = analysis::shifted_maps(
        device,
        reference.as_ref(),
        scene.analysis.poincare_shifts,
        region,
        points,
        progress,
    )?;
    Ok((maps, region))
}

/// Default map region: the range of the velocities at which the contacts
/// do not slide (the tip velocities; for voltage-driven tips as simulated on
/// the steady cycle) together with the steady body velocity, widened by a
/// quarter of its width on each side.
pub fn default_region(device: &Device, steady: &SteadyState) -> (f64, f64) {
    let (t0, t1) = (steady.cycle_start, steady.cycle_start + steady.period);
    let (mut lo, mut hi) = steady.trajectory.velocity_range(t0, t1);
    match device {
        Device::Prescribed(sys) => {
            let (a, b) = sys.tip_velocity_range();
            lo = lo.min(a);
            hi = hi.max(b);
        }
        Device::Voltage(_) => {
            for k in 0..=1000 {
                let t = t0 + steady.period * k as f64 / 1000.0;
                for u in steady.trajectory.contact_velocities(t) {
                    lo = lo.min(u);
                    hi = hi.max(u);
                }
            }
        }
    }
    let pad = 0.25 * (hi - lo);
    (lo - pad, hi + pad)
}

/// The steady cycle moved to start at t = 0, so that a map at offset τ finds
/// the tip state at τ (only needed for voltage-driven tips).
fn shift_reference(steady: &SteadyState) -> Option<crate::rom::Trajectory> {
    steady.trajectory.tip_states(0.0)?;
    let shift = steady.cycle_start;
    // Only the two periods kept are copied (the run from rest before them
    // is most of the trajectory).
    let segments = steady
        .trajectory
        .segments
        .iter()
        .filter(|s| s.t1 > shift && s.t0 < shift + 2.0 * steady.period)
        .map(|s| {
            let mut s = s.clone();
            s.t0 -= shift;
            s.t1 -= shift;
            s
        })
        .collect();
    Some(crate::rom::Trajectory {
        system: steady.trajectory.system.clone(),
        segments,
    })
}

/// The full reduced-order job of `scene` (read from `path`).
pub fn run_rom(
    scene: &Scene,
    path: &Path,
    mut progress: impl FnMut(&str),
) -> Result<RomReport, JobError> {
    check_held_on_track(scene, path)?;
    let (device, input) = scene_device(scene, path)?;
    progress("steady state");
    // The run from rest is kept whole: settling is measured on it.
    let (steady, metrics) = steady_metrics(&device, scene, Approach::FromRest)?;
    let (maps, region) = maps(
        &device,
        scene,
        &steady,
        scene.analysis.poincare_points,
        || progress("poincare"),
    )?;
    let a = &scene.analysis;
    let settling = analysis::settling(
        &steady,
        a.settling_threshold,
        scene.simulation.samples_per_cycle,
    );
    let worst = maps.iter().map(|m| m.contraction).fold(0.0, f64::max);
    let sticking = analysis::sticking_sets(&steady.trajectory, steady.cycle_start, steady.period);
    let sensitivity = sensitivity(
        scene,
        path,
        input.as_deref(),
        metrics.mean_velocity,
        &mut progress,
    )?;
    let measured = measure::measure_rom(scene, &steady, metrics.mean_velocity);
    Ok(RomReport {
        measured,
        bounds: bounds(scene, &device),
        settling_estimate: analysis::settling_estimate(worst, a.settling_threshold),
        device,
        steady,
        metrics,
        maps,
        region,
        settling,
        sticking,
        sensitivity,
    })
}

fn bounds(scene: &Scene, device: &Device) -> Bounds {
    let f = scene.drive.frequency;
    match scene.device {
        DeviceKind::Tripod => Bounds {
            p2p_velocity_max: Some(velocity_oscillation_bound(scene.friction.mu_k, f)),
            p2p_position_max: Some(position_oscillation_bound(scene.friction.mu_k, f)),
            half_period_velocity: None,
        },
        DeviceKind::Stage => Bounds {
            p2p_velocity_max: None,
            p2p_position_max: None,
            half_period_velocity: Some(half_period_velocity(&device.system().contacts[0].tip)),
        },
    }
}

/// e_ss for ± `sensitivity_step` on each sensitivity key, the input held at
/// its nominal value.
pub fn sensitivity(
    scene: &Scene,
    path: &Path,
    inputs: Option<&[VoltageInput]>,
    nominal_velocity: f64,
    progress: &mut impl FnMut(&str),
) -> Result<Vec<SensitivityEntry>, JobError> {
    let step = scene.analysis.sensitivity_step;
    let cases: Vec<(String, f64)> = scene
        .sensitivity_keys()
        .into_iter()
        .flat_map(|key| [(key.clone(), -step), (key, step)])
        .collect();
    // Each perturbed plant is its own steady state: in parallel (the same
    // results in the same order).
    let velocities: Vec<f64> = cases
        .par_iter()
        .map(|(key, change)| perturbed_velocity(scene, path, inputs, key, *change))
        .collect::<Result<_, JobError>>()?;
    Ok(cases
        .into_iter()
        .zip(velocities)
        .map(|((key, change), mean_velocity)| {
            progress("sensitivity");
            SensitivityEntry {
                key,
                change,
                mean_velocity,
                e_ss: analysis::steady_state_error(mean_velocity, nominal_velocity),
            }
        })
        .collect())
}

/// The steady v̄ of the plant with `key` scaled by `1 + change`, played the
/// nominal plant's `inputs`, m/s.
fn perturbed_velocity(
    scene: &Scene,
    path: &Path,
    inputs: Option<&[VoltageInput]>,
    key: &str,
    change: f64,
) -> Result<f64, JobError> {
    let mut plant = scene.with_scaled(key, 1.0 + change);
    // A plant whose μ_k is off upward keeps μ_s ≥ μ_k.
    plant.friction.mu_s = plant.friction.mu_s.max(plant.friction.mu_k);
    plant.validate(path)?;
    let device = build_device(&plant, path, inputs)?;
    let (_, m) = steady_metrics(&device, &plant, Approach::Shooting)?;
    Ok(m.mean_velocity)
}

/// The position scan of a scene's `[scan]` section: the scene's drive and
/// its reverse (voltage-driven tips: with the inputs for each), their
/// steady cycles, and the scan.
pub fn run_scan(scene: &Scene, path: &Path) -> Result<analysis::scanning::Scan, JobError> {
    let spec = scene.scan.as_ref().ok_or_else(|| {
        JobError::Engine(format!(
            "{}: no [scan] section: position scanning needs scan.y_trans (m)",
            path.display()
        ))
    })?;
    let mut reverse = scene.clone();
    reverse.drive.direction = -scene.drive.direction;
    // Voltage-driven tips play the feedforward of each direction's drive.
    let (forward, _) = scene_device(scene, path)?;
    let (backward, _) = scene_device(&reverse, path)?;
    let (s_fwd, _) = steady_metrics(&forward, scene, Approach::FromRest)?;
    let (s_bwd, _) = steady_metrics(&backward, &reverse, Approach::FromRest)?;
    analysis::scanning::scan(
        [&forward, &backward],
        [&s_fwd, &s_bwd],
        spec.y_trans,
        spec.legs,
        scene.analysis.settling_threshold,
        scene.simulation.samples_per_cycle,
    )
    .map_err(|e| JobError::Engine(format!("{}: {e}", path.display())))
}
