//! `[engine]`: the URDF model, the driven joints and their signals, tip
//! modes and wear, the solver, and gravity on the tilted, rolled track.

use super::{DevicePlan, DrivePlan, Mechanics, Plan};
use crate::engine::{Actuator, SolverSettings, WorldSettings};
use crate::rom::GRAVITY;
use crate::scene::{DeviceKind, Scene, TipMode};
use std::path::{Path, PathBuf};

/// One driven joint of the 3-D model.
#[derive(Clone, Debug)]
pub struct ActuatorPlan {
    /// The joint as the engine takes it, kinematic (`dynamics: None`; the
    /// job adds the voltage-driven tip's dynamics): drive as built (signal
    /// 2 at the built phase), wear.
    pub actuator: Actuator,
    /// Signal index (0-based) that drives it.
    pub signal: usize,
    /// Kinematic (follows the drive) or voltage-driven.
    pub tip: TipMode,
}

/// The 3-D run as the scene describes it (the job loads the URDF and
/// computes the voltages).
#[derive(Clone, Debug)]
pub struct EnginePlan {
    /// The URDF file, resolved against the scene file.
    pub model: PathBuf,
    /// Driven joints.
    pub actuators: Vec<ActuatorPlan>,
    /// Friction, gravity of the tilted track, imperfections, timing, solver.
    pub world: WorldSettings,
    /// Driven periods.
    pub cycles: usize,
    /// Record every n-th step for the recording.
    pub log_every: usize,
    /// Build the engine's own Poincaré maps.
    pub poincare: bool,
}

impl EnginePlan {
    /// Tip mode of each actuator.
    pub fn tip_modes(&self) -> Vec<TipMode> {
        self.actuators.iter().map(|a| a.tip).collect()
    }

    /// Whether any tip is voltage-driven.
    pub fn voltage_driven(&self) -> bool {
        self.actuators.iter().any(|a| a.tip == TipMode::Voltage)
    }
}

/// `engine.friction_scale` (read here for the engine and model B alike).
pub(super) fn friction_scale(scene: &Scene) -> Option<&Vec<f64>> {
    scene.engine.as_ref()?.friction_scale.as_ref()
}

/// `engine.tips` (read here for the engine and model B alike).
pub(super) fn tip_modes(scene: &Scene) -> Option<Vec<TipMode>> {
    scene.engine.as_ref()?.tips.clone()
}

/// Resolve the `[engine]` section (`None` without one) for the device and
/// drive already resolved: friction, tilt, groove, preload and the built
/// phase come from the device's mechanics, not from the scene again.
pub fn resolve(
    scene: &Scene,
    path: &Path,
    drive: &DrivePlan,
    device: &DevicePlan,
) -> Option<EnginePlan> {
    let e = scene.engine.as_ref()?;
    let mechanics = &device.built.mechanics;
    let phase = device.built.phase;
    let modes = tip_modes(scene).unwrap_or(vec![device.tip; e.actuators.len()]);
    let actuators = e
        .actuators
        .iter()
        .enumerate()
        .map(|(i, joint)| {
            let signal = match (&e.signals, scene.device) {
                (Some(s), _) => s[i] as usize - 1,
                (None, DeviceKind::Tripod) => 0,
                (None, DeviceKind::Stage) => i,
            };
            ActuatorPlan {
                actuator: Actuator {
                    joint: joint.clone(),
                    drive: if signal == 1 {
                        drive.waveform.with_phase(phase)
                    } else {
                        drive.waveform
                    },
                    friction_scale: friction_scale(scene).map_or(1.0, |f| f[i]),
                    radius_scale: e.radius_scale.as_ref().map_or(1.0, |r| r[i]),
                    dynamics: None,
                },
                signal,
                tip: modes[i],
            }
        })
        .collect();
    let (mu_k, mu_s) = mechanics.friction();
    Some(EnginePlan {
        model: Plan::relative(path, &e.model),
        actuators,
        world: WorldSettings {
            mu_k,
            mu_s,
            gravity: gravity(mechanics.tilt(), scene.track.roll),
            contact_angle: match mechanics {
                Mechanics::Stage(p) => Some(p.contact_angle),
                Mechanics::Tripod(_) => None,
            },
            payload: (e.payload_mass > 0.0).then_some((e.payload_mass, e.payload_offset)),
            com_offset: device.built.com_offset,
            sphere_height: device.sphere_height.clone(),
            preload: preload_forces(mechanics),
            settle_time: e.settle_time,
            release: false,
            duration: e.cycles as f64 / drive.frequency,
            solver: SolverSettings {
                dt: base_step(e.dt, e.event_location(), drive.frequency),
                iterations: e.solver_iterations,
                contact_frequency: e.contact_frequency,
                contact_damping: e.contact_damping,
                prediction_distance: e.prediction_distance,
                min_dt: e.event_location(),
                filter_pairs: true,
            },
        },
        cycles: e.cycles,
        log_every: e.log_every,
        poincare: e.poincare,
    })
}

/// Gravity in the device frame of a track raised toward +y by `tilt` and
/// toward +x by `roll` (a unit vector times g), m/s².
fn gravity(tilt: f64, roll: f64) -> [f64; 3] {
    [
        -GRAVITY * roll.sin() * tilt.cos(),
        -GRAVITY * tilt.sin(),
        -GRAVITY * roll.cos() * tilt.cos(),
    ]
}

/// The engine's base step, s: `engine.dt`, or with event location the
/// longest step ≤ `engine.dt` that divides the drive period. (The series
/// and its cycles are read on the base-step grid; at T/200 a period that is
/// not a whole number of steps is off by < 0.25 %, but at the long base
/// steps event location allows — 71.4 per period for the tripod at 140 Hz
/// and 1e-4 s — the cycles would drift through the drive.)
pub fn base_step(dt: f64, min_dt: Option<f64>, frequency: f64) -> f64 {
    let period = 1.0 / frequency;
    match min_dt {
        Some(_) => period / (period / dt * (1.0 - 1e-12)).ceil(),
        None => dt,
    }
}

/// The stage's preload springs: `stage.preload` is the vertical load on each
/// actuator (as in model B); the stage's weight (`stage.mass`, as in model B
/// and the URDF) supplies `M g cos θ / 2` of it, a spring the rest.
fn preload_forces(mechanics: &Mechanics) -> Option<Vec<f64>> {
    let Mechanics::Stage(p) = mechanics else {
        return None;
    };
    let share = 0.5 * p.mass * GRAVITY * p.tilt.cos();
    Some(p.preload?.iter().map(|l| l - share).collect())
}
