//! Plan → closed loop on the reduced-order model: the device replayed one
//! drive cycle at a time under the controller's amplitude
//! ([`RomPlant`]), the nominal plant's v̄(u) map the feedforward inverts,
//! and the velocity-control job with its step-map stability.

use super::{build_device, voltage, JobError};
use crate::analysis::Approach;
use crate::control::chain::SensorChain;
use crate::control::closed_loop::{self, Clock, LoopRecord};
use crate::control::step_map::{observed_decay, Multipliers, StepMap};
use crate::control::velocity::{AmplitudeMap, VelocityGains, VelocityPi};
use crate::control::{Command, Controller, CyclePlant, MapPlant, Mode, PlantError};
use crate::engine::plant::{EnginePlant, Interval, Program};
use crate::piezo::SampledSignal;
use crate::plan::{Mechanics, Plan, Plant};
use crate::rom::dynamic::ContactTip;
use crate::rom::tip::VoltageInput;
use crate::rom::{BodyState, Device};
use nalgebra::DVector;
use rayon::prelude::*;
use serde::Serialize;

/// The reduced-order device of a plant, replayed cycle by cycle under a
/// commanded amplitude scale `u` (see [`crate::control`]): prescribed tips
/// follow the scaled waveform; voltage-driven tips play the feedforward
/// for the desired motion scaled by `u` ([`DriveTable`]), shifted so that
/// every cycle starts at the same voltage. The body's velocity and
/// position and the modal tips' states carry over from cycle to cycle.
#[derive(Clone, Debug)]
pub struct RomPlant {
    plant: Plant,
    inputs: Option<DriveTable>,
    period: f64,
    /// The device of the last stepping amplitude and start voltages played.
    device: Option<(f64, Vec<f64>, Device)>,
    velocity: f64,
    tips: Vec<BodyState>,
    position: f64,
    /// Each signal's voltage now (voltage-driven tips), V.
    volts: Vec<f64>,
    /// Each signal's voltage at the run's start, V.
    volts_start: Vec<f64>,
    /// Each signal's nominal static gain, m/V, signed so that a positive
    /// voltage change carries the body forward (stacks: +K_DC; the
    /// tripod's body-carried legs: −K_DC).
    carry_gain: Vec<f64>,
    /// Whether the voltages are part of [`MapPlant::state`] (a loop that
    /// scans; a stepping loop keeps them fixed, a neutral direction).
    track_offset: bool,
    scale: Vec<f64>,
}

impl RomPlant {
    /// `plant` (as built, or the nominal one) playing the plan's
    /// feedforward, at rest at position 0 under the voltage at t = 0.
    pub fn new(plan: &Plan, plant: &Plant) -> Result<Self, JobError> {
        if plant.law.law.kind.has_bristles() {
            return Err(JobError::Engine(format!(
                "{}: friction.law = \"{}\": the closed loop runs Coulomb and Stribeck friction (allowed: \"coulomb\", \"stribeck\"); a bristle law's deflections are not carried across cycles yet",
                plan.source.display(),
                plant.law.law.kind.name()
            )));
        }
        let inputs = if plant.voltage_driven() {
            Some(DriveTable::new(plan)?)
        } else {
            None
        };
        let volts_start: Vec<f64> = inputs.as_ref().map_or(Vec::new(), |t| t.start.clone());
        let body_frame = matches!(plant.mechanics, Mechanics::Tripod(_));
        let carry_gain = (0..volts_start.len())
            .map(|i| {
                let k = plan.device.nominal.tip_model(i).dc_gain();
                if body_frame {
                    -k
                } else {
                    k
                }
            })
            .collect();
        let mut p = RomPlant {
            plant: plant.clone(),
            inputs,
            period: plan.period(),
            device: None,
            velocity: 0.0,
            tips: Vec::new(),
            position: 0.0,
            volts: volts_start.clone(),
            volts_start,
            carry_gain,
            track_offset: false,
            scale: Vec::new(),
        };
        let device = p.device_for(1.0)?;
        let system = device.system();
        let (lo, hi) = system.tip_velocity_range();
        let v_scale = (hi - lo).max(f64::MIN_POSITIVE);
        let y_scale = system.peak_tip_amplitude().max(f64::MIN_POSITIVE);
        p.tips = match device.modal() {
            Some(m) => m.rest_tips(0.0),
            None => Vec::new(),
        };
        p.scale = std::iter::once(v_scale)
            .chain(p.tips.iter().flat_map(|_| [y_scale, v_scale]))
            .chain(p.carry_gain.iter().map(|k| y_scale / k.abs()))
            .collect();
        p.device = Some((1.0, p.volts.clone(), device));
        Ok(p)
    }

    /// The change of [`MapPlant::state`] that moves the actuators'
    /// deflection by one metre of body motion with the body held: each
    /// modal tip's deflection by ±1 m (its frame's sign), each voltage by
    /// 1 m over its carry gain (with [`RomPlant::tracking_offset`]).
    pub fn actuator_shift(&self) -> Vec<f64> {
        let body_frame = matches!(self.plant.mechanics, Mechanics::Tripod(_));
        let sign = if body_frame { -1.0 } else { 1.0 };
        let volts: &[f64] = if self.track_offset {
            &self.carry_gain
        } else {
            &[]
        };
        std::iter::once(0.0)
            .chain(self.tips.iter().flat_map(|_| [sign, 0.0]))
            .chain(volts.iter().map(|k| 1.0 / k))
            .collect()
    }

    /// The second neutral direction of a body stuck to several actuators
    /// on the base (the stage's stacks), in [`MapPlant::state`]'s layout:
    /// a self-equilibrated change of their static deflections,
    /// `Σ ω_i² δy_i = 0` (each stack's static force is `ω_i² y_i / K_f`
    /// less its drive, so the stage feels no net force), which nothing
    /// restores while they all stick: the internal preload between two
    /// stuck stacks is wherever the past left it. Its multiplier is 1 by
    /// construction. `None` for one actuator or the tripod's legs.
    pub fn internal_shift(&self) -> Option<Vec<f64>> {
        let body_frame = matches!(self.plant.mechanics, Mechanics::Tripod(_));
        if body_frame || self.tips.len() < 2 {
            return None;
        }
        let w2: Vec<f64> = (0..self.tips.len())
            .map(|i| self.plant.tip_model(i).omega.powi(2))
            .collect();
        let mut tips = vec![0.0; 2 * self.tips.len()];
        tips[0] = w2[1];
        tips[2] = -w2[0];
        let volts = if self.track_offset {
            self.carry_gain.len()
        } else {
            0
        };
        let scale = w2[0].max(w2[1]);
        Some(
            std::iter::once(0.0)
                .chain(tips.iter().map(|t| t / scale))
                .chain(std::iter::repeat_n(0.0, volts))
                .collect(),
        )
    }

    /// The same plant with its voltages in its state (a loop that scans).
    pub fn tracking_offset(mut self) -> Self {
        self.track_offset = true;
        self
    }

    /// The device of a ramp of every signal from its voltage now to
    /// `target` V over `duration` s: the tips driven by the ramp through
    /// the amplifier's output limits only (a slow ramp: the slew limit
    /// does not bind; hysteresis and the stacks' cross coupling, designed
    /// for the periodic drive, are left out while scanning).
    fn ramp_device(&self, target: &[f64], duration: f64) -> Result<Device, JobError> {
        let mut plant = self.plant.clone();
        plant.playback = crate::plan::Playback {
            amplifier_limit: plant.playback.amplifier_limit,
            ..Default::default()
        };
        plant.actuators.coupling = crate::plan::CouplingSource::None;
        let inputs: Vec<VoltageInput> = self
            .volts
            .iter()
            .zip(target)
            .map(|(&a, &b)| {
                VoltageInput::Sampled(SampledSignal {
                    period: 2.0 * duration,
                    values: vec![a, b],
                })
            })
            .collect();
        build_device(&plant, Some(&inputs))
    }

    /// The device playing amplitude scale `u` from the run's start
    /// voltages.
    pub fn device_for(&self, u: f64) -> Result<Device, JobError> {
        self.device_from(u, &self.volts_start)
    }

    /// The device playing amplitude scale `u`, each cycle starting at the
    /// voltages `volts`.
    fn device_from(&self, u: f64, volts: &[f64]) -> Result<Device, JobError> {
        let mut plant = self.plant.clone();
        // Prescribed waveforms start their cycles where the voltages do.
        let phase = self.inputs.as_ref().map_or(0.0, DriveTable::phase);
        match &mut plant.mechanics {
            Mechanics::Tripod(p) => {
                p.drive = p.drive.scaled(u).with_phase(p.drive.phase() + phase);
            }
            Mechanics::Stage(p) => {
                p.drive = p.drive.scaled(u).with_phase(p.drive.phase() + phase);
                p.phase = (p.phase + phase).rem_euclid(1.0);
            }
        }
        let inputs: Option<Vec<VoltageInput>> = self.inputs.as_ref().map(|t| {
            t.at(u, volts)
                .into_iter()
                .map(VoltageInput::Sampled)
                .collect()
        });
        build_device(&plant, inputs.as_deref())
    }

