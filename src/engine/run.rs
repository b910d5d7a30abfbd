//! Integration settings and the step loop of the 3-D engine.

use super::actuation::TipDrives;
use super::build::{build_world, BuildError, LinkPlacement, World};
use super::contacts::{ContactSample, ContactTracker};
use super::hooks::{TipContact, TipHooks};
use super::EngineSetup;
use nalgebra::Isometry3;
use rapier3d_f64::dynamics::{
    CCDSolver, FrictionModel, IntegrationParameters, IslandManager, MultibodyJointSet, SoftBodySet,
    SpringCoefficients,
};
use rapier3d_f64::geometry::{BroadPhaseBvh, NarrowPhase};
use rapier3d_f64::math::Vector;
use rapier3d_f64::pipeline::PhysicsPipeline;

/// The moving body after one step (centre of mass, world frame).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StepRecord {
    /// Time since driving started, s (negative while settling).
    pub t: f64,
    /// Centre-of-mass position, m.
    pub position: [f64; 3],
    /// Centre-of-mass velocity, m/s.
    pub velocity: [f64; 3],
    /// Yaw (about z), pitch (about y), roll (about x), rad.
    pub attitude: [f64; 3],
}

/// The contacts and every body's pose at one logged step.
#[derive(Clone, Debug)]
pub struct Frame {
    /// Driven step index (0 = the settled state at t = 0; time `step · dt`).
    pub step: usize,
    /// One sample per driven collider (order of [`EngineRun::contact_names`]).
    pub contacts: Vec<ContactSample>,
    /// Pose of every body (order of [`EngineRun::links`]' `body` indices), world frame.
    pub bodies: Vec<Isometry3<f64>>,
}

/// A finished engine run.
#[derive(Clone, Debug)]
pub struct EngineRun {
    /// Body state after every driven step (`records[0]` is the state at t = 0).
    pub records: Vec<StepRecord>,
    /// Contact samples and body poses at step 0 and every `contact_every`
    /// steps after it (`frames[i].step` indexes `records`).
    pub frames: Vec<Frame>,
    /// Where each URDF link sits in the bodies of [`Frame::bodies`].
    pub links: Vec<LinkPlacement>,
    /// Names of the driven colliders, in contact-sample order.
    pub contact_names: Vec<String>,
    /// Actuator index of each driven collider.
    pub contact_actuators: Vec<usize>,
    /// Whether each driven collider touched anything while driven (a tip's
    /// plate, say, never does).
    pub contact_touched: Vec<bool>,
    /// Body position at the end of settling, m (for sinking checks).
    pub settled_position: [f64; 3],
    /// Body centre of mass as placed (geometry just touching), m.
    pub initial_position: [f64; 3],
    /// Per driven step (aligned with `records[1..]`): bit i set if contact i sticks.
    pub stick_mask: Vec<u64>,
    /// Time step, s.
    pub dt: f64,
}

impl EngineRun {
    /// Fraction of driven steps in which each contact sticks (from `stick_mask`).
    pub fn stick_fractions(&self) -> Vec<f64> {
        let steps = self.stick_mask.len().max(1) as f64;
        (0..self.contact_names.len())
            .map(|i| {
                self.stick_mask
                    .iter()
                    .filter(|&&m| m >> i.min(63) & 1 == 1)
                    .count() as f64
                    / steps
            })
            .collect()
    }
}

/// Integration parameters for µm-scale stick-slip, with the reasons:
/// - `FrictionModel::Coulomb`: one friction constraint per contact point
///   (the default `Simplified` pools a manifold's friction);
/// - `length_unit = 1` (SI): Rapier's length unit scales its slop and
///   prediction distances; 1e-5 was seen to break the motion, and the
///   defaults (5 mm slop) are far above µm motion only for *penetration*
///   tolerance, which does not enter tangential motion;
/// - stiff contacts (`contact_frequency`, default 3 kHz, far above the drive
///   and its harmonics) so the static sinking `g/ω²` is ~0.03 µm;
/// - no contact clustering (per-point impulses are read back) and no
///   recycling (the contact points follow µm motion exactly);
/// - bodies never sleep (a sticking body is at rest relative to a moving tip).
pub fn integration_parameters(setup: &EngineSetup) -> IntegrationParameters {
    let s = &setup.solver;
    let springs = SpringCoefficients::new(s.contact_frequency, s.contact_damping);
    IntegrationParameters {
        dt: s.dt,
        friction_model: FrictionModel::Coulomb,
        num_solver_iterations: s.iterations,
        contact_softness: springs,
        static_contact_softness: springs,
        contact_clustering: false,
        contact_recycling: false,
        length_unit: 1.0,
        ..IntegrationParameters::default()
    }
}

