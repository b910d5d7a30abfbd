//! Scene → voltage inputs: the actuators as a linear plant, the desired tip
//! motions, the steady friction load for `V_friction`, and the feedforward
//! the scene asks for (computed, or read from `voltage.file`), checked
//! against the actuators' input range.

use super::{drive_waveform, stage_params, stepper_params, JobError};
use crate::piezo::feedforward::OptimalSettings;
use crate::piezo::signal::{apply_limits, read_voltage_csv};
use crate::piezo::{
    feedforward, ActuatorPlant, Coupling, FrfTable, LimitReport, Method, SampledSignal, SteadyLoad,
    TipModel,
};
use crate::rom::stage::stage_system;
use crate::rom::stepper::stepper_system;
use crate::rom::tip::{ContinuousInput, InputKind, VoltageInput};
use crate::rom::Device;
use crate::scene::{DeviceKind, InputName, Scene};
use crate::waveform::Waveform;
use std::path::Path;

/// The bimorph leg model of a tripod scene.
pub fn leg_model(scene: &Scene) -> TipModel {
    let l = &scene.tripod.leg;
    TipModel {
        omega: l.omega,
        zeta: l.zeta,
        accel_gain: l.k1,
        force_gain: l.k2,
        voltage_gain: l.k3,
    }
}

/// Stack `i`'s model of a stage scene.
pub fn stack_model(scene: &Scene, i: usize) -> TipModel {
    let s = &scene.stage.stack;
    let omega = s.omega[i];
    TipModel {
        omega,
        zeta: s.zeta,
        accel_gain: 0.0,
        force_gain: s.force_gain,
        // The nominal scene has gain 1; the built plant its mismatch.
        voltage_gain: s.dc_gain * omega * omega * scene.imperfections.gain[i],
    }
}

/// The scene's input method.
pub fn input_name(scene: &Scene) -> InputName {
    match scene.device {
        DeviceKind::Tripod => scene.tripod.input,
        DeviceKind::Stage => scene.stage.input,
    }
}

/// The actuators (one per signal) as a linear plant, with the coupling the
/// scene gives (parameters, or the measured table `voltage.frf`).
pub fn actuator_plant(scene: &Scene, path: &Path) -> Result<ActuatorPlant, JobError> {
    // The design model: the nominal actuators, whatever the plant's
    // imperfections.
    let mut nominal = scene.clone();
    nominal.imperfections = Default::default();
    let scene = &nominal;
    let v = &scene.voltage;
    Ok(match scene.device {
        DeviceKind::Tripod => ActuatorPlant {
            tips: vec![leg_model(scene)],
            coupling: Coupling::None,
        },
        DeviceKind::Stage => ActuatorPlant {
            tips: vec![stack_model(scene, 0), stack_model(scene, 1)],
            coupling: match &v.frf {
                Some(f) => Coupling::Measured(
                    FrfTable::read(&relative_to(path, f)).map_err(file_error("voltage.frf"))?,
                ),
                None if v.coupling == [0.0, 0.0] => Coupling::None,
                None => Coupling::Inertial(v.coupling),
            },
        },
    })
}

fn relative_to(scene_path: &Path, file: &str) -> std::path::PathBuf {
    scene_path.parent().unwrap_or(Path::new(".")).join(file)
}

fn file_error(key: &'static str) -> impl Fn(crate::piezo::signal::SignalFileError) -> JobError {
    move |e| JobError::Engine(format!("{key}: {e}"))
}

/// Desired tip deflection per signal (signal 2 shifted by the phase).
pub fn desired_motion(scene: &Scene) -> Result<Vec<Waveform>, JobError> {
    let drive = drive_waveform(scene)?;
    Ok(match scene.device {
        DeviceKind::Tripod => vec![drive],
        DeviceKind::Stage => vec![drive, drive.with_phase(scene.drive.phase)],
    })
}

/// DAC samples per period: `voltage.dac_rate · T`, rounded.
pub fn dac_samples(scene: &Scene) -> usize {
    (scene.voltage.dac_rate / scene.drive.frequency).round() as usize
}

/// The steady load of the prescribed-tip model over one period, per
/// signal: the tripod's body acceleration and the force on one leg
/// (MODEL §3: `K₂ F/3`); each stack's reaction to the stage's friction.
pub fn steady_loads(scene: &Scene, samples: usize) -> Result<Vec<SteadyLoad>, JobError> {
    let device = match scene.device {
        DeviceKind::Tripod => Device::Prescribed(stepper_system(&stepper_params(scene)?)),
        DeviceKind::Stage => Device::Prescribed(stage_system(&stage_params(scene)?)),
    };
    let period = device.period();
    let cycle = steady_cycle(&device, scene)?;
    let sample = |f: &dyn Fn(f64) -> f64| SampledSignal::sample(period, samples, f);
    Ok(match scene.device {
        DeviceKind::Tripod => vec![SteadyLoad {
            body_accel: sample(&|t| cycle.state(t).a),
            force: sample(&|t| cycle.friction_forces(t)[0] / 3.0),
        }],
        DeviceKind::Stage => (0..2)
            .map(|i| SteadyLoad {
                body_accel: sample(&|_| 0.0),
                force: sample(&|t| -cycle.friction_forces(t)[i]),
            })
            .collect(),
    })
}