    /// The steady open-loop mean velocity at amplitude scale `u`, m/s.
    pub fn steady_velocity(&self, plan: &Plan, u: f64) -> Result<f64, JobError> {
        let device = self.device_for(u)?;
        let (_, m) = super::steady_metrics(&device, &plan.simulation, Approach::Shooting)?;
        Ok(m.mean_velocity)
    }

    fn device_at(&mut self, u: f64) -> Result<&Device, JobError> {
        if self
            .device
            .as_ref()
            .is_none_or(|(a, v, _)| *a != u || *v != self.volts)
        {
            self.device = Some((u, self.volts.clone(), self.device_from(u, &self.volts)?));
        }
        Ok(&self.device.as_ref().expect("just set").2)
    }
}

impl CyclePlant for RomPlant {
    fn period(&self) -> f64 {
        self.period
    }

    fn cycle(&mut self, command: &Command, times: &[f64]) -> Result<Vec<f64>, PlantError> {
        let (v, y0) = (self.velocity, self.position);
        let tips = self.tips.clone();
        let err = |e: JobError| PlantError(e.to_string());
        let (length, ramp);
        let device = if command.mode == Mode::Step {
            length = self.period;
            ramp = None;
            self.device_at(command.amplitude).map_err(err)?
        } else {
            length = command.duration;
            let target: Vec<f64> = self
                .volts_start
                .iter()
                .zip(&self.carry_gain)
                .map(|(v0, k)| v0 + command.offset / k)
                .collect();
            ramp = Some((self.ramp_device(&target, length).map_err(err)?, target));
            &ramp.as_ref().expect("just set").0
        };
        let tr = match device {
            Device::Voltage(m) => m.simulate(0.0, length, v, &tips),
            other => other.simulate(0.0, length, v, None),
        }
        .map_err(|e| PlantError(format!("simulation failed: {e}")))?;
        let end = tr.state(length);
        let modal: Vec<bool> = match device.modal() {
            Some(m) => m
                .tips()
                .iter()
                .map(|t| matches!(t, ContactTip::Modal(_)))
                .collect(),
            None => Vec::new(),
        };
        if let Some(t) = tr.tip_states(length) {
            self.tips = t;
        }
        // Prescribed tips restart on their waveform: nothing to carry.
        for (tip, is_modal) in self.tips.iter_mut().zip(modal) {
            if !is_modal {
                *tip = BodyState::default();
            }
        }
        if let Some((_, target)) = ramp {
            self.volts = target;
        }
        self.velocity = end.v;
        self.position = y0 + end.y;
        Ok(times.iter().map(|&s| y0 + tr.state(s).y).collect())
    }

    fn offset(&self) -> f64 {
        self.volts
            .first()
            .zip(self.volts_start.first())
            .map_or(0.0, |(v, v0)| (v - v0) * self.carry_gain[0])
    }

    fn can_scan(&self) -> bool {
        self.inputs.is_some()
    }

    fn position(&self) -> f64 {
        self.position
    }
}

impl MapPlant for RomPlant {
    fn state(&self) -> Vec<f64> {
        let volts = if self.track_offset {
            &self.volts[..]
        } else {
            &[]
        };
        std::iter::once(self.velocity)
            .chain(self.tips.iter().flat_map(|t| [t.y, t.v]))
            .chain(volts.iter().copied())
            .collect()
    }

    fn set_state(&mut self, state: &[f64], position: f64) {
        self.velocity = state[0];
        let n = self.tips.len();
        for (k, t) in self.tips.iter_mut().enumerate() {
            t.y = state[1 + 2 * k];
            t.v = state[2 + 2 * k];
        }
        if self.track_offset {
            self.volts.copy_from_slice(&state[1 + 2 * n..]);
        }
        self.position = position;
    }

    fn state_scale(&self) -> Vec<f64> {
        let n = 1 + 2 * self.tips.len();
        let keep = if self.track_offset {
            self.scale.len()
        } else {
            n
        };
        self.scale[..keep].to_vec()
    }
}

/// The voltages a voltage-driven plant plays at each commanded amplitude
/// scale `u`: the plan's feedforward for the desired motion scaled by `u`.
/// Every method but `inverse+friction` is linear in the desired motion, so
/// one period scaled by `u` is exact. `inverse+friction` adds `V_friction`,
/// designed from the nominal model's steady friction load at the amplitude,
/// which is not linear in it: the table holds the feedforward designed at
/// each `control.map` amplitude (as a drive stores a waveform per
/// amplitude), and `u` between two of them interpolates linearly (beyond
/// the ends, extrapolates from the last two). Each cycle's voltage is then
/// shifted to start at the scene's own drive's `V(0)`, so that a change of
/// `u` at a cycle boundary leaves the voltage continuous.
#[derive(Clone, Debug)]
pub struct DriveTable {
    /// Amplitude scales, ascending (one entry: linear in `u`).
    amplitude: Vec<f64>,
    /// The signals at each.
    signals: Vec<Vec<SampledSignal>>,
    /// Each signal's voltage at the start of a cycle, V.
    pub start: Vec<f64>,
    /// Where a cycle starts in the scene's own period, periods.
    phase: f64,
}

/// The first sample at which `s` rises through its mean (0 for a constant
/// signal).
fn mean_crossing(s: &SampledSignal) -> usize {
    let n = s.values.len();
    let mean = s.values.iter().sum::<f64>() / n as f64;
    (0..n)
        .find(|&j| s.values[(j + n - 1) % n] < mean && s.values[j] >= mean)
        .unwrap_or(0)
}

impl DriveTable {
    /// The table of `plan`'s feedforward (its `voltage.input` method).
    pub fn new(plan: &Plan) -> Result<Self, JobError> {
        let method = plan.inputs.method;
        let at = |u: f64| -> Result<Vec<SampledSignal>, JobError> {
            let mut edited = plan.clone();
            edited.drive.desired = plan.drive.desired.iter().map(|w| w.scaled(u)).collect();
            match &mut edited.device.nominal.mechanics {
                Mechanics::Tripod(p) => p.drive = p.drive.scaled(u),
                Mechanics::Stage(p) => p.drive = p.drive.scaled(u),
            }
            let set = voltage::plan_inputs(&edited, method)?;
            set.inputs
                .into_iter()
                .map(|i| match i {
                    VoltageInput::Sampled(s) => Ok(s),
                    VoltageInput::Continuous(_) => Err(JobError::Engine(format!(
                        "{}: voltage.dac_rate = 0 (continuous input): the closed loop plays DAC samples; set voltage.dac_rate > 0 Hz",
                        plan.source.display()
                    ))),
                })
                .collect()
        };
        let one = at(1.0)?;
        // Cycles start where signal 1 rises through its mean: there every
        // signal is near its own mean (the stage's second signal, half a
        // period later, falls through it), so a cycle at any amplitude, of
        // either sign, spans the voltages about the deflection it starts
        // at. (Started at the stroke's top, the reversed drive of the lab
        // stage ran 26 … 52 V, all of it beyond the amplifier's 20 V.)
        let shift = mean_crossing(&one[0]);
        let rotate = |signals: Vec<SampledSignal>| -> Vec<SampledSignal> {
            signals
                .into_iter()
                .map(|s| {
                    let n = s.values.len();
                    SampledSignal {
                        period: s.period,
                        values: (0..n).map(|j| s.values[(j + shift) % n]).collect(),
                    }
                })
                .collect()
        };
        let one = rotate(one);
        let start = one.iter().map(|s| s.values[0]).collect();
        let (amplitude, signals) = if method == crate::scene::InputName::InverseFriction {
            // Both directions: a position loop steps back as well.
            let mut grid: Vec<f64> = plan.control.map.iter().flat_map(|&u| [u, -u]).collect();
            grid.sort_by(f64::total_cmp);
            grid.dedup();
            let signals = grid
                .par_iter()
                .map(|&u| at(u).map(rotate))
                .collect::<Result<Vec<_>, JobError>>()?;
            (grid, signals)
        } else {
            (vec![1.0], vec![one])
        };
        let n = signals[0][0].values.len();
        Ok(DriveTable {
            amplitude,
            signals,
            start,
            phase: shift as f64 / n as f64,
        })
    }

