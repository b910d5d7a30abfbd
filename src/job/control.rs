//! Plan → closed loop on the reduced-order model: the device replayed one
//! drive cycle at a time under the controller's amplitude
//! ([`RomPlant`]), the nominal plant's v̄(u) map the feedforward inverts,
//! and the velocity-control job with its step-map stability.

use super::{build_device, voltage, JobError};
use crate::analysis::Approach;
use crate::control::chain::SensorChain;
use crate::control::closed_loop::{self, LoopRecord};
use crate::control::step_map::{observed_decay, Multipliers, StepMap};
use crate::control::velocity::{AmplitudeMap, VelocityGains, VelocityPi};
use crate::control::{Command, Controller, CyclePlant, PlantError};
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
    /// The device of the last amplitude played.
    device: Option<(f64, Device)>,
    velocity: f64,
    tips: Vec<BodyState>,
    position: f64,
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
        let mut p = RomPlant {
            plant: plant.clone(),
            inputs,
            period: plan.period(),
            device: None,
            velocity: 0.0,
            tips: Vec::new(),
            position: 0.0,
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
            .collect();
        p.device = Some((1.0, device));
        Ok(p)
    }

    /// The device playing amplitude scale `u`.
    pub fn device_for(&self, u: f64) -> Result<Device, JobError> {
        let mut plant = self.plant.clone();
        match &mut plant.mechanics {
            Mechanics::Tripod(p) => p.drive = p.drive.scaled(u),
            Mechanics::Stage(p) => p.drive = p.drive.scaled(u),
        }
        let inputs: Option<Vec<VoltageInput>> = self.inputs.as_ref().map(|t| {
            t.at(u).into_iter().map(VoltageInput::Sampled).collect()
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
        if self.device.as_ref().is_none_or(|(a, _)| *a != u) {
            self.device = Some((u, self.device_for(u)?));
        }
        Ok(&self.device.as_ref().expect("just set").1)
    }
}

impl CyclePlant for RomPlant {
    fn period(&self) -> f64 {
        self.period
    }

    fn cycle(&mut self, command: &Command, times: &[f64]) -> Result<Vec<f64>, PlantError> {
        let (period, v, y0) = (self.period, self.velocity, self.position);
        let tips = self.tips.clone();
        let device = self
            .device_at(command.amplitude)
            .map_err(|e| PlantError(e.to_string()))?;
        let tr = match device {
            Device::Voltage(m) => m.simulate(0.0, period, v, &tips),
            other => other.simulate(0.0, period, v, None),
        }
        .map_err(|e| PlantError(format!("simulation failed: {e}")))?;
        let end = tr.state(period);
        let modal: Vec<bool> = match device.modal() {
            Some(m) => m
                .tips()
                .iter()
                .map(|t| matches!(t, ContactTip::Modal(_)))
                .collect(),
            None => Vec::new(),
        };
        if let Some(t) = tr.tip_states(period) {
            self.tips = t;
        }
        // Prescribed tips restart on their waveform: nothing to carry.
        for (tip, is_modal) in self.tips.iter_mut().zip(modal) {
            if !is_modal {
                *tip = BodyState::default();
            }
        }
        self.velocity = end.v;
        self.position = y0 + end.y;
        Ok(times.iter().map(|&s| y0 + tr.state(s).y).collect())
    }

    fn position(&self) -> f64 {
        self.position
    }

    fn state(&self) -> Vec<f64> {
        std::iter::once(self.velocity)
            .chain(self.tips.iter().flat_map(|t| [t.y, t.v]))
            .collect()
    }

    fn set_state(&mut self, state: &[f64], position: f64) {
        self.velocity = state[0];
        for (k, t) in self.tips.iter_mut().enumerate() {
            t.y = state[1 + 2 * k];
            t.v = state[2 + 2 * k];
        }
        self.position = position;
    }

    fn state_scale(&self) -> Vec<f64> {
        self.scale.clone()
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
    /// Each signal's voltage at every cycle start, V.
    start: Vec<f64>,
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
        let start = one.iter().map(|s| s.values[0]).collect();
        let (amplitude, signals) = if method == crate::scene::InputName::InverseFriction {
            let mut grid = plan.control.map.clone();
            grid.sort_by(f64::total_cmp);
            let signals = grid
                .par_iter()
                .map(|&u| at(u))
                .collect::<Result<Vec<_>, JobError>>()?;
            (grid, signals)
        } else {
            (vec![1.0], vec![one])
        };
        Ok(DriveTable {
            amplitude,
            signals,
            start,
        })
    }

    /// The signals at amplitude scale `u`, each starting at its cycle-start
    /// voltage.
    pub fn at(&self, u: f64) -> Vec<SampledSignal> {
        let n = self.amplitude.len();
        let mix: Vec<(usize, f64)> = if n == 1 {
            vec![(0, u / self.amplitude[0])]
        } else {
            let k = self.amplitude.partition_point(|&a| a <= u).clamp(1, n - 1);
            let (a0, a1) = (self.amplitude[k - 1], self.amplitude[k]);
            let w = (u - a0) / (a1 - a0);
            vec![(k - 1, 1.0 - w), (k, w)]
        };
        (0..self.start.len())
            .map(|i| {
                let len = self.signals[0][i].values.len();
                let mut values: Vec<f64> = (0..len)
                    .map(|j| mix.iter().map(|&(k, w)| w * self.signals[k][i].values[j]).sum())
                    .collect();
                let shift = self.start[i] - values[0];
                values.iter_mut().for_each(|v| *v += shift);
                SampledSignal {
                    period: self.signals[0][i].period,
                    values,
                }
            })
            .collect()
    }
}

/// The nominal plant's open-loop v̄ at each of the plan's
/// `control.map` amplitude scales (in parallel).
pub fn amplitude_map(plan: &Plan) -> Result<AmplitudeMap, JobError> {
    let nominal = RomPlant::new(plan, &plan.device.nominal)?;
    let points = plan
        .control
        .map
        .par_iter()
        .map(|&u| Ok((u, nominal.steady_velocity(plan, u)?)))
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
    let (mut side, mut best) = (0i8, if fa.abs() < fc.abs() { (a, fa) } else { (c, fc) });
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
    cycle: usize,
    fixed: DVector<f64>,
    residual: f64,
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
        let mut chain = SensorChain::new(None, 0, plan.control.delay, plan.period(), plant.position());
        closed_loop::run(&mut plant, c.as_mut(), &mut chain, cycles, |_| {})
            .map_err(control_error)?;
        let (mut p, mut q) = (plant.clone(), chain.clone());
        let mut map = StepMap::new(&mut p, c.as_mut(), &mut q, cycles);
        let x = map.current();
        let (fixed, residual) = map.fixed_point(&x, 1e-12).map_err(control_error)?;
        Ok(Settled {
            plant,
            chain,
            cycle: cycles,
            fixed,
            residual,
        })
    }

    /// The step map's multipliers at the fixed point for `controller` (the
    /// same law with any gains: the fixed point does not depend on them).
    pub fn multipliers(&self, controller: &dyn ControllerClone) -> Result<Multipliers, JobError> {
        let (mut p, mut q, mut c) = (self.plant.clone(), self.chain.clone(), controller.clone_box());
        let mut map = StepMap::new(&mut p, c.as_mut(), &mut q, self.cycle);
        Ok(Multipliers::of(&map.jacobian(&self.fixed).map_err(control_error)?))
    }

    /// The observed decay per cycle of a perturbation of 1e-4 of each
    /// component's scale, over `cycles` cycles of the nonlinear loop, and
    /// the scaled distances.
    pub fn decay(
        &self,
        controller: &dyn ControllerClone,
        cycles: usize,
    ) -> Result<(f64, Vec<f64>), JobError> {
        let (mut p, mut q, mut c) = (self.plant.clone(), self.chain.clone(), controller.clone_box());
        let mut map = StepMap::new(&mut p, c.as_mut(), &mut q, self.cycle);
        observed_decay(&mut map, &self.fixed, 1e-4, cycles, 10).map_err(control_error)
    }

    /// The stability of `controller` at the fixed point.
    pub fn stability(&self, controller: &dyn ControllerClone) -> Result<Stability, JobError> {
        let m = self.multipliers(controller)?;
        let (decay, _) = self.decay(controller, 120)?;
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
        let mut map = StepMap::new(&mut p, c.as_mut(), &mut q, settled.cycle);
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

/// One closed-loop run of `controller` on `plant` with the plan's chain
/// and `seed`.
pub fn run_loop(
    plan: &Plan,
    plant: &RomPlant,
    controller: &dyn ControllerClone,
    seed: u64,
    progress: impl FnMut(usize),
) -> Result<LoopRecord, JobError> {
    let mut plant = plant.clone();
    let mut c = controller.clone_box();
    let mut chain = SensorChain::new(
        plan.instrument.as_ref(),
        seed,
        plan.control.delay,
        plan.period(),
        plant.position(),
    );
    closed_loop::run(
        &mut plant,
        c.as_mut(),
        &mut chain,
        plan.control.cycles,
        progress,
    )
    .map_err(control_error)
}

/// `piezostep control --velocity`: what one velocity hold reports.
#[derive(Clone, Debug, Serialize)]
pub struct VelocityReport {
    /// Scene name.
    pub scene: String,
    /// `"rom"`.
    pub engine: String,
    /// `"velocity"`.
    pub mode: String,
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
    /// Time in each mode, s.
    pub mode_time: ModeTime,
    /// The measurement chain in the loop: `ideal`, `sampled` or `video`.
    pub chain: String,
    /// Whether a zero-phase filter of the scene was run causally.
    pub causal_filters: bool,
    /// Sensor samples saturated or clipped (first seed).
    pub saturated: usize,
    /// The noise-free loop's step map.
    pub stability: Stability,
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
}

impl From<[f64; 3]> for ModeTime {
    fn from(t: [f64; 3]) -> Self {
        ModeTime {
            step: t[0],
            scan: t[1],
            hold: t[2],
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
    progress: &(dyn Fn(&str) + Sync),
) -> Result<(VelocityReport, LoopRecord), JobError> {
    progress("open-loop map");
    let map = amplitude_map(plan)?;
    let (controller, inverse) = velocity_controller(plan, &map, target)?;
    let plant = RomPlant::new(plan, &plan.device.built)?;
    progress("closed loop");
    let c = &plan.control;
    let runs = (0..seeds.max(1))
        .into_par_iter()
        .map(|i| run_loop(plan, &plant, &controller, c.seed + i as u64, |_| {}))
        .collect::<Result<Vec<_>, JobError>>()?;
    progress("open loop, step map");
    let ff = controller.feedforward();
    let (open, stability) = rayon::join(
        || plant.steady_velocity(plan, ff),
        || -> Result<_, JobError> {
            let settled = Settled::new(plan, &plant, &controller, c.cycles)?;
            let stability = settled.stability(&controller)?;
            let critical = if critical {
                Some(critical_gain(&settled, &controller)?)
            } else {
                None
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
        scene: plan.name.clone(),
        engine: "rom".into(),
        mode: "velocity".into(),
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
        mode_time: first.mode_time().into(),
        chain: chain_name(plan).into(),
        causal_filters: plan
            .instrument
            .as_ref()
            .is_some_and(|i| i.video.is_none() && i.filters.iter().any(|f| f.zero_phase)),
        saturated: first.saturated,
        stability,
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
