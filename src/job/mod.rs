//! The jobs the commands run, each on a resolved [`Plan`] (never a scene:
//! see [`crate::plan`]); the CLI only formats. Here the reduced-order job
//! (plan → device → steady state → analysis, `piezostep rom` and
//! `poincare`); [`engine`] holds the 3-D job (`piezostep run`).

pub mod control;
pub mod engine;
pub mod ensemble;
pub mod lab;
pub mod measure;
pub mod modes;
pub mod voltage;

use crate::analysis::{
    self, Approach, CycleMetrics, PoincareMap, SensitivityEntry, Settling, SteadyState,
    StickingSets,
};
use crate::piezo::{Coupling, SampledSignal};
use crate::plan::{
    LawPlan, Mechanics, Perturbation, Plan, PlanError, Plant, Playback, SimulationSettings,
};
use crate::rom::bristle::BristleSystem;
use crate::rom::dynamic::{ContactTip, ModalSystem, ModalTip, TipFrame};
use crate::rom::friction::LawKind;
use crate::rom::stage::half_period_velocity;
use crate::rom::stepper::{position_oscillation_bound, velocity_oscillation_bound};
use crate::rom::tip::VoltageInput;
use crate::rom::{Device, IntegrationError};
use crate::scene::{DeviceKind, SceneError, TipMode};
use crate::waveform::WaveformError;
use rayon::prelude::*;
use serde::Serialize;
use thiserror::Error;