    /// Where the cycles start in the scene's own period, periods (the
    /// mechanics' prescribed waveforms are advanced by it too).
    pub fn phase(&self) -> f64 {
        self.phase
    }

    /// The signals at amplitude scale `u`, each starting at `start` V
    /// (one per signal; the scene's own drive starts at [`Self::start`]).
    pub fn at(&self, u: f64, start: &[f64]) -> Vec<SampledSignal> {
        let mix = self.weights(u);
        (0..self.start.len())
            .map(|i| {
                let len = self.signals[0][i].values.len();
                let mut values: Vec<f64> = (0..len)
                    .map(|j| {
                        mix.iter()
                            .map(|&(k, w)| w * self.signals[k][i].values[j])
                            .sum()
                    })
                    .collect();
                let shift = start[i] - values[0];
                values.iter_mut().for_each(|v| *v += shift);
                SampledSignal {
                    period: self.signals[0][i].period,
                    values,
                }
            })
            .collect()
    }
}

impl DriveTable {
    /// The entries `u` is interpolated from, with their weights: within
    /// the entries of `u`'s sign, linearly between the two about it,
    /// beyond the largest extrapolated from the last two, and below the
    /// smallest the smallest scaled by `u / u_min` (a feedforward is never
    /// mixed with the reversed drive's).
    fn weights(&self, u: f64) -> Vec<(usize, f64)> {
        let n = self.amplitude.len();
        if n == 1 {
            return vec![(0, u / self.amplitude[0])];
        }
        let side: Vec<usize> = (0..n)
            .filter(|&k| (self.amplitude[k] >= 0.0) == (u >= 0.0) && self.amplitude[k] != 0.0)
            .collect();
        // By magnitude, ascending.
        let mut side = side;
        side.sort_by(|&a, &b| self.amplitude[a].abs().total_cmp(&self.amplitude[b].abs()));
        match side.len() {
            0 => {
                // No entry of this sign: the nearest entry scaled.
                let k = (0..n)
                    .max_by(|&a, &b| self.amplitude[a].abs().total_cmp(&self.amplitude[b].abs()))
                    .unwrap_or(0);
                vec![(k, u / self.amplitude[k])]
            }
            1 => vec![(side[0], u / self.amplitude[side[0]])],
            m => {
                let a = u.abs();
                let mag = |k: usize| self.amplitude[side[k]].abs();
                if a <= mag(0) {
                    return vec![(side[0], u / self.amplitude[side[0]])];
                }
                let j = (1..m).find(|&j| a <= mag(j)).unwrap_or(m - 1);
                let w = (a - mag(j - 1)) / (mag(j) - mag(j - 1));
                vec![(side[j - 1], 1.0 - w), (side[j], w)]
            }
        }
    }
}

/// The nominal plant's open-loop v̄ at each of the plan's
/// `control.map` amplitude scales (in parallel).
pub fn amplitude_map(plan: &Plan) -> Result<AmplitudeMap, JobError> {
    signed_map(plan, 1.0)
}

/// [`amplitude_map`] at the amplitudes `sign × control.map` (−1: the
/// reversed drive's map, v̄ < 0).
pub fn signed_map(plan: &Plan, sign: f64) -> Result<AmplitudeMap, JobError> {
    let nominal = RomPlant::new(plan, &plan.device.nominal)?;
    let points = plan
        .control
        .map
        .par_iter()
        .map(|&u| Ok((sign * u, nominal.steady_velocity(plan, sign * u)?)))
        .collect::<Result<Vec<_>, JobError>>()?;
    Ok(AmplitudeMap::new(points))
}

/// The velocity controller of a plan for `target` m/s: the nominal
/// plant's inverse as feedforward (the map's bracket refined on the
/// nominal plant itself, [`refine_inverse`]), the map's slope there, the
/// plan's gains. Returns the controller and the refined inverse.
pub fn velocity_controller(
    plan: &Plan,
    map: &AmplitudeMap,
    target: f64,
) -> Result<(VelocityPi, Inverse), JobError> {
    let c = &plan.control;
    let Some((_, slope)) = map.inverse(target) else {
        let (lo, hi) = map.range();
        return Err(JobError::Engine(format!(
            "{}: velocity {target:e} m/s is outside the nominal plant's open-loop map over control.map, {lo:.4e} … {hi:.4e} m/s (on its increasing branch): command a velocity inside it, or widen control.map",
            plan.source.display()
        )));
    };
    let inverse = refine_inverse(plan, map, target)?;
    let controller = VelocityPi::new(
        target,
        plan.period(),
        inverse.amplitude,
        slope,
        VelocityGains {
            kp: c.kp,
            ki: c.ki,
            limit: c.amplitude_limit,
        },
    );
    Ok((controller, inverse))
}

/// The nominal plant's inverse at one velocity.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct Inverse {
    /// Amplitude scale.
    pub amplitude: f64,
    /// The nominal plant's steady v̄ there (from rest), m/s.
    pub velocity: f64,
    /// Steady solves the refinement took.
    pub evaluations: usize,
}

/// The amplitude at which the nominal plant's steady v̄ from rest is
/// `target`: the map's bracketing grid points refined by the Illinois
/// false-position method to 1e-6 of `target` (at most 40 steady solves).
/// Where v̄(u) jumps across the target inside the bracket (coexisting
/// orbits), no amplitude reaches it: the closest end is returned, and its
/// velocity says how far off it is.
pub fn refine_inverse(plan: &Plan, map: &AmplitudeMap, target: f64) -> Result<Inverse, JobError> {
    let nominal = RomPlant::new(plan, &plan.device.nominal)?;
    let b = map.branch();
    let (u, w) = (&map.amplitude[b.clone()], &map.velocity[b]);
    let k = w.partition_point(|&x| x <= target).clamp(1, w.len() - 1);
    let (mut a, mut fa) = (u[k - 1], w[k - 1] - target);
    let (mut c, mut fc) = (u[k], w[k] - target);
    let mut evaluations = 0;
    let (mut side, mut best) = (
        0i8,
        if fa.abs() < fc.abs() {
            (a, fa)
        } else {
            (c, fc)
        },
    );
    while evaluations < 40 && best.1.abs() > 1e-6 * target.abs() && (c - a).abs() > 1e-12 {
        let m = (a * fc - c * fa) / (fc - fa);
        let fm = nominal.steady_velocity(plan, m)? - target;
        evaluations += 1;
        if fm.abs() < best.1.abs() {
            best = (m, fm);
        }
        if fm.signum() == fc.signum() {
            (c, fc) = (m, fm);
            if side == -1 {
                fa *= 0.5;
            }
            side = -1;
        } else {
            (a, fa) = (m, fm);
            if side == 1 {
                fc *= 0.5;
            }
            side = 1;
        }
    }
    Ok(Inverse {
        amplitude: best.0,
        velocity: best.1 + target,
        evaluations,
    })
}

/// The stability of a closed loop from its step map.
#[derive(Clone, Debug, Serialize)]
pub struct Stability {
    /// Spectral radius of the step map's Jacobian at the fixed point.
    pub spectral_radius: f64,
    /// Every multiplier, `[re, im]`, largest first.
    pub multipliers: Vec<[f64; 2]>,
    /// The decay per cycle of a perturbation on the nonlinear loop.
    pub observed_decay: f64,
    /// Newton's residual at the fixed point (scaled).
    pub fixed_point_residual: f64,
}

/// The noise-free loop (ideal chain, the plan's delay) run for `cycles`
/// cycles from the plant's state, and its step map's fixed point there.
#[derive(Clone, Debug)]
pub struct Settled {
    plant: RomPlant,
    chain: SensorChain,
    clock: Clock,
    fixed: DVector<f64>,
    residual: f64,
    /// The neutral directions' plant and controller parts.
    neutral: Vec<(Vec<f64>, Vec<f64>)>,
    /// The perturbation of the observed decay, a fraction of each scale.
    epsilon: f64,
}

impl Settled {
    /// Run `controller` on `plant` for `cycles` cycles, then find the fixed
    /// point by Newton's method from where the run ended.
    pub fn new(
        plan: &Plan,
        plant: &RomPlant,
        controller: &dyn ControllerClone,
        cycles: usize,
    ) -> Result<Self, JobError> {
        let mut plant = plant.clone();
        let mut c = controller.clone_box();
        let mut chain = SensorChain::new(None, 0, plan.control.delay, plant.position());
        let rec = closed_loop::run(&mut plant, c.as_mut(), &mut chain, cycles, |_| {})
            .map_err(control_error)?;
        let clock = Clock {
            cycle: cycles,
            time: rec.end_time(),
        };
        Settled::at(plant, chain, c.as_mut(), clock, Vec::new())
    }

