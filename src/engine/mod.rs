//! The 3-D engine: a device description (URDF) built into a Rapier world,
//! with contact hooks that impose the piezo-tip kinematics and a Coulomb
//! stick-slip law with separate static and kinetic coefficients.
//!
//! - [`build`]: links → rigid bodies (links joined by fixed joints and
//!   driven tips are merged), colliders, mass properties, the track;
//! - [`actuation`]: each tip's motion: its waveform, or the voltage-driven
//!   modal tip co-simulated with the contact forces;
//! - [`hooks`]: [`PhysicsHooks`](rapier3d_f64::pipeline::PhysicsHooks) that
//!   put each driven tip's velocity into the solver contacts
//!   (`tangent_velocity`) and choose μ_s or μ_k per contact;
//! - [`contacts`]: the per-contact stick/slip state machine and records;
//! - [`run`]: the integration settings, the step loop and the time series;
//! - [`poincare`]: the engine's own Poincaré maps (MODEL §5);
//! - [`plant`]: the engine driven interval by interval by a closed loop
//!   ([`crate::control`]).
//!
//! The engine reads no TOML: [`EngineSetup`] is filled by [`crate::job`].

pub mod actuation;
pub mod build;
pub mod contacts;
pub mod hooks;
pub mod plant;
pub mod poincare;
pub mod run;

use crate::model::DeviceDescription;
use crate::waveform::Waveform;

pub use run::{run_engine, EngineRun, StepCounts, StepRecord, Switch};

/// One driven joint: its tip moves along the joint axis with `drive`, or
/// under `dynamics` when voltage-driven.
#[derive(Clone, Debug)]
pub struct Actuator {
    /// Prismatic joint name in the URDF.
    pub joint: String,
    /// Tip deflection waveform (phase and direction included).
    pub drive: Waveform,
    /// Multiplies μ_s and μ_k at this tip's contacts (1 = new, < 1 = worn).
    pub friction_scale: f64,
    /// Multiplies the radius of this tip's spheres (1 = new, < 1 = worn down).
    pub radius_scale: f64,
    /// Voltage-driven tip dynamics; `None` = the tip follows `drive` exactly.
    pub dynamics: Option<actuation::TipDynamics>,
}

/// Solver settings for µm-scale motion (see [`run::integration_parameters`]).
#[derive(Clone, Debug, PartialEq)]
pub struct SolverSettings {
    /// Time step, s.
    pub dt: f64,
    /// Velocity solver iterations per step.
    pub iterations: usize,
    /// Contact spring natural frequency, Hz (stiffer = less sinking).
    pub contact_frequency: f64,
    /// Contact spring damping ratio.
    pub contact_damping: f64,
    /// Gap below which Rapier generates (speculative) contact points, m.
    pub prediction_distance: f64,
    /// Event location: the shortest step a stick/slip switch is located
    /// to, s (`dt` is then the largest step); `None` = fixed steps of `dt`.
    pub min_dt: Option<f64>,
    /// Skip the narrow phase for collider pairs farther apart than
    /// `prediction_distance` (see [`hooks`]; results unchanged). `false`
    /// only to measure what it saves.
    pub filter_pairs: bool,
}

/// Everything the engine needs, engine-neutral.
#[derive(Clone, Debug)]
pub struct EngineSetup {
    /// The device.
    pub description: DeviceDescription,
    /// Driven joints.
    pub actuators: Vec<Actuator>,
    /// Add a flat fixed track under the lowest geometry (a free-standing
    /// device such as the tripod); `false` when the URDF has a `world` link.
    pub track: bool,
    /// Friction, gravity, imperfections, timing and solver.
    pub world: WorldSettings,
}

/// The world the device runs in: everything of a setup but the model and
/// its actuators.
#[derive(Clone, Debug)]
pub struct WorldSettings {
    /// Kinetic friction coefficient at the tip contacts.
    pub mu_k: f64,
    /// Static friction coefficient at the tip contacts.
    pub mu_s: f64,
    /// Gravity in the device frame, m/s² (tilt rotates it).
    pub gravity: [f64; 3],
    /// Rebuild the groove flanks (`groove_left`, `groove_right`) at this
    /// contact angle, rad.
    pub contact_angle: Option<f64>,
    /// Extra point mass on the moving body: kg and offset from its centre of mass, m.
    pub payload: Option<(f64, [f64; 3])>,
    /// Shift [x, y] of the moving body's centre of mass in its frame, m
    /// (an imperfection: the inertia about the centre of mass is kept).
    pub com_offset: [f64; 2],
    /// Height error of each tip sphere, m, positive = taller: grouped by
    /// actuator (in `actuators` order), each tip's spheres in the URDF's
    /// collision order. `None` = none.
    pub sphere_height: Option<Vec<f64>>,
    /// Extra force pressing the moving body onto each actuator, N (along
    /// −z, applied above the centroid of that actuator's spheres): a preload
    /// spring. Indexed like `actuators`.
    pub preload: Option<Vec<f64>>,
    /// Time to let the device settle on its contacts before driving, s.
    pub settle_time: f64,
    /// Release instead of tilting in: the device settles with gravity
    /// normal to the track throughout, and the full (tilted) gravity acts
    /// from t = 0 on, as when a body held on an incline is let go (the
    /// friction ramp). Otherwise the tilt is turned on while settling.
    pub release: bool,
    /// Driven time after settling, s.
    pub duration: f64,
    /// Integration settings.
    pub solver: SolverSettings,
}