/// One steady period of `device` from t = 0 (run from rest to the steady
/// state with the scene's simulation settings).
fn steady_cycle(device: &Device, scene: &Scene) -> Result<crate::rom::Trajectory, JobError> {
    let (s, _) = super::steady_metrics(device, scene, crate::analysis::Approach::Shooting)?;
    Ok(device.simulate(0.0, device.period(), s.velocity(0.0), None)?)
}

/// The voltages a scene plays, one per signal, and how they were made.
#[derive(Clone, Debug)]
pub struct ScenePlan {
    /// The inputs as the ROM plays them.
    pub inputs: Vec<VoltageInput>,
    /// The linear plant the inputs were designed for.
    pub plant: ActuatorPlant,
    /// Desired tip motion per signal.
    pub desired: Vec<Waveform>,
    /// Input-range checks (empty without `voltage.range`).
    pub limits: Vec<LimitReport>,
    /// Optimal inverse: distance of the played period from the exact
    /// periodic solution (pre/post-actuation check).
    pub window_error: Option<f64>,
}

/// The feedforward method for an input name (`None` for `file`).
pub fn method_of(name: InputName) -> Option<Method> {
    match name {
        InputName::Dc => Some(Method::Dc),
        InputName::Inverse => Some(Method::Inverse),
        InputName::InverseFriction => Some(Method::InverseFriction),
        InputName::Optimal => Some(Method::Optimal),
        InputName::Lab => Some(Method::Lab),
        InputName::File => None,
    }
}

/// Compute (or read) the voltages of `scene` with input `name`, from its
/// nominal parameters.
pub fn plan_inputs(scene: &Scene, path: &Path, name: InputName) -> Result<ScenePlan, JobError> {
    let plant = actuator_plant(scene, path)?;
    let desired = desired_motion(scene)?;
    let v = &scene.voltage;
    if v.dac_rate == 0.0 {
        return continuous_plan(scene, name, plant, desired);
    }
    let samples = dac_samples(scene);
    let period = desired[0].period();
    let (mut signals, window_error) = match method_of(name) {
        None => {
            let file = v.file.as_deref().ok_or_else(|| {
                JobError::Engine(format!(
                    "{}: input = \"file\" needs voltage.file (a CSV time_s, v1_V[, v2_V])",
                    path.display()
                ))
            })?;
            let s = read_voltage_csv(&relative_to(path, file), period, plant.size())
                .map_err(file_error("voltage.file"))?;
            (s, None)
        }
        Some(method) => {
            let loads = match method {
                Method::InverseFriction => Some(steady_loads(scene, samples)?),
                _ => None,
            };
            let settings = optimal_settings(scene);
            let f = feedforward(
                method,
                &plant,
                &desired,
                samples,
                loads.as_deref(),
                &settings,
            );
            (f.signals, f.window_error)
        }
    };
    let limits = apply_limits(&mut signals, v.range, v.clip);
    Ok(ScenePlan {
        inputs: signals.into_iter().map(VoltageInput::Sampled).collect(),
        plant,
        desired,
        limits,
        window_error,
    })
}

/// The optimal inverse's settings of a scene.
pub fn optimal_settings(scene: &Scene) -> OptimalSettings {
    let o = &scene.voltage.optimal;
    OptimalSettings {
        q_gain: o.q_gain,
        cutoff: o.cutoff,
        pre_periods: o.pre_periods,
        periods: o.periods,
        post_periods: o.post_periods,
        from_data: scene.voltage.frf.is_some(),
        lab: scene.voltage.lab.clone(),
    }
}

/// `voltage.dac_rate = 0`: the ideal continuous input of MODEL §3 (tripod).
fn continuous_plan(
    scene: &Scene,
    name: InputName,
    plant: ActuatorPlant,
    desired: Vec<Waveform>,
) -> Result<ScenePlan, JobError> {
    let kind = match name {
        InputName::Dc => InputKind::Dc,
        InputName::Inverse => InputKind::Inverse,
        InputName::InverseFriction => InputKind::InverseFriction,
        InputName::Optimal | InputName::Lab | InputName::File => {
            return Err(JobError::Engine(
                "voltage.dac_rate = 0 (continuous input) is available for dc, inverse and inverse+friction only; optimal and file inputs are sampled".into(),
            ))
        }
    };
    let params = stepper_params(scene)?;
    let steady = if kind == InputKind::InverseFriction {
        Some(steady_cycle(
            &Device::Prescribed(stepper_system(&params)),
            scene,
        )?)
    } else {
        None
    };
    let input = ContinuousInput::new(kind, &params, plant.tips[0], steady);
    Ok(ScenePlan {
        inputs: vec![VoltageInput::Continuous(Box::new(input))],
        plant,
        desired,
        limits: Vec::new(),
        window_error: None,
    })
}