    /// The fixed point of the loop as it stands (`controller` in the
    /// state that ran it), by Newton's method.
    /// With `neutral` directions (plant and controller parts), the map is
    /// taken modulo them ([`StepMap::with_neutral`]) and perturbed by
    /// 1e-6 of each scale (a scan loop's rate limit is a few nm per
    /// sample); else by 1e-4.
    pub fn at(
        plant: RomPlant,
        chain: SensorChain,
        controller: &mut dyn Controller,
        clock: Clock,
        neutral: Vec<(Vec<f64>, Vec<f64>)>,
    ) -> Result<Self, JobError> {
        let (mut p, mut q) = (plant.clone(), chain.clone());
        let mut map = StepMap::new(&mut p, controller, &mut q, clock);
        for (a, b) in &neutral {
            map = map.with_neutral_parts(a, b);
        }
        let x = map.current();
        let (fixed, residual) = map.fixed_point(&x, 1e-12).map_err(control_error)?;
        Ok(Settled {
            plant,
            chain,
            clock,
            fixed,
            residual,
            epsilon: if neutral.is_empty() { 1e-4 } else { 1e-6 },
            neutral,
        })
    }

    fn map<'a>(
        &self,
        p: &'a mut RomPlant,
        q: &'a mut SensorChain,
        c: &'a mut dyn Controller,
    ) -> StepMap<'a> {
        self.map_with(p, q, c, 1e-6)
    }

    fn map_with<'a>(
        &self,
        p: &'a mut RomPlant,
        q: &'a mut SensorChain,
        c: &'a mut dyn Controller,
        fd_step: f64,
    ) -> StepMap<'a> {
        let map = StepMap::new(p, c, q, self.clock).with_fd_step(fd_step);
        self.neutral
            .iter()
            .fold(map, |m, (a, b)| m.with_neutral_parts(a, b))
    }

    /// The step map's multipliers at the fixed point for `controller` (the
    /// same law with any gains: the fixed point does not depend on them).
    pub fn multipliers(&self, controller: &dyn ControllerClone) -> Result<Multipliers, JobError> {
        let (mut p, mut q, mut c) = (
            self.plant.clone(),
            self.chain.clone(),
            controller.clone_box(),
        );
        let mut map = self.map(&mut p, &mut q, c.as_mut());
        map.multipliers(&self.fixed).map_err(control_error)
    }

    /// The observed decay per cycle of a perturbation of 1e-4 of each
    /// component's scale, over `cycles` cycles of the nonlinear loop, and
    /// the scaled distances.
    pub fn decay(
        &self,
        controller: &dyn ControllerClone,
        cycles: usize,
    ) -> Result<(f64, Vec<f64>), JobError> {
        let (mut p, mut q, mut c) = (
            self.plant.clone(),
            self.chain.clone(),
            controller.clone_box(),
        );
        let mut map = self.map(&mut p, &mut q, c.as_mut());
        observed_decay(&mut map, &self.fixed, self.epsilon, cycles, 10).map_err(control_error)
    }

    /// The stability of `controller` at the fixed point. Refused where the
    /// map is not smooth there: the spectral radius from difference steps
    /// of 1e-6 and 1e-5 of the scales must agree to 1e-3.
    pub fn stability(&self, controller: &dyn ControllerClone) -> Result<Stability, JobError> {
        let m = self.multipliers(controller)?;
        let coarse = {
            let (mut p, mut q, mut c) = (
                self.plant.clone(),
                self.chain.clone(),
                controller.clone_box(),
            );
            let mut map = self.map_with(&mut p, &mut q, c.as_mut(), 1e-5);
            map.multipliers(&self.fixed).map_err(control_error)?
        };
        let (a, b) = (m.spectral_radius, coarse.spectral_radius);
        if (a - b).abs() > 1e-3 * a.max(b) {
            return Err(JobError::Control(format!(
                "the step map is not smooth at the fixed point (spectral radius {a:.4} from difference steps of 1e-6 of the scales, {b:.4} from 1e-5): the orbit sits on a stick/slip boundary, where a linear multiplier does not exist"
            )));
        }
        let (decay, _) = self.decay(controller, 400)?;
        Ok(Stability {
            spectral_radius: m.spectral_radius,
            multipliers: m.eigenvalues,
            observed_decay: decay,
            fixed_point_residual: self.residual,
        })
    }
}

/// Where a velocity loop loses stability as its integral gain grows.
#[derive(Clone, Debug, Serialize)]
pub struct CriticalGain {
    /// The integral gain at which the step map's spectral radius reaches
    /// 1 (bisection to 1e-4), dimensionless.
    pub predicted_ki: f64,
    /// How the dominant multiplier leaves the unit circle there: `flip`
    /// (period doubling), `fold` or `torus`.
    pub crossing: String,
    /// The dominant multiplier at `predicted_ki`, `[re, im]`.
    pub multiplier: [f64; 2],
    /// The integral gain at which the simulated loop's perturbation stops
    /// decaying (bisection to 1 % on 300-cycle runs of the nonlinear loop).
    pub simulated_ki: f64,
    /// Whether the simulated loop at 1.1 × `simulated_ki` alternates from
    /// cycle to cycle (a period-2 orbit about the lost fixed point).
    pub simulated_period_two: bool,
}

/// The critical integral gain of `controller` at the settled point, from
/// the step map and from simulation.
pub fn critical_gain(settled: &Settled, controller: &VelocityPi) -> Result<CriticalGain, JobError> {
    let with_ki = |ki: f64| {
        controller.with_gains(VelocityGains {
            ki,
            ..controller.gains()
        })
    };
    let rho = |ki: f64| -> Result<Multipliers, JobError> { settled.multipliers(&with_ki(ki)) };
    // Bracket: double from the design gain until ρ ≥ 1 (at most 2⁸ ×).
    let (mut lo, mut hi) = (0.0, controller.gains().ki.max(0.05));
    let mut tries = 0;
    while rho(hi)?.spectral_radius < 1.0 {
        (lo, hi) = (hi, 2.0 * hi);
        tries += 1;
        if tries > 8 {
            return Err(JobError::Control(format!(
                "the step map stays stable up to ki = {hi}: no critical gain below it"
            )));
        }
    }
    while hi - lo > 1e-4 * hi {
        let mid = 0.5 * (lo + hi);
        if rho(mid)?.spectral_radius < 1.0 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    let predicted = 0.5 * (lo + hi);
    let at = rho(predicted)?;
    // Simulated: a perturbation grows over 300 cycles above the critical
    // gain, decays below it.
    let grows = |ki: f64| -> Result<bool, JobError> {
        let (_, d) = settled.decay(&with_ki(ki), 300)?;
        let n = d.len();
        let tail = d[n - 20..].iter().sum::<f64>() / 20.0;
        let head = d[10..30].iter().sum::<f64>() / 20.0;
        Ok(tail > head)
    };
    let (mut slo, mut shi) = (0.5 * predicted, 2.0 * predicted);
    if grows(slo)? || !grows(shi)? {
        return Err(JobError::Control(format!(
            "the simulated loop's stability does not change between ki = {slo:.4} and {shi:.4} (predicted critical gain {predicted:.4})"
        )));
    }
    while shi - slo > 0.01 * shi {
        let mid = 0.5 * (slo + shi);
        if grows(mid)? {
            shi = mid;
        } else {
            slo = mid;
        }
    }
    let simulated = 0.5 * (slo + shi);
    let period_two = {
        let mut p = settled.plant.clone();
        let mut q = settled.chain.clone();
        let mut c: Box<dyn Controller> = Box::new(with_ki(1.1 * simulated));
        let mut map = StepMap::new(&mut p, c.as_mut(), &mut q, settled.clock);
        let scale = DVector::from_column_slice(map.scale());
        let mut x = &settled.fixed + scale * 1e-4;
        let mut v = Vec::new();
        for _ in 0..400 {
            x = map.apply(&x).map_err(control_error)?;
            v.push(x[0]);
        }
        // Period 2: two cycles apart far closer than one apart.
        let n = v.len();
        let one: f64 = (n - 40..n - 1).map(|k| (v[k + 1] - v[k]).abs()).sum();
        let two: f64 = (n - 40..n - 2).map(|k| (v[k + 2] - v[k]).abs()).sum();
        two < 0.1 * one
    };
    Ok(CriticalGain {
        predicted_ki: predicted,
        crossing: at.crossing().into(),
        multiplier: at.eigenvalues[0],
        simulated_ki: simulated,
        simulated_period_two: period_two,
    })
}

/// A controller that can be copied (the stability analysis runs on its
/// own copy).
pub trait ControllerClone: Controller {
    /// A boxed copy.
    fn clone_box(&self) -> Box<dyn Controller>;
}

impl<T: Controller + Clone + 'static> ControllerClone for T {
    fn clone_box(&self) -> Box<dyn Controller> {
        Box::new(self.clone())
    }
}