/// Why a run failed.
pub type EngineError = BuildError;

/// Run the engine: settle, then drive for `setup.duration`.
/// `contact_every` decimates the contact samples; `progress` gets the
/// fraction done.
pub fn run_engine(
    setup: &EngineSetup,
    contact_every: usize,
    mut progress: impl FnMut(f64),
) -> Result<EngineRun, EngineError> {
    let mut world = build_world(setup)?;
    apply_preload(setup, &mut world);
    let params = integration_parameters(setup);
    let gravity = Vector::new(setup.gravity[0], setup.gravity[1], setup.gravity[2]);
    let dt = setup.solver.dt;
    let mut sim = Simulation::default();
    let hooks = TipHooks::new(&world.driven.iter().map(|d| d.collider).collect::<Vec<_>>());
    let g = gravity.length();
    let mut tracker = ContactTracker::new(world.driven.len(), 0.5 * setup.mu_k * g * dt);
    let initial = world.initial_com.into();
    let settle_steps = (setup.settle_time / dt).round() as usize;
    let mut last = vec![ContactSample::default(); world.driven.len()];
    // Settle with gravity along the track normal for the first half, then
    // turn it smoothly to the tilted direction: a device put down on an
    // incline has loaded contacts before the downhill pull acts on it.
    // (Placed exactly touching, its contacts carry no load in the first
    // steps, and a tangential pull then would start a slide that static
    // friction, once loaded, should have prevented.)
    let normal = Vector::new(0.0, 0.0, -g);
    let settle_gravity = |k: usize| -> Vector {
        if setup.release {
            return normal;
        }
        let s = ((2.0 * k as f64 / settle_steps.max(1) as f64) - 1.0).clamp(0.0, 1.0);
        let s = s * s * (3.0 - 2.0 * s);
        (normal * (1.0 - s) + gravity * s).normalize() * g
    };
    let mut drives = TipDrives::new(setup);
    let level = setup.release || (setup.gravity[0] == 0.0 && setup.gravity[1] == 0.0);
    let at_rest = vec![0.0; setup.actuators.len()];
    for k in 0..settle_steps {
        let mut tips = tip_contacts(setup, &world, &tracker, &last, &at_rest, &drives);
        if k < settle_steps / 2 || level {
            // Frictionless while the contacts load: otherwise the small
            // slides of touch-down are locked in by static friction as a
            // self-equilibrated pattern (measured on the tripod: ±0.04 N
            // along y and ±0.05 N across, 70–90 % of μ_s N), which makes
            // the legs break away one by one. Friction is on before the
            // tilt is ramped in, so a tilted device is held from the start.
            tips.iter_mut().for_each(|t| t.friction = 0.0);
        }
        hooks.set(&tips);
        sim.step(&mut world, &params, settle_gravity(k + 1), &hooks);
        let w: Vec<Vector> = tips.iter().map(|t| t.velocity).collect();
        last = tracker.update(&world, &sim.narrow, &w, &params);
    }
    tracker.stick_touching(&last);
    drives.start(setup, &world, &tracker, &last);
    let settled: [f64; 3] = world.bodies[world.moving].center_of_mass().into();
    let steps = (setup.duration / dt).round() as usize;
    let mut records = Vec::with_capacity(steps + 1);
    records.push(record(&world, 0.0));
    let mut frames = vec![frame(&world, 0, &last)];
    let mut stick_mask = Vec::with_capacity(steps);
    let mut touched = vec![false; world.driven.len()];
    let report = (steps / 100).max(1);
    for k in 0..steps {
        // Impose the tip velocity at the end of the step: the solver works on
        // end-of-step velocities (as the fixed-step reference does).
        let t_end = (k + 1) as f64 * dt;
        let speeds = drives.speeds(setup, &world, &tracker, t_end);
        let tips = tip_contacts(setup, &world, &tracker, &last, &speeds, &drives);
        hooks.set(&tips);
        sim.step(&mut world, &params, gravity, &hooks);
        let w: Vec<Vector> = tips.iter().map(|t| t.velocity).collect();
        let mut samples = tracker.update(&world, &sim.narrow, &w, &params);
        drives.measure(setup, &world, &mut tracker, &mut samples);
        let mut mask = 0u64;
        for (i, s) in samples.iter().enumerate() {
            touched[i] |= s.touching;
            mask |= (s.stick as u64) << i.min(63);
        }
        stick_mask.push(mask);
        records.push(record(&world, t_end));
        if (k + 1) % contact_every == 0 {
            frames.push(frame(&world, k + 1, &samples));
        }
        last = samples;
        if k % report == 0 {
            progress(k as f64 / steps as f64);
        }
    }
    Ok(EngineRun {
        records,
        frames,
        links: world.links.clone(),
        contact_names: world.driven.iter().map(|d| d.name.clone()).collect(),
        contact_actuators: world.driven.iter().map(|d| d.actuator).collect(),
        contact_touched: touched,
        settled_position: settled,
        initial_position: initial,
        stick_mask,
        dt,
    })
}

