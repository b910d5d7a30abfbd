//! Plan → voltage inputs: the actuators as a linear plant, the steady
//! friction load for `V_friction`, and the feedforward the plan asks for
//! (computed, or read from `voltage.file`), checked against the actuators'
//! input range.

use super::JobError;
use crate::piezo::signal::{apply_limits, read_voltage_csv};
use crate::piezo::{
    feedforward, ActuatorPlant, Coupling, FrfTable, LimitReport, Method, SampledSignal, SteadyLoad,
};
use crate::plan::{Actuators, CouplingSource, Mechanics, Plan};
use crate::rom::tip::{ContinuousInput, InputKind, VoltageInput};
use crate::rom::Device;
use crate::scene::{DeviceKind, InputName};
use crate::waveform::Waveform;

/// The actuators as a linear plant, with their coupling (parameters, or
/// the measured table `voltage.frf`, read here).
pub fn actuator_plant(actuators: &Actuators) -> Result<ActuatorPlant, JobError> {
    Ok(ActuatorPlant {
        tips: actuators.tips.clone(),
        coupling: match &actuators.coupling {
            CouplingSource::None => Coupling::None,
            CouplingSource::Inertial(k) => Coupling::Inertial(*k),
            CouplingSource::Measured { file, .. } => {
                Coupling::Measured(FrfTable::read(file).map_err(file_error("voltage.frf"))?)
            }
        },
    })
}

fn file_error(key: &'static str) -> impl Fn(crate::piezo::signal::SignalFileError) -> JobError {
    move |e| JobError::Engine(format!("{key}: {e}"))
}

/// The steady load of the nominal prescribed-tip model over one period,
/// per signal: the tripod's body acceleration and the force on one leg
/// (MODEL §3: `K₂ F/3`); each stack's reaction to the stage's friction.
pub fn steady_loads(plan: &Plan, samples: usize) -> Result<Vec<SteadyLoad>, JobError> {
    let mechanics = &plan.device.nominal.mechanics;
    let cycle = nominal_steady_cycle(plan)?;
    let period = plan.period();
    let sample = |f: &dyn Fn(f64) -> f64| SampledSignal::sample(period, samples, f);
    Ok(match mechanics.kind() {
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

/// One steady period from t = 0 of the nominal plant with prescribed tips
/// (the load `V_friction` is designed against), found with the plan's
/// simulation settings.
fn nominal_steady_cycle(plan: &Plan) -> Result<crate::rom::Trajectory, JobError> {
    let device = Device::Prescribed(plan.device.nominal.mechanics.system());
    let (s, _) = super::steady_metrics(
        &device,
        &plan.simulation,
        crate::analysis::Approach::Shooting,
    )?;
    Ok(device.simulate(0.0, device.period(), s.velocity(0.0), None)?)
}

/// The voltages a plan plays, one per signal, and how they were made.
#[derive(Clone, Debug)]
pub struct InputSet {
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

/// Compute (or read) the voltages of `plan` with input `name`, from its
/// nominal plant.
pub fn plan_inputs(plan: &Plan, name: InputName) -> Result<InputSet, JobError> {
    let plant = actuator_plant(&plan.device.nominal.actuators)?;
    let desired = plan.drive.desired.clone();
    let v = &plan.inputs;
    if v.dac_rate == 0.0 {
        return continuous_plan(plan, name, plant, desired);
    }
    let samples = v.samples;
    let period = desired[0].period();
    let (mut signals, window_error) = match method_of(name) {
        None => {
            let file = v.file.as_deref().ok_or_else(|| {
                JobError::Engine(format!(
                    "{}: input = \"file\" needs voltage.file (a CSV time_s, v1_V[, v2_V])",
                    plan.source.display()
                ))
            })?;
            let s =
                read_voltage_csv(file, period, plant.size()).map_err(file_error("voltage.file"))?;
            (s, None)
        }
        Some(method) => {
            let loads = match method {
                Method::InverseFriction => Some(steady_loads(plan, samples)?),
                _ => None,
            };
            let f = feedforward(
                method,
                &plant,
                &desired,
                samples,
                loads.as_deref(),
                &v.optimal,
            );
            (f.signals, f.window_error)
        }
    };
    let limits = apply_limits(&mut signals, v.range, v.clip);
    Ok(InputSet {
        inputs: signals.into_iter().map(VoltageInput::Sampled).collect(),
        plant,
        desired,
        limits,
        window_error,
    })
}

/// `voltage.dac_rate = 0`: the ideal continuous input of MODEL §3 (tripod).
fn continuous_plan(
    plan: &Plan,
    name: InputName,
    plant: ActuatorPlant,
    desired: Vec<Waveform>,
) -> Result<InputSet, JobError> {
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
    let Mechanics::Tripod(params) = plan.device.nominal.mechanics else {
        return Err(JobError::Engine(format!(
            "{}: voltage.dac_rate = 0 (continuous input) is available for the tripod only",
            plan.source.display()
        )));
    };
    let steady = if kind == InputKind::InverseFriction {
        Some(nominal_steady_cycle(plan)?)
    } else {
        None
    };
    let input = ContinuousInput::new(kind, &params, plant.tips[0], steady);
    Ok(InputSet {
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

/// The feedforward of a plan with input `name`, sampled at its DAC rate,
/// and its tracking figures.
pub fn feedforward_job(
    plan: &Plan,
    name: InputName,
) -> Result<(Vec<SampledSignal>, FeedforwardSummary), JobError> {
    if plan.inputs.dac_rate == 0.0 {
        return Err(JobError::Engine(format!(
            "{}: voltage.dac_rate = 0 (continuous input): the feedforward is written as DAC samples; set voltage.dac_rate > 0 Hz",
            plan.source.display()
        )));
    }
    let set = plan_inputs(plan, name)?;
    let signals: Vec<SampledSignal> = set
        .inputs
        .iter()
        .filter_map(|i| match i {
            VoltageInput::Sampled(s) => Some(s.clone()),
            VoltageInput::Continuous(_) => None,
        })
        .collect();
    let samples = signals[0].values.len();
    let loads = steady_loads(plan, samples)?;
    let dc = feedforward(
        Method::Dc,
        &set.plant,
        &set.desired,
        samples,
        None,
        &plan.inputs.optimal,
    );
    let track = |v: &[SampledSignal], l: Option<&[SteadyLoad]>| {
        crate::piezo::feedforward::tracking_error(&set.plant, v, &set.desired, l)
    };
    let summary = FeedforwardSummary {
        scene: plan.name.clone(),
        method: serde_json::to_value(name)
            .ok()
            .and_then(|v| v.as_str().map(String::from))
            .unwrap_or_default(),
        dac_rate: samples as f64 / set.desired[0].period(),
        samples,
        period: set.desired[0].period(),
        coupling: match (&set.plant.coupling, &plan.inputs.frf_name) {
            (Coupling::None, _) => "none".into(),
            (Coupling::Inertial(k), _) => format!("parametric κ12 = {}, κ21 = {}", k[0], k[1]),
            (Coupling::Measured(_), f) => format!("measured {}", f.clone().unwrap_or_default()),
        },
        limits: set.limits.clone(),
        window_error: set.window_error,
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