/// A loop failure as a job error.
pub fn control_error(e: PlantError) -> JobError {
    JobError::Control(e.0)
}

/// Which model a closed loop drives.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum LoopEngine {
    /// The reduced-order model ([`RomPlant`]).
    Rom,
    /// The 3-D engine ([`crate::engine::plant::EnginePlant`]).
    #[serde(rename = "3d")]
    ThreeD,
}

impl LoopEngine {
    /// As reports name it.
    pub fn name(self) -> &'static str {
        match self {
            LoopEngine::Rom => "rom",
            LoopEngine::ThreeD => "3d",
        }
    }
}

/// The voltages the 3-D engine plays in a closed loop, from the ROM
/// plant's drive table (the same commands give the same voltages): a step
/// cycle through the amplifier as built ([`super::actual_inputs`]); a ramp
/// of the deflection clipped by the amplifier's output limits.
fn engine_program(plan: &Plan, rom: &RomPlant) -> Result<Program, JobError> {
    let Some(table) = rom.inputs.clone() else {
        return Err(JobError::Engine(format!(
            "{}: the closed loop drives the 3-D engine's voltage-driven tips; this scene's reduced-order tips are prescribed (set tripod.tip / stage.tip = \"voltage\")",
            plan.source.display()
        )));
    };
    let playback = plan.device.built.playback;
    let (starts, gains) = (rom.volts_start.clone(), rom.carry_gain.clone());
    // The stacks couple as built, as in the open-loop 3-D run.
    let actual = voltage::actuator_plant(&plan.device.built.actuators)?;
    let coupled = !matches!(actual.coupling, crate::piezo::Coupling::None);
    Ok(std::sync::Arc::new(move |cmd: &Command, volts: &[f64]| {
        if cmd.mode == Mode::Step {
            let inputs: Vec<VoltageInput> = table
                .at(cmd.amplitude, volts)
                .into_iter()
                .map(VoltageInput::Sampled)
                .collect();
            let played: Vec<SampledSignal> = super::actual_inputs(&playback, &inputs)
                .into_iter()
                .filter_map(|i| match i {
                    VoltageInput::Sampled(s) => Some(s),
                    VoltageInput::Continuous(_) => None,
                })
                .collect();
            let cross = coupled.then(|| {
                actual
                    .cross_motion(&played)
                    .into_iter()
                    .map(|[_, velocity]| velocity)
                    .collect()
            });
            return Ok(Interval {
                volts: played,
                cross,
                end: volts.to_vec(),
            });
        }
        let clip = |v: f64| {
            playback
                .amplifier_limit
                .map_or(v, |[lo, hi]| v.clamp(lo, hi))
        };
        let target: Vec<f64> = starts
            .iter()
            .zip(&gains)
            .map(|(v0, k)| v0 + cmd.offset / k)
            .collect();
        let signals = volts
            .iter()
            .zip(&target)
            .map(|(&a, &b)| SampledSignal {
                period: 2.0 * cmd.duration,
                values: vec![clip(a), clip(b)],
            })
            .collect();
        Ok(Interval {
            volts: signals,
            cross: None,
            end: target,
        })
    }))
}

/// What a closed loop's runs are made on: the ROM plant, or the 3-D
/// engine's setup and the voltages the loop plays it.
pub enum PlantSource {
    /// Copies of this ROM plant.
    Rom(Box<RomPlant>),
    /// A fresh, settled engine per run.
    ThreeD {
        /// The engine setup.
        setup: Box<crate::engine::EngineSetup>,
        /// The loop's voltages.
        program: Program,
        /// Each signal's voltage at the start, V.
        volts_start: Vec<f64>,
        /// Signal 0's body displacement per volt, m/V.
        carry_gain: f64,
        /// Drive period, s.
        period: f64,
    },
}

impl PlantSource {
    /// The source for `engine`, from the plan's built ROM plant `rom`.
    pub fn new(plan: &Plan, rom: &RomPlant, engine: LoopEngine) -> Result<Self, JobError> {
        match engine {
            LoopEngine::Rom => Ok(PlantSource::Rom(Box::new(rom.clone()))),
            LoopEngine::ThreeD => {
                let program = engine_program(plan, rom)?;
                let setup = super::engine::engine_setup(plan)?;
                Ok(PlantSource::ThreeD {
                    setup: Box::new(setup),
                    program,
                    volts_start: rom.volts_start.clone(),
                    carry_gain: rom.carry_gain.first().copied().unwrap_or(1.0),
                    period: plan.period(),
                })
            }
        }
    }

    /// A fresh plant: a copy of the ROM plant, or a newly settled engine.
    pub fn fresh(&self) -> Result<Box<dyn CyclePlant + Send + '_>, JobError> {
        Ok(match self {
            PlantSource::Rom(p) => Box::new(p.as_ref().clone()),
            PlantSource::ThreeD {
                setup,
                program,
                volts_start,
                carry_gain,
                period,
            } => Box::new(
                EnginePlant::new(
                    setup,
                    *period,
                    volts_start.clone(),
                    *carry_gain,
                    program.clone(),
                )
                .map_err(control_error)?,
            ),
        })
    }

    /// `seeds` runs (at least one) of copies of `controller`, in
    /// parallel, run i on the plan's chain with sensor seed
    /// `control.seed + i`, each until `stop` or `max` intervals: each
    /// record with the controller as it ended.
    fn seeds<C: Controller + Clone + Sync>(
        &self,
        plan: &Plan,
        controller: &C,
        seeds: usize,
        max: usize,
        stop: impl Fn(&[crate::control::closed_loop::CycleRecord]) -> bool + Sync,
    ) -> Result<Vec<(LoopRecord, C)>, JobError> {
        let c = &plan.control;
        (0..seeds.max(1))
            .into_par_iter()
            .map(|i| {
                let chain =
                    SensorChain::new(plan.instrument.as_ref(), c.seed + i as u64, c.delay, 0.0);
                let mut k = controller.clone();
                let rec = self.run(&mut k, chain, max, &stop)?;
                Ok((rec, k))
            })
            .collect()
    }

    /// Run `controller` from a fresh plant with `chain` until `stop`.
    fn run(
        &self,
        controller: &mut dyn Controller,
        mut chain: SensorChain,
        max: usize,
        stop: impl FnMut(&[crate::control::closed_loop::CycleRecord]) -> bool,
    ) -> Result<LoopRecord, JobError> {
        let mut plant = self.fresh()?;
        closed_loop::run_until(
            plant.as_mut(),
            controller,
            &mut chain,
            Clock::default(),
            max,
            stop,
            |_| {},
        )
        .map_err(control_error)
    }
}

/// What every closed-loop run reports, velocity or position.
#[derive(Clone, Debug, Serialize)]
pub struct LoopSummary {
    /// Scene name.
    pub scene: String,
    /// `"rom"` or `"3d"` (the step map is always the ROM's).
    pub engine: String,
    /// `"velocity"` or `"position"`.
    pub mode: String,
    /// Time in each mode, s (first seed).
    pub mode_time: ModeTime,
    /// The measurement chain in the loop: `ideal`, `sampled` or `video`.
    pub chain: String,
    /// Whether a zero-phase filter of the scene was run causally.
    pub causal_filters: bool,
    /// Sensor samples saturated or clipped (first seed).
    pub saturated: usize,
    /// The noise-free loop's step map (`None` where it is not smooth).
    pub stability: Option<Stability>,
    /// Why the step map is missing, when it is.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub stability_error: Option<String>,
}

impl LoopSummary {
    /// The summary of `plan`'s run `first` in `mode`, with its step map's
    /// outcome.
    fn new(
        plan: &Plan,
        engine: LoopEngine,
        mode: &str,
        first: &LoopRecord,
        stability: Result<Stability, JobError>,
    ) -> Self {
        let (stability, stability_error) = match stability {
            Ok(s) => (Some(s), None),
            Err(e) => (None, Some(e.to_string())),
        };
        LoopSummary {
            scene: plan.name.clone(),
            engine: engine.name().into(),
            mode: mode.into(),
            mode_time: first.mode_time().into(),
            chain: chain_name(plan).into(),
            causal_filters: plan
                .instrument
                .as_ref()
                .is_some_and(|i| i.video.is_none() && i.filters.iter().any(|f| f.zero_phase)),
            saturated: first.saturated,
            stability,
            stability_error,
        }
    }
}