/// Preload springs: constant forces on the moving body above each actuator's
/// spheres (user forces persist across Rapier steps).
fn apply_preload(setup: &EngineSetup, world: &mut World) {
    let Some(forces) = &setup.preload else { return };
    for (a, &f) in forces.iter().enumerate() {
        let points: Vec<Vector> = world
            .driven
            .iter()
            .filter(|d| d.actuator == a && world.colliders[d.collider].shape().as_ball().is_some())
            .map(|d| world.colliders[d.collider].translation())
            .collect();
        if points.is_empty() || f == 0.0 {
            continue;
        }
        let centre = points.iter().fold(Vector::ZERO, |s, p| s + *p) / points.len() as f64;
        let body = &mut world.bodies[world.moving];
        let at = Vector::new(centre.x, centre.y, body.center_of_mass().z);
        body.add_force_at_point(Vector::new(0.0, 0.0, -f), at, true);
    }
}

/// What each driven collider imposes in the next step, its actuator's tip
/// moving at `speeds[actuator]` along the axis (`drives` adds the group
/// static friction of voltage-driven tips).
fn tip_contacts(
    setup: &EngineSetup,
    world: &World,
    tracker: &ContactTracker,
    last: &[ContactSample],
    speeds: &[f64],
    drives: &TipDrives,
) -> Vec<TipContact> {
    world
        .driven
        .iter()
        .enumerate()
        .map(|(i, d)| {
            let a = &setup.actuators[d.actuator];
            let speed = speeds[d.actuator];
            let axis = world.bodies[d.body].rotation() * Vector::new(d.axis.x, d.axis.y, d.axis.z);
            let sliding = Vector::from(last[i].sliding);
            let (margin, breakaway) = drives.contact_terms(i);
            let direction = breakaway.or((sliding.length() > 0.0).then(|| sliding.normalize()));
            let slipping = !tracker.sticks(i) && direction.is_some();
            let mu = if slipping {
                setup.mu_k
            } else {
                setup.mu_s * margin
            };
            TipContact {
                velocity: axis * speed,
                friction: mu * a.friction_scale,
                slip: direction.filter(|_| slipping),
            }
        })
        .collect()
}

fn frame(world: &World, step: usize, samples: &[ContactSample]) -> Frame {
    Frame {
        step,
        contacts: samples.to_vec(),
        bodies: world
            .body_handles
            .iter()
            .map(|&h| Isometry3::from(*world.bodies[h].position()))
            .collect(),
    }
}

fn record(world: &World, t: f64) -> StepRecord {
    let b = &world.bodies[world.moving];
    let (yaw, pitch, roll) = b
        .rotation()
        .to_euler(rapier3d_f64::math::glamx::EulerRot::ZYX);
    StepRecord {
        t,
        position: b.center_of_mass().into(),
        velocity: b.linvel().into(),
        attitude: [yaw, pitch, roll],
    }
}

/// Rapier's per-world state other than bodies and colliders.
#[derive(Default)]
struct Simulation {
    pipeline: PhysicsPipeline,
    islands: IslandManager,
    broad: BroadPhaseBvh,
    narrow: NarrowPhase,
    multibody_joints: MultibodyJointSet,
    soft_bodies: SoftBodySet,
    ccd: CCDSolver,
}

impl Simulation {
    fn step(
        &mut self,
        world: &mut World,
        params: &IntegrationParameters,
        gravity: Vector,
        hooks: &TipHooks,
    ) {
        self.pipeline.step(
            gravity,
            params,
            &mut self.islands,
            &mut self.broad,
            &mut self.narrow,
            &mut world.bodies,
            &mut world.colliders,
            &mut world.joints,
            &mut self.multibody_joints,
            &mut self.soft_bodies,
            &mut self.ccd,
            hooks,
            &(),
        );
    }
}