/// Why a job failed.
#[derive(Debug, Error)]
pub enum JobError {
    /// The scene (or the plan made of it) is refused by name.
    #[error(transparent)]
    InvalidScene(#[from] SceneError),
    /// The scene cannot be resolved into a plan.
    #[error(transparent)]
    Plan(#[from] PlanError),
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
    /// A closed loop failed while running (the controller's command, the
    /// plant's cycle).
    #[error("closed loop: {0}")]
    Control(String),
}

/// Build the reduced-order device of `plant`. Voltage-driven tips play
/// `inputs`, one per signal (the feedforward of the nominal plant, held
/// fixed in the sensitivity study), through the plant's amplifier; without
/// inputs the tips follow the desired waveform.
pub fn build_device(plant: &Plant, inputs: Option<&[VoltageInput]>) -> Result<Device, JobError> {
    Ok(under_law(coulomb_device(plant, inputs)?, &plant.law))
}

/// Refuse a plan whose friction law is not Coulomb for a model that has
/// Coulomb's only (`what`: the 3-D engine's contact hooks, the released
/// slide's closed form), naming `friction.law`.
pub fn require_coulomb(plan: &Plan, what: &str) -> Result<(), JobError> {
    let law = plan.device.built.law.law.kind;
    if law == LawKind::Coulomb {
        return Ok(());
    }
    Err(JobError::Engine(format!(
        "{}: friction.law = \"{}\": {what} implement Coulomb friction only (allowed: \"coulomb\"); the other laws are the reduced-order models' (`piezostep rom`)",
        plan.source.display(),
        law.name()
    )))
}

/// `device` under the friction law `law`: Coulomb as built; the Stribeck
/// law on the modal model (prescribed tips become its prescribed
/// contacts); a bristle law as a [`BristleSystem`] of the same contacts.
fn under_law(device: Device, law: &LawPlan) -> Device {
    if law.law.kind == LawKind::Coulomb {
        return device;
    }
    let modal = match device {
        Device::Prescribed(sys) => {
            let tips = vec![ContactTip::Prescribed; sys.contacts.len()];
            ModalSystem::new(sys, tips)
        }
        Device::Voltage(m) => *m,
        Device::Bristle(b) => return Device::Bristle(b),
    };
    if law.law.kind.has_bristles() {
        Device::Bristle(Box::new(BristleSystem::new(
            modal,
            law.law,
            law.stick_velocity,
            law.tolerance,
        )))
    } else {
        Device::Voltage(Box::new(modal.with_law(law.law)))
    }
}

/// The device of `plant` under Coulomb friction.
fn coulomb_device(plant: &Plant, inputs: Option<&[VoltageInput]>) -> Result<Device, JobError> {
    let played = inputs.map(|i| actual_inputs(&plant.playback, i));
    let inputs = played.as_deref();
    match (&plant.mechanics, inputs) {
        (Mechanics::Tripod(params), Some(inputs)) if plant.rom_tips[0] == TipMode::Voltage => Ok(
            crate::rom::voltage_stepper(params, plant.tip_model(0), inputs[0].clone()),
        ),
        (Mechanics::Stage(_), Some(inputs)) if plant.voltage_driven() => {
            voltage_stage(plant, inputs)
        }
        (mechanics, _) => Ok(Device::Prescribed(mechanics.system())),
    }
}

/// For the jobs that analyse a periodic steady state (`rom`, `run`): the
/// device's kinetic friction must hold it on its tilted track. If the pull
/// along the slope, |F_ext| = M g |sin θ|, reaches Σ μ_k N (the model's own
/// contacts: loads, wedge and wear included), a sliding body runs away
/// downhill and there is no steady state, so the scene is refused by name
/// instead of failing in the analysis. The scene itself stays valid (the
/// integrators and the engine take it); a released slide is not checked.
pub fn check_held_on_track(plan: &Plan) -> Result<(), JobError> {
    if plan.release.is_some() {
        return Ok(());
    }
    let mechanics = &plan.device.nominal.mechanics;
    let system = mechanics.system();
    let (pull, capacity) = (system.external_force.abs(), system.kinetic_capacity());
    if pull < capacity {
        return Ok(());
    }
    Err(SceneError::Invalid {
        path: plan.source.clone(),
        key: "track.tilt".into(),
        value: mechanics.tilt().to_string(),
        allowed: format!(
            "a tilt that kinetic friction holds: M g |sin θ| = {pull:.3e} N must be below μ_k × contact load = {capacity:.3e} N (steeper, the body slides away downhill and there is no steady state; a released slide is a [release] scene)"
        ),
    }
    .into())
}

/// The voltages as the actuators receive them, in the order a rig makes
/// them: actuator 2's input late by `playback.phase_error` periods,
/// clipped by the amplifier's output limits, slewed no faster than its
/// current allows ([`crate::piezo::amplifier`]), and bent by the piezos'
/// hysteresis ([`crate::piezo::hysteresis`]): the tip models see the
/// result.
pub fn actual_inputs(playback: &Playback, inputs: &[VoltageInput]) -> Vec<VoltageInput> {
    inputs
        .iter()
        .enumerate()
        .map(|(i, input)| match input {
            VoltageInput::Sampled(s) => {
                let shift = if i == 1 {
                    playback.phase_error * s.period
                } else {
                    0.0
                };
                let mut values: Vec<f64> = (0..s.values.len())
                    .map(|k| s.at(k as f64 * s.spacing() + shift))
                    .collect();
                if let Some([lo, hi]) = playback.amplifier_limit {
                    values.iter_mut().for_each(|v| *v = v.clamp(lo, hi));
                }
                let mut played = SampledSignal {
                    period: s.period,
                    values,
                };
                if let Some(rates) = playback.slew_rate {
                    played = crate::piezo::amplifier::slew_limited(&played, rates[i.min(1)]);
                }
                if let Some(bw) = &playback.hysteresis {
                    played = bw.strained(&played);
                }
                VoltageInput::Sampled(played)
            }
            VoltageInput::Continuous(_) => input.clone(),
        })
        .collect()
}

/// Model B with stack dynamics (MODEL §4) for the stacks the plant marks
/// voltage-driven, with the coupled-in motion of the other stack.
fn voltage_stage(plant: &Plant, inputs: &[VoltageInput]) -> Result<Device, JobError> {
    let actuators = voltage::actuator_plant(&plant.actuators)?;
    let cross = match (&actuators.coupling, sampled(inputs)) {
        (Coupling::None, _) | (_, None) => vec![None; inputs.len()],
        (_, Some(played)) => actuators
            .cross_motion(&played)
            .into_iter()
            .map(|[_, velocity]| Some(velocity))
            .collect(),
    };
    let tips = (0..2)
        .map(|i| match plant.rom_tips[i] {
            TipMode::Kinematic => ContactTip::Prescribed,
            TipMode::Voltage => ContactTip::Modal(Box::new(ModalTip {
                model: plant.tip_model(i),
                input: inputs[i].clone(),
                frame: TipFrame::Base,
                load_share: -1.0,
                cross: cross[i].clone(),
            })),
        })
        .collect();
    Ok(Device::Voltage(Box::new(ModalSystem::new(
        plant.mechanics.system(),
        tips,
    ))))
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

/// The device of a plan as built, with the plan's own nominal feedforward
/// inputs (one per signal; `None` with prescribed tips).
pub fn device(plan: &Plan) -> Result<(Device, Option<Vec<VoltageInput>>), JobError> {
    let inputs = if plan.device.built.voltage_driven() {
        Some(voltage::plan_inputs(plan, plan.inputs.method)?.inputs)
    } else {
        None
    };
    Ok((build_device(&plan.device.built, inputs.as_deref())?, inputs))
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
    /// The steady cycle seen through the scene's instrument chain (with
    /// an `[ensemble]`, its summary is the ensemble's).
    pub measured: Option<measure::MeasuredRun>,
    /// The `[ensemble]`'s runs, if the scene declares one.
    pub ensemble: Option<ensemble::EnsembleRun>,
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
    sim: &SimulationSettings,
    approach: Approach,
) -> Result<(SteadyState, CycleMetrics), JobError> {
    let steady = analysis::steady_state(
        device,
        sim.max_cycles,
        sim.steady_tolerance,
        sim.samples_per_cycle,
        approach,
    )?;
    let metrics = orbit_metrics(&steady);
    Ok((steady, metrics))
}

/// The figures of a steady state, over its orbit: one cycle when
/// converged, else the repeating orbit (or the last cycles) the run ended
/// in, never one cycle of it.
pub fn orbit_metrics(steady: &SteadyState) -> CycleMetrics {
    analysis::cycle_metrics(
        &steady.trajectory,
        steady.cycle_start,
        steady.period * steady.orbit.cycles as f64,
    )
}

/// The steady cycle of a plan's reduced-order model and what its
/// instrument makes of it (no maps, no sensitivity): the cheap evaluation
/// calibration and validation repeat. With an `[ensemble]`, the measured
/// summary is the ensemble's ([`ensemble::EnsembleRun::measured_summary`]);
/// the true figures and the measured series stay the nominal run's.
pub fn steady_measured(
    plan: &Plan,
) -> Result<(CycleMetrics, Option<measure::MeasuredRun>), JobError> {
    let (device, inputs) = device(plan)?;
    let (nominal, ensemble) = rayon::join(
        || steady_metrics(&device, &plan.simulation, Approach::Shooting),
        || run_ensemble_of(plan, inputs.as_deref(), Approach::Shooting),
    );
    let (steady, metrics) = nominal?;
    let mut measured = measure::measure_rom(plan, &steady, metrics.mean_velocity);
    with_ensemble(&mut measured, ensemble?.as_ref());
    Ok((metrics, measured))
}

/// The plan's ensemble run, if it declares one.
fn run_ensemble_of(
    plan: &Plan,
    inputs: Option<&[VoltageInput]>,
    approach: Approach,
) -> Result<Option<(ensemble::EnsembleRun, usize)>, JobError> {
    plan.ensemble
        .as_ref()
        .map(|e| ensemble::run_ensemble(plan, e, inputs, approach))
        .transpose()
}

/// The nominal run's measured summary replaced by the ensemble's.
fn with_ensemble(
    measured: &mut Option<measure::MeasuredRun>,
    ensemble: Option<&(ensemble::EnsembleRun, usize)>,
) {
    if let (Some(m), Some((run, saturated))) = (measured.as_mut(), ensemble) {
        m.summary = run.measured_summary(&m.summary, (*saturated).max(m.summary.saturated));
    }
}

/// The Poincaré maps of a plan around its steady state.
pub fn maps(
    device: &Device,
    plan: &Plan,
    steady: &SteadyState,
    points: usize,
    progress: impl FnMut(),
) -> Result<(Vec<PoincareMap>, (f64, f64)), JobError> {
    let region = plan
        .analysis
        .poincare_region
        .unwrap_or_else(|| default_region(device, steady));
    // Voltage-driven tips start each map from the steady cycle's tip state.
    let reference = shift_reference(steady);
    let maps = analysis::shifted_maps(
        device,
        reference.as_ref(),
        plan.analysis.poincare_shifts,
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
        Device::Voltage(_) | Device::Bristle(_) => {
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

/// The full reduced-order job of a plan.
pub fn run_rom(plan: &Plan, mut progress: impl FnMut(&str)) -> Result<RomReport, JobError> {
    check_held_on_track(plan)?;
    let (device, input) = device(plan)?;
    progress("steady state");
    // The run from rest is kept until it has settled (κ is measured on
    // it) and is sequential; the sensitivity's perturbed plants need only
    // the nominal inputs, so they run beside it (the same results either
    // way).
    let settled = Approach::Settled {
        threshold: plan.analysis.settling_threshold,
    };
    let (nominal, (perturbed, ensemble)) = rayon::join(
        || steady_metrics(&device, &plan.simulation, settled),
        || {
            rayon::join(
                || perturbed_velocities(plan, input.as_deref()),
                || run_ensemble_of(plan, input.as_deref(), settled),
            )
        },
    );
    let (steady, metrics) = nominal?;
    let ensemble = ensemble?;
    let a = &plan.analysis;
    let (maps, region) = maps(&device, plan, &steady, a.poincare_points, || {
        progress("poincare")
    })?;
    let settling = analysis::settling(
        &steady,
        a.settling_threshold,
        plan.simulation.samples_per_cycle,
    );
    let worst = maps.iter().map(|m| m.contraction).fold(0.0, f64::max);
    let sticking = analysis::sticking_sets(&steady.trajectory, steady.cycle_start, steady.period);
    let sensitivity = sensitivity(plan, &perturbed?, metrics.mean_velocity, &mut progress);
    let mut measured = measure::measure_rom(plan, &steady, metrics.mean_velocity);
    with_ensemble(&mut measured, ensemble.as_ref());
    Ok(RomReport {
        measured,
        ensemble: ensemble.map(|e| e.0),
        bounds: bounds(plan, &device),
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

fn bounds(plan: &Plan, device: &Device) -> Bounds {
    let f = plan.drive.frequency;
    let (mu_k, _) = plan.device.nominal.mechanics.friction();
    match plan.device.kind() {
        DeviceKind::Tripod => Bounds {
            p2p_velocity_max: Some(velocity_oscillation_bound(mu_k, f)),
            p2p_position_max: Some(position_oscillation_bound(mu_k, f)),
            half_period_velocity: None,
        },
        DeviceKind::Stage => Bounds {
            p2p_velocity_max: None,
            p2p_position_max: None,
            half_period_velocity: Some(half_period_velocity(&device.system().contacts[0].tip)),
        },
    }
}

/// The steady v̄ of each of the plan's perturbed plants (± `sensitivity_step`
/// on each sensitivity key), the input held at its nominal value, m/s.
pub fn perturbed_velocities(
    plan: &Plan,
    inputs: Option<&[VoltageInput]>,
) -> Result<Vec<f64>, JobError> {
    // Each perturbed plant is its own steady state: in parallel (the same
    // results in the same order).
    let cases = plan.analysis.sensitivity.as_deref().ok_or_else(|| {
        JobError::Engine(format!(
            "{}: the plan was resolved for steady evaluations only (Plan::resolve_steady): no sensitivity study",
            plan.source.display()
        ))
    })?;
    cases
        .par_iter()
        .map(|case| perturbed_velocity(case, inputs))
        .collect()
}

/// e_ss of each perturbed plant's steady v̄ (`velocities`, in the plan's
/// order) against the nominal one.
pub fn sensitivity(
    plan: &Plan,
    velocities: &[f64],
    nominal_velocity: f64,
    progress: &mut impl FnMut(&str),
) -> Vec<SensitivityEntry> {
    plan.analysis
        .sensitivity
        .iter()
        .flatten()
        .zip(velocities)
        .map(|(case, &mean_velocity)| {
            progress("sensitivity");
            SensitivityEntry {
                key: case.key.clone(),
                change: case.change,
                mean_velocity,
                e_ss: analysis::steady_state_error(mean_velocity, nominal_velocity),
            }
        })
        .collect()
}

/// The steady v̄ of a perturbed plant played the nominal plant's
/// `inputs`, m/s.
fn perturbed_velocity(
    case: &Perturbation,
    inputs: Option<&[VoltageInput]>,
) -> Result<f64, JobError> {
    let device = build_device(&case.plant, inputs)?;
    let (_, m) = steady_metrics(&device, &case.simulation, Approach::Shooting)?;
    Ok(m.mean_velocity)
}

/// The position scan of a plan's `[scan]` section: the plan's drive and
/// its reverse (`backward`, the same scene with `drive.direction` negated;
/// voltage-driven tips: with the inputs for each), their steady cycles, and
/// the scan.
pub fn run_scan(forward: &Plan, backward: &Plan) -> Result<analysis::scanning::Scan, JobError> {
    let spec = forward.scan.ok_or_else(|| {
        JobError::Engine(format!(
            "{}: no [scan] section: position scanning needs scan.y_trans (m)",
            forward.source.display()
        ))
    })?;
    // Voltage-driven tips play the feedforward of each direction's drive.
    let (fwd, _) = device(forward)?;
    let (bwd, _) = device(backward)?;
    let (s_fwd, _) = steady_metrics(&fwd, &forward.simulation, Approach::FromRest)?;
    let (s_bwd, _) = steady_metrics(&bwd, &backward.simulation, Approach::FromRest)?;
    analysis::scanning::scan(
        [&fwd, &bwd],
        [&s_fwd, &s_bwd],
        spec.y_trans,
        spec.legs,
        forward.analysis.settling_threshold,
        forward.simulation.samples_per_cycle,
    )
    .map_err(|e| JobError::Engine(format!("{}: {e}", forward.source.display())))
}