/// `piezostep control --velocity`: what one velocity hold reports.
#[derive(Clone, Debug, Serialize)]
pub struct VelocityReport {
    /// Scene, engine, mode, chain, the step map.
    #[serde(flatten)]
    pub run: LoopSummary,
    /// Commanded mean velocity, m/s.
    pub target_velocity: f64,
    /// Closed-loop mean velocity over the last `control.average_cycles`
    /// cycles (true position), m/s; with seeds, the first seed's.
    pub mean_velocity: f64,
    /// `(mean_velocity − target)/target`.
    pub velocity_error: f64,
    /// The feedforward amplitude scale (the nominal map's inverse).
    pub feedforward_amplitude: f64,
    /// The nominal plant's inverse the feedforward is (its v̄ there).
    pub feedforward: Inverse,
    /// The built plant's open-loop steady v̄ under the feedforward alone,
    /// m/s.
    pub open_loop_velocity: f64,
    /// `(open_loop_velocity − target)/target`.
    pub open_loop_error: f64,
    /// The amplitude the loop ended on.
    pub final_amplitude: f64,
    /// The nominal plant's v̄(u) map.
    pub map: AmplitudeMap,
    /// The controller's gains.
    pub gains: VelocityGains,
    /// Drive cycles run.
    pub cycles: usize,
    /// Where the loop loses stability as ki grows (`--critical-gain`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub critical_gain: Option<CriticalGain>,
    /// Each seed's run (with `--seeds N`, N ≥ 2).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub seeds: Vec<SeedVelocity>,
    /// Largest |velocity_error| over the seeds.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub velocity_error_max: Option<f64>,
}

/// Time in each mode, s.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct ModeTime {
    /// Stepping.
    pub step: f64,
    /// Scanning.
    pub scan: f64,
    /// Holding.
    pub hold: f64,
    /// Forced slips.
    pub slip: f64,
}

impl From<[f64; 4]> for ModeTime {
    fn from(t: [f64; 4]) -> Self {
        ModeTime {
            step: t[0],
            scan: t[1],
            hold: t[2],
            slip: t[3],
        }
    }
}

/// One seed's velocity hold.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct SeedVelocity {
    /// Sensor-noise seed.
    pub seed: u64,
    /// Closed-loop v̄, m/s.
    pub mean_velocity: f64,
    /// `(mean_velocity − target)/target`.
    pub velocity_error: f64,
}

/// A velocity hold at `target` m/s on the plan's ROM: the map, the
/// feedforward, `seeds` closed-loop runs (in parallel; seeds
/// `control.seed + i`), the open-loop comparison and the step map.
/// Returns the report and the first seed's record.
pub fn velocity_job(
    plan: &Plan,
    target: f64,
    seeds: usize,
    critical: bool,
    engine: LoopEngine,
    progress: &(dyn Fn(&str) + Sync),
) -> Result<(VelocityReport, LoopRecord), JobError> {
    progress("open-loop map");
    // A negative command holds on the reversed drive's branch.
    let map = signed_map(plan, if target < 0.0 { -1.0 } else { 1.0 })?;
    let (controller, inverse) = velocity_controller(plan, &map, target)?;
    let plant = RomPlant::new(plan, &plan.device.built)?;
    progress("closed loop");
    let c = &plan.control;
    let source = PlantSource::new(plan, &plant, engine)?;
    let runs: Vec<LoopRecord> = source
        .seeds(plan, &controller, seeds, c.cycles, |_| false)?
        .into_iter()
        .map(|(rec, _)| rec)
        .collect();
    progress("open loop, step map");
    let ff = controller.feedforward();
    let (open, stability) = rayon::join(
        || plant.steady_velocity(plan, ff),
        || -> Result<_, JobError> {
            // Long enough that the chain holds its steady count of pending
            // readings (one per period of delay).
            let settle = c.cycles + (c.delay / plan.period()).ceil() as usize + 2;
            let settled = Settled::new(plan, &plant, &controller, settle);
            let stability = settled
                .as_ref()
                .map_err(|e| JobError::Control(e.to_string()));
            let stability = stability.and_then(|s| s.stability(&controller));
            let critical = match (&stability, &settled, critical) {
                (Ok(_), Ok(s), true) => Some(critical_gain(s, &controller)?),
                _ => None,
            };
            Ok((stability, critical))
        },
    );
    let open = open?;
    let (stability, critical_gain) = stability?;
    let relative = |v: f64| (v - target) / target;
    let seed_runs: Vec<SeedVelocity> = runs
        .iter()
        .enumerate()
        .map(|(i, r)| {
            let v = r.mean_velocity(c.average_cycles);
            SeedVelocity {
                seed: c.seed + i as u64,
                mean_velocity: v,
                velocity_error: relative(v),
            }
        })
        .collect();
    let first = runs.into_iter().next().expect("at least one run");
    let v = first.mean_velocity(c.average_cycles);
    let report = VelocityReport {
        run: LoopSummary::new(plan, engine, "velocity", &first, stability),
        target_velocity: target,
        mean_velocity: v,
        velocity_error: relative(v),
        feedforward_amplitude: ff,
        feedforward: inverse,
        open_loop_velocity: open,
        open_loop_error: relative(open),
        final_amplitude: first.cycles.last().map_or(ff, |r| r.amplitude),
        map,
        gains: controller.gains(),
        cycles: c.cycles,
        critical_gain,
        velocity_error_max: (seeds >= 2).then(|| {
            seed_runs
                .iter()
                .map(|s| s.velocity_error.abs())
                .fold(0.0, f64::max)
        }),
        seeds: if seeds >= 2 { seed_runs } else { Vec::new() },
    };
    Ok((report, first))
}

/// Which chain the plan's instrument makes in the loop.
fn chain_name(plan: &Plan) -> &'static str {
    match &plan.instrument {
        Some(i) if i.video.is_some() => "video",
        Some(i) if i.sensor.is_some() && i.adc.is_some() => "sampled",
        _ => "ideal",
    }
}

/// `piezostep control --position`: what one closed-loop move reports.
#[derive(Clone, Debug, Serialize)]
pub struct PositionReport {
    /// Scene, engine, mode, chain, the scan loop's step map at the target.
    #[serde(flatten)]
    pub run: LoopSummary,
    /// Target, m from the start.
    pub target: f64,
    /// The controller's resolved settings.
    pub settings: crate::control::position::PositionSettings,
    /// Mean velocity while stepping (distance stepped over stepping
    /// time), m/s; first seed.
    pub mean_velocity: f64,
    /// True position − target at the end, m; first seed.
    pub final_error: f64,
    /// From the start until the true position stays inside the window to
    /// the end, s (`None`: it never does); first seed.
    pub settle_time: Option<f64>,
    /// Whether the true position is inside the window at the end and has
    /// stayed there at least `hold_time`; first seed.
    pub in_window: bool,
    /// How long the true position has stayed inside the window at the end,
    /// s; first seed.
    pub held_for: f64,
    /// Time the window must be held for `in_window`, s.
    pub hold_time: f64,
    /// RMS of the true position error over the hold intervals, m; first
    /// seed.
    pub hold_error_rms: Option<f64>,
    /// The built plant's open-loop steady v̄ at the scene's own drive
    /// (amplitude 1), m/s.
    pub open_loop_velocity: f64,
    /// The open-loop travel time, |target| over `open_loop_velocity`, s.
    pub open_loop_travel_time: f64,
    /// The measured position at which the following error stopped the
    /// move (first seed).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub fault: Option<f64>,
    /// Each seed's move (with `--seeds N`, N ≥ 2).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub seeds: Vec<SeedMove>,
    /// 95th percentile of the seeds' settle times, s (`None` if one never
    /// settled).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub settle_time_p95: Option<f64>,
    /// Largest |final_error| over the seeds, m.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub final_error_max: Option<f64>,
}

/// One seed's move.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct SeedMove {
    /// Sensor-noise seed.
    pub seed: u64,
    /// Inside the window at the end for at least the hold time.
    pub in_window: bool,
    /// True position − target at the end, m.
    pub final_error: f64,
    /// Settle time, s.
    pub settle_time: Option<f64>,
}

/// How long a settled move must stay in its window (the must-show's
/// 100 ms), s.
pub const HOLD_TIME: f64 = 0.1;

/// The figures of a move's record against `target` and `window`.
#[derive(Clone, Copy, Debug)]
pub struct MoveFigures {
    /// True position − target at the end, m.
    pub final_error: f64,
    /// Settle time, s.
    pub settle_time: Option<f64>,
    /// How long the position has stayed inside at the end, s.
    pub held_for: f64,
    /// RMS error over the hold intervals, m.
    pub hold_error_rms: Option<f64>,
    /// Distance stepped over stepping time, m/s.
    pub step_velocity: f64,
}