/// What `piezostep feedforward` reports next to the CSV.
#[derive(Clone, Debug, serde::Serialize)]
pub struct FeedforwardSummary {
    /// Scene name.
    pub scene: String,
    /// Method (`dc`, `inverse`, `inverse+friction`, `optimal`, `file`).
    pub method: String,
    /// Actual DAC rate `N/T`, Hz.
    pub dac_rate: f64,
    /// Samples per period N.
    pub samples: usize,
    /// Drive period, s.
    pub period: f64,
    /// Where the coupling comes from.
    pub coupling: String,
    /// Input-range checks.
    pub limits: Vec<LimitReport>,
    /// Optimal inverse: played period vs exact periodic solution.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub window_error: Option<f64>,
    /// Per signal: steady `max |y − y_d|` of the unloaded tip (body at
    /// rest), as a fraction of the stroke.
    pub tracking_unloaded: Vec<f64>,
    /// The same under the steady friction load of the prescribed-tip model.
    pub tracking_loaded: Vec<f64>,
    /// `V_DC`'s unloaded tracking error, for reference.
    pub dc_tracking_unloaded: Vec<f64>,
    /// Smallest and largest voltage per signal, V.
    pub voltage_range: Vec<[f64; 2]>,
}

/// The feedforward of a scene with input `name`, sampled at its DAC rate,
/// and its tracking figures.
pub fn feedforward_job(
    scene: &Scene,
    path: &Path,
    name: InputName,
) -> Result<(Vec<SampledSignal>, FeedforwardSummary), JobError> {
    if scene.voltage.dac_rate == 0.0 {
        return Err(JobError::Engine(format!(
            "{}: voltage.dac_rate = 0 (continuous input): the feedforward is written as DAC samples; set voltage.dac_rate > 0 Hz",
            path.display()
        )));
    }
    let plan = plan_inputs(scene, path, name)?;
    let signals: Vec<SampledSignal> = plan
        .inputs
        .iter()
        .filter_map(|i| match i {
            VoltageInput::Sampled(s) => Some(s.clone()),
            VoltageInput::Continuous(_) => None,
        })
        .collect();
    let samples = signals[0].values.len();
    let loads = steady_loads(scene, samples)?;
    let dc = feedforward(
        Method::Dc,
        &plan.plant,
        &plan.desired,
        samples,
        None,
        &optimal_settings(scene),
    );
    let track = |v: &[SampledSignal], l: Option<&[SteadyLoad]>| {
        crate::piezo::feedforward::tracking_error(&plan.plant, v, &plan.desired, l)
    };
    let summary = FeedforwardSummary {
        scene: scene.display_name(path),
        method: serde_json::to_value(name)
            .ok()
            .and_then(|v| v.as_str().map(String::from))
            .unwrap_or_default(),
        dac_rate: samples as f64 / plan.desired[0].period(),
        samples,
        period: plan.desired[0].period(),
        coupling: match (&plan.plant.coupling, &scene.voltage.frf) {
            (Coupling::None, _) => "none".into(),
            (Coupling::Inertial(k), _) => format!("parametric κ12 = {}, κ21 = {}", k[0], k[1]),
            (Coupling::Measured(_), f) => format!("measured {}", f.clone().unwrap_or_default()),
        },
        limits: plan.limits.clone(),
        window_error: plan.window_error,
        tracking_unloaded: track(&signals, None),
        tracking_loaded: track(&signals, Some(&loads)),
        dc_tracking_unloaded: track(&dc.signals, None),
        voltage_range: signals
            .iter()
            .map(|s| {
                let (a, b) = s.range();
                [a, b]
            })
            .collect(),
    };
    Ok((signals, summary))
}

/// The modal model's 2×2 (or 1×1, padded) frequency response from 0 to
/// `f_max` Hz in `rows` rows, as a measured table would hold it.
pub fn model_frf(plant: &ActuatorPlant, f_max: f64, rows: usize) -> FrfTable {
    let zero = rustfft::num_complex::Complex::new(0.0, 0.0);
    let (frequency, g) = (0..rows)
        .map(|k| {
            let f = f_max * k as f64 / (rows - 1) as f64;
            let m = plant.response(2.0 * std::f64::consts::PI * f, false);
            let at = |i: usize, j: usize| {
                if i < m.nrows() && j < m.ncols() {
                    m[(i, j)]
                } else {
                    zero
                }
            };
            (f, [[at(0, 0), at(0, 1)], [at(1, 0), at(1, 1)]])
        })
        .unzip();
    FrfTable { frequency, g }
}