impl MoveFigures {
    /// The figures of `record`: the true position at every interval
    /// boundary is tested against the window.
    pub fn of(record: &LoopRecord, target: f64, window: f64) -> Self {
        let end = record.end_time();
        let inside = |y: f64| (y - target).abs() <= window;
        let mut since = inside(record.final_position).then_some(end);
        for c in record.cycles.iter().rev() {
            if inside(c.true_position) && since.is_some() {
                since = Some(c.time);
            } else {
                break;
            }
        }
        let (mut sq, mut th, mut dist, mut ts) = (0.0, 0.0, 0.0, 0.0);
        for c in &record.cycles {
            match c.mode {
                Mode::Hold => {
                    sq += (c.true_position - target).powi(2) * c.duration;
                    th += c.duration;
                }
                Mode::Step => {
                    dist += c.mean_velocity * c.duration;
                    ts += c.duration;
                }
                _ => {}
            }
        }
        MoveFigures {
            final_error: record.final_position - target,
            settle_time: since,
            held_for: since.map_or(0.0, |s| end - s),
            hold_error_rms: (th > 0.0).then(|| (sq / th).sqrt()),
            step_velocity: if ts > 0.0 { dist / ts } else { 0.0 },
        }
    }
}

/// The position controller of a plan for a move to `target` m, its
/// defaults resolved against the nominal maps.
pub fn position_controller(
    plan: &Plan,
    target: f64,
    window: f64,
) -> Result<crate::control::position::PositionController, JobError> {
    use crate::control::position::{Notch, PositionController, PositionSettings};
    let (forward, backward) = rayon::join(|| signed_map(plan, 1.0), || signed_map(plan, -1.0));
    let (forward, backward) = (forward?, backward?);
    let c = &plan.control;
    let period = plan.period();
    let scan_stroke = c
        .scan_stroke
        .unwrap_or(0.5 * plan.drive.waveform.amplitude());
    let velocity_limit = c.velocity_limit.unwrap_or(forward.velocity_at(1.0));
    if velocity_limit.is_nan() || velocity_limit <= 0.0 {
        return Err(JobError::Engine(format!(
            "{}: the nominal plant does not step forward at the scene's amplitude (v̄ = {velocity_limit:e} m/s): set control.velocity_limit",
            plan.source.display()
        )));
    }
    // The acceleration the nominal contacts hold the body at, and the
    // fastest actuator mode: a scan slower than a_s/(4ω) keeps it stuck.
    let system = plan.device.nominal.mechanics.system();
    let all: Vec<usize> = (0..system.contacts.len()).collect();
    let holding = system.static_limit_at(&all, 0.0) / system.mass;
    let omega = plan
        .device
        .nominal
        .tips
        .iter()
        .map(|t| t.omega)
        .fold(0.0, f64::max);
    let scan_velocity = c.scan_velocity.unwrap_or(0.25 * holding / omega);
    let settings = PositionSettings {
        target,
        window,
        dead_band: c.dead_band.unwrap_or(window).max(window),
        hold_samples: c.hold_samples,
        sample_time: 1.0 / c.rate,
        scan_gains: c.scan_gains,
        scan_stroke,
        scan_velocity,
        scan_switch: c.scan_switch.unwrap_or(0.5 * scan_stroke).min(scan_stroke),
        velocity_limit,
        acceleration_limit: c
            .acceleration_limit
            .unwrap_or(velocity_limit / (4.0 * period)),
        following_error: c.following_error.unwrap_or(10.0 * velocity_limit * period),
        recentre: c.recentre.unwrap_or(0.8 * scan_stroke),
        slip_time: c.slip_time,
        period,
        amplitude_limit: c.amplitude_limit,
        scan_notch: match c.notch {
            Some(0.0) => None,
            Some(f) => Some(f),
            None => stuck_mode(&plan.device.nominal).map(|w| w / std::f64::consts::TAU),
        }
        .filter(|&f| f < 0.5 * c.rate)
        .map(|frequency| Notch {
            frequency,
            pole_radius: c.notch_pole,
        }),
    };
    Ok(PositionController::new(settings, forward, backward))
}

/// The natural frequency of the plant's body stuck to every actuator,
/// rad/s: what a scan's feedback drives (`None` for prescribed tips or a
/// mode that does not exist).
///
/// - Stage (MODEL §4): stacks `ÿ_i + 2ζω_i ẏ_i + ω_i² y_i = −K_f f_i +
///   K_V,i V_i`, the stage `M ÿ = Σ f_i`, all moving with the stage: one
///   mode `(n + K_f M) ÿ + … + Σ ω_i² y = …`, ω² = Σ ω_i² / (n + K_f M).
///   The lab stage: 2622 Hz (its stacks alone: 4147 and 6150 Hz).
/// - Tripod (MODEL §3): the legs carried by the body, `ÿ_p + 2ζω ẏ_p +
///   ω² y_p = K₁ ÿ_b + K₂ F/3 + K₃ V`, stuck to the track so that `ÿ_b =
///   −ÿ_p` and `F = M ÿ_b`: ω² = ω² / (1 + K₁ + K₂ M/3).
pub fn stuck_mode(plant: &Plant) -> Option<f64> {
    if !plant.voltage_driven() {
        return None;
    }
    let mass = plant.mechanics.system().mass;
    let w2 = match plant.mechanics {
        Mechanics::Stage(_) => {
            let n = plant.tips.len() as f64;
            let kf = plant.tips.first()?.force_gain;
            let sum: f64 = plant.tips.iter().map(|t| t.omega * t.omega).sum();
            sum / (n + kf * mass)
        }
        Mechanics::Tripod(_) => {
            let t = plant.tips.first()?;
            t.omega * t.omega / (1.0 + t.accel_gain + t.force_gain * mass / 3.0)
        }
    };
    (w2.is_finite() && w2 > 0.0).then(|| w2.sqrt())
}

/// A closed-loop move to `target` m (from the start) inside ±`window` m on
/// the plan's ROM: `seeds` runs of `control.duration` s in parallel
/// (sensor seeds `control.seed + i`), and the noise-free scan loop's step
/// map at the target. Returns the report and the first seed's record.
pub fn position_job(
    plan: &Plan,
    target: f64,
    window: f64,
    seeds: usize,
    engine: LoopEngine,
    progress: &(dyn Fn(&str) + Sync),
) -> Result<(PositionReport, LoopRecord), JobError> {
    progress("open-loop maps");
    let controller = position_controller(plan, target, window)?;
    let plant = RomPlant::new(plan, &plan.device.built)?.tracking_offset();
    if !plant.can_scan() {
        return Err(JobError::Engine(format!(
            "{}: position control scans with the actuators' slow deflection, which the reduced-order model's prescribed tips cannot (they follow the periodic waveform): use voltage-driven tips (tripod.tip / stage.tip = \"voltage\")",
            plan.source.display()
        )));
    }
    let c = &plan.control;
    let duration = c.duration;
    let max = (duration * c.rate).ceil() as usize + 10;
    progress("closed-loop moves");
    let run = |chain: SensorChain, ctl: &crate::control::position::PositionController| {
        let mut p = plant.clone();
        let mut k = ctl.clone();
        let mut chain = chain;
        let rec = closed_loop::run_until(
            &mut p,
            &mut k,
            &mut chain,
            Clock::default(),
            max,
            |r| r.last().is_some_and(|c| c.time + c.duration >= duration),
            |_| {},
        )
        .map_err(control_error)?;
        Ok::<_, JobError>((rec, p, chain, k))
    };
    let source = PlantSource::new(plan, &plant, engine)?;
    let ends = |r: &[crate::control::closed_loop::CycleRecord]| {
        r.last().is_some_and(|c| c.time + c.duration >= duration)
    };
    let runs: Vec<_> = source
        .seeds(plan, &controller, seeds, max, ends)?
        .into_iter()
        .map(|(rec, k)| (rec, k.fault()))
        .collect();
    progress("step map");
    let stability = {
        // The noise-free move, then the scan loop alone at its end.
        let (rec, mut p, mut chain, k) = run(SensorChain::new(None, 0, c.delay, 0.0), &controller)?;
        let mut scan = k.scan_only(p.offset());
        let start = Clock {
            cycle: rec.cycles.len(),
            time: rec.end_time(),
        };
        let extra =
            closed_loop::run_until(&mut p, &mut scan, &mut chain, start, 400, |_| false, |_| {})
                .map_err(control_error)?;
        let clock = Clock {
            cycle: start.cycle + extra.cycles.len(),
            time: extra.end_time(),
        };
        let mut neutral = vec![(p.actuator_shift(), scan.actuator_shift())];
        if let Some(d) = p.internal_shift() {
            let none = vec![0.0; scan.actuator_shift().len()];
            neutral.push((d, none));
        }
        Settled::at(p, chain, &mut scan, clock, neutral).and_then(|s| s.stability(&scan))
    };
    let figures: Vec<MoveFigures> = runs
        .iter()
        .map(|(r, _)| MoveFigures::of(r, target, window))
        .collect();
    let seed_moves: Vec<SeedMove> = figures
        .iter()
        .enumerate()
        .map(|(i, f)| SeedMove {
            seed: c.seed + i as u64,
            in_window: f.held_for >= HOLD_TIME,
            final_error: f.final_error,
            settle_time: f.settle_time,
        })
        .collect();
    let p95 = {
        let mut t: Option<Vec<f64>> = figures.iter().map(|f| f.settle_time).collect();
        t.as_mut().map(|t| {
            t.sort_by(f64::total_cmp);
            let k = ((0.95 * t.len() as f64).ceil() as usize).clamp(1, t.len());
            t[k - 1]
        })
    };
    let f0 = figures[0];
    let (first, fault) = runs.into_iter().next().expect("one run");
    let open = plant.steady_velocity(plan, target.signum())?;
    let report = PositionReport {
        run: LoopSummary::new(plan, engine, "position", &first, stability),
        target,
        settings: controller.settings().clone(),
        mean_velocity: f0.step_velocity,
        final_error: f0.final_error,
        settle_time: f0.settle_time,
        in_window: f0.held_for >= HOLD_TIME,
        held_for: f0.held_for,
        hold_time: HOLD_TIME,
        hold_error_rms: f0.hold_error_rms,
        open_loop_velocity: open,
        open_loop_travel_time: (target / open).abs(),
        fault,
        settle_time_p95: (seeds >= 2).then_some(p95).flatten(),
        final_error_max: (seeds >= 2).then(|| {
            seed_moves
                .iter()
                .map(|s| s.final_error.abs())
                .fold(0.0, f64::max)
        }),
        seeds: if seeds >= 2 { seed_moves } else { Vec::new() },
    };
    Ok((report, first))
}

/// One plant error of the robustness table: what a row changes in the
/// scene as built (`--set` edits of `[imperfections]`, which the
/// controller, designed on the nominal plant, does not see), or the
/// command reversed (the forward/backward asymmetry).
#[derive(Clone, Copy, Debug)]
pub struct RobustnessCase {
    /// The row's label.
    pub label: &'static str,
    /// The edits of the scene.
    pub sets: &'static [&'static str],
    /// Whether the row runs the command reversed.
    pub reversed: bool,
}

/// The rows of the robustness table (issue 30): the nominal plant, the
/// actuators' natural frequency ±5 % and voltage gain ±10 %, μ_k ±20 %,
/// the moving mass ±20 %, a track tilted ±2° that the scene does not
/// state, and the command reversed.
pub const ROBUSTNESS_ROWS: [RobustnessCase; 12] = [
    RobustnessCase {
        label: "nominal",
        sets: &[],
        reversed: false,
    },
    RobustnessCase {
        label: "frequency −5 %",
        sets: &["imperfections.omega_scale=[0.95, 0.95]"],
        reversed: false,
    },
    RobustnessCase {
        label: "frequency +5 %",
        sets: &["imperfections.omega_scale=[1.05, 1.05]"],
        reversed: false,
    },
    RobustnessCase {
        label: "gain −10 %",
        sets: &["imperfections.gain=[0.9, 0.9]"],
        reversed: false,
    },
    RobustnessCase {
        label: "gain +10 %",
        sets: &["imperfections.gain=[1.1, 1.1]"],
        reversed: false,
    },
    RobustnessCase {
        label: "μ_k −20 %",
        sets: &["imperfections.mu_k_scale=0.8"],
        reversed: false,
    },
    RobustnessCase {
        label: "μ_k +20 %",
        sets: &["imperfections.mu_k_scale=1.2"],
        reversed: false,
    },
    RobustnessCase {
        label: "mass −20 %",
        sets: &["imperfections.mass_scale=0.8"],
        reversed: false,
    },
    RobustnessCase {
        label: "mass +20 %",
        sets: &["imperfections.mass_scale=1.2"],
        reversed: false,
    },
    RobustnessCase {
        label: "tilt −2°",
        sets: &["imperfections.tilt=-0.03490658503988659"],
        reversed: false,
    },
    RobustnessCase {
        label: "tilt +2°",
        sets: &["imperfections.tilt=0.03490658503988659"],
        reversed: false,
    },
    RobustnessCase {
        label: "reversed command",
        sets: &[],
        reversed: true,
    },
];

/// One row of the robustness table.
#[derive(Clone, Debug, Serialize)]
pub struct RobustnessRow {
    /// The plant error.
    pub label: String,
    /// The scene edits it makes.
    pub sets: Vec<String>,
    /// The command the row ran (m/s or m).
    pub command: f64,
    /// Whether the loop is stable: the step map's spectral radius below 1
    /// (`None` where no step map was found); for a move, also whether it
    /// settled and held.
    pub stable: Option<bool>,
    /// The step map's spectral radius, if found.
    pub spectral_radius: Option<f64>,
    /// Velocity hold: `(v̄ − command)/command`; move: the stepping v̄
    /// against the profile's velocity limit.
    pub velocity_error: f64,
    /// Velocity hold: when the per-cycle v̄ last entered ±1 % of the
    /// command and stayed; move: the settle time. s.
    pub settle_time: Option<f64>,
    /// Move: whether it settled in the window and held it 100 ms.
    pub in_window: Option<bool>,
    /// Move: the final error, m.
    pub final_error: Option<f64>,
    /// Why the row could not run, if it could not.
    pub error: Option<String>,
}

/// When a velocity hold's per-cycle v̄ entered `±tolerance` of `target`
/// for good, s (`None`: never).
pub fn velocity_settle_time(record: &LoopRecord, target: f64, tolerance: f64) -> Option<f64> {
    let ok = |c: &crate::control::closed_loop::CycleRecord| {
        (c.mean_velocity / target - 1.0).abs() <= tolerance
    };
    let cycles = &record.cycles;
    let last_bad = cycles.iter().rposition(|c| !ok(c));
    match last_bad {
        None => cycles.first().map(|c| c.time),
        Some(k) if k + 1 < cycles.len() => Some(cycles[k + 1].time),
        Some(_) => None,
    }
}

/// The robustness table of a velocity hold (`position: false`, command in
/// m/s) or a move (command in m): each row's plan from `plan_for` (the
/// scene with the row's edits), the same controller design on the nominal
/// plant, one noise seed.
pub fn robustness_job(
    plan_for: &(dyn Fn(&[String]) -> Result<Plan, String> + Sync),
    command: f64,
    window: f64,
    position: bool,
    engine: LoopEngine,
    progress: &(dyn Fn(&str) + Sync),
) -> Vec<RobustnessRow> {
    ROBUSTNESS_ROWS
        .iter()
        .map(|row| {
            progress(row.label);
            let sets: Vec<String> = row.sets.iter().map(|s| s.to_string()).collect();
            let command = if row.reversed { -command } else { command };
            let mut out = RobustnessRow {
                label: row.label.to_string(),
                sets: sets.clone(),
                command,
                stable: None,
                spectral_radius: None,
                velocity_error: f64::NAN,
                settle_time: None,
                in_window: None,
                final_error: None,
                error: None,
            };
            let plan = match plan_for(&sets) {
                Ok(p) => p,
                Err(e) => {
                    out.error = Some(e);
                    return out;
                }
            };
            let radius = |s: &LoopSummary| s.stability.as_ref().map(|s| s.spectral_radius);
            if position {
                match position_job(&plan, command, window, 1, engine, &|_| {}) {
                    Ok((r, _)) => {
                        out.spectral_radius = radius(&r.run);
                        let limit = r.settings.velocity_limit;
                        out.velocity_error = r.mean_velocity.abs() / limit - 1.0;
                        out.settle_time = r.settle_time;
                        out.in_window = Some(r.in_window);
                        out.final_error = Some(r.final_error);
                        out.stable =
                            Some(r.in_window && out.spectral_radius.is_none_or(|rho| rho < 1.0));
                    }
                    Err(e) => out.error = Some(e.to_string()),
                }
            } else {
                match velocity_job(&plan, command, 1, false, engine, &|_| {}) {
                    Ok((r, rec)) => {
                        out.spectral_radius = radius(&r.run);
                        out.stable = out.spectral_radius.map(|rho| rho < 1.0);
                        out.velocity_error = r.velocity_error;
                        out.settle_time = velocity_settle_time(&rec, command, 0.01);
                    }
                    Err(e) => out.error = Some(e.to_string()),
                }
            }
            out
        })
        .collect()
}
