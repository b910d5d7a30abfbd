//! Integration settings and the step loop of the 3-D engine.

use super::actuation::{static_limit, TipDrives};
use super::build::{build_world, BuildError, LinkPlacement, World};
use super::contacts::{ContactSample, ContactTracker};
use super::hooks::{TipContact, TipHooks};
use super::EngineSetup;
use nalgebra::Isometry3;
use rapier3d_f64::dynamics::{
    CCDSolver, FrictionModel, ImpulseJointSet, IntegrationParameters, IslandManager,
    MultibodyJointSet, RigidBodySet, SoftBodySet, SpringCoefficients,
};
use rapier3d_f64::geometry::{BroadPhaseBvh, ColliderSet, NarrowPhase};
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
    /// Per driven step (aligned with `records[1..]`): bit i set if contact i
    /// sticks at the step's end.
    pub stick_mask: Vec<u64>,
    /// Per driven step, `contacts + 1` values: the share of the step's time
    /// in which any contact stuck, then each contact's share (with event
    /// location a base step is cut at the switches, so a contact that
    /// sticks for part of it counts for that part; with fixed steps the
    /// shares are the end-of-step states, 0 or 1).
    pub stick_share: Vec<f64>,
    /// Per driven step (aligned with `records[1..]`): the lowest and
    /// highest velocity along y of the moving body at the ends of the
    /// pieces the step was taken in, m/s. With event location the extremes
    /// of a stick/slip cycle fall at switches inside base steps, which the
    /// base grid of `records` misses; with fixed steps both equal the
    /// step's end velocity.
    pub velocity_range: Vec<[f64; 2]>,
    /// Time step, s.
    pub dt: f64,
    /// Steps taken, rejected and refined while driven.
    pub steps: StepCounts,
    /// Every stick/slip switch while driven, in time order.
    pub switches: Vec<Switch>,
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
/// - a contact prediction distance of its own (`prediction_distance`,
///   default 0.1 mm): Rapier's default, 2 cm at `length_unit = 1`, turned
///   every collider within 2 cm of the track or the flanks (the tripod's
///   legs and crossbar, the stage's plates and far flanks) into speculative
///   contact constraints that carry no force but cost solver time: 20 of
///   the tripod's 23 solver contacts, 80 of the stage's 84. The gap only
///   needs to exceed what two bodies close in one step (µm at most);
/// - no contact clustering (per-point impulses are read back) and no
///   recycling (the contact points follow µm motion exactly);
/// - bodies never sleep (a sticking body is at rest relative to a moving tip).
pub fn integration_parameters(setup: &EngineSetup) -> IntegrationParameters {
    let s = &setup.world.solver;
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
        normalized_prediction_distance: s.prediction_distance,
        ..IntegrationParameters::default()
    }
}

/// Gaps below this fraction of a base step are not stepped
/// (`Stepper::drive_between`). A closed loop's clock sums interval
/// lengths, and its interval ends fall off the base grid by rounding: the
/// lab stage's 1e-6 s grid met an interval end 1.006e-15 s past a grid
/// point, above the old bound of 1e-9 base steps. Rapier's contact forces
/// are impulses over the step, so that sliver step read 13 966 N of normal
/// force against the stage's 0.019 N, the stacks' forcing kicked one tip
/// to 0.85 m/s, and the held stage ran away at 0.5 mm/s (docs/control.md).
/// Rounding in a clock of 1e3 s is below 1e-12 s; the shortest step a run
/// takes on purpose is `engine.min_dt`, at least 1e-3 base steps.
pub const SLIVER: f64 = 1e-6;

/// A step shorter than the last by more than this factor gets its warm
/// start scaled ([`Simulation::step`]). Measured on the single-mode stage
/// at γ_c = 1.1 rad (2e-5 s base step, 1e-7 s floor): v̄ off model B by
/// −2.4 % without the scaling, within 1e-5 with it from any factor between
/// 2 and 30; 10 splits only the steps that shrink onto the floor.
const WARM_START_SHRINK: f64 = 10.0;

/// Largest turn of a slipping contact's sliding direction in one step,
/// rad. The hook holds each slipping contact's friction direction through
/// a step, so a contact sliding in two dimensions (a rolled stage drifting
/// sideways while the tips reverse along y) needs steps short enough to
/// follow the turn; a step turning it further is retaken shorter. (0.1
/// rad is more accurate on a rolled stage but also resolves the
/// transverse sliding transient after the engine Poincaré map's velocity
/// kick, which moved a single-mode stage map point past its test bound:
/// docs/benchmarks.md.)
pub const TURN_MAX: f64 = 0.3;

/// How close to zero the segment from `a` to `b` passes, m/s.
fn closest_approach(a: Vector, b: Vector) -> f64 {
    let d = b - a;
    let dd = d.dot(d);
    let tau = if dd > 0.0 {
        (-a.dot(d) / dd).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (a + d * tau).length()
}

/// Why a run failed.
pub type EngineError = BuildError;

/// Steps the engine took while driven.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct StepCounts {
    /// Steps accepted (base steps and the pieces they were cut into).
    pub taken: usize,
    /// Steps rolled back because a contact switched between stick and
    /// slip inside them (event location), or a slipping contact's sliding
    /// direction turned by more than [`TURN_MAX`].
    pub rejected: usize,
    /// Accepted steps shorter than the base step `engine.dt`: a switch
    /// being located, or the rest of a base step after one or after a
    /// turning point of the drive.
    pub refined: usize,
    /// Switches in steps longer than the floor that had no snapshot to
    /// roll back to (the guard judged a switch impossible; expected 0).
    pub unlocated: usize,
}

/// A contact changing between stick and slip, or reversing its sliding
/// without sticking, while driven.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Switch {
    /// End of the step in which it switched, s (with event location that
    /// step is at most `engine.min_dt` long).
    pub t: f64,
    /// Contact index (order of [`EngineRun::contact_names`]).
    pub contact: usize,
    /// The new state: true = sticks.
    pub stick: bool,
    /// Whether it was a reversal: the contact slid straight through into
    /// the other direction (`stick` false; the ROM's `Slip(±1)` changing
    /// sign), see [`super::contacts::ContactTracker::reversed`].
    pub reversal: bool,
}

/// Run the engine: settle, then drive for `setup.duration`.
/// `contact_every` decimates the contact samples; `progress` gets the
/// fraction done.
pub fn run_engine(
    setup: &EngineSetup,
    contact_every: usize,
    mut progress: impl FnMut(f64),
) -> Result<EngineRun, EngineError> {
    let mut stepper = Stepper::new(setup)?;
    let initial = stepper.world.initial_com.into();
    stepper.settle();
    let settled: [f64; 3] = stepper.world.bodies[stepper.world.moving]
        .center_of_mass()
        .into();
    let dt = setup.world.solver.dt;
    let steps = (setup.world.duration / dt).round() as usize;
    let mut records = Vec::with_capacity(steps + 1);
    records.push(record(&stepper.world, 0.0));
    let mut frames = vec![frame(&stepper.world, 0, &stepper.last)];
    let mut stick_mask = Vec::with_capacity(steps);
    let mut stick_share = Vec::with_capacity(steps * (stepper.last.len() + 1));
    let mut velocity_range = Vec::with_capacity(steps);
    let mut touched = vec![false; stepper.world.driven.len()];
    let report = (steps / 100).max(1);
    for k in 0..steps {
        let t_end = (k + 1) as f64 * dt;
        stepper.advance(k as f64 * dt, t_end);
        let mut mask = 0u64;
        for (i, s) in stepper.last.iter().enumerate() {
            touched[i] |= s.touching;
            mask |= (s.stick as u64) << i.min(63);
        }
        stick_mask.push(mask);
        stick_share.extend(stepper.stick_shares(t_end - k as f64 * dt));
        velocity_range.push(stepper.velocity_range);
        records.push(record(&stepper.world, t_end));
        if (k + 1) % contact_every == 0 {
            frames.push(frame(&stepper.world, k + 1, &stepper.last));
        }
        if k % report == 0 {
            progress(k as f64 / steps as f64);
        }
    }
    let world = &stepper.world;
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
        stick_share,
        velocity_range,
        dt,
        steps: stepper.counts,
        switches: stepper.switches,
    })
}

/// The world being driven and everything a step changes. A clone is an
/// independent copy of the whole state (the Poincaré maps fork it).
#[derive(Clone)]
pub(super) struct Stepper<'a> {
    setup: &'a EngineSetup,
    world: World,
    sim: Simulation,
    hooks: TipHooks,
    params: IntegrationParameters,
    gravity: Vector,
    tracker: ContactTracker,
    drives: TipDrives,
    /// The contacts after the last step.
    last: Vec<ContactSample>,
    counts: StepCounts,
    switches: Vec<Switch>,
    /// Per contact: how fast its sliding velocity changed over the last
    /// accepted step, m/s².
    sliding_rate: Vec<f64>,
    /// Per contact: how fast its friction force over `μ_s N` changed over
    /// the last accepted step, 1/s.
    ratio_rate: Vec<f64>,
    /// Per contact: the part of `sliding_rate` across the sliding
    /// direction (non-zero only when a contact slides in two dimensions),
    /// m/s².
    turning_rate: Vec<f64>,
    /// Accepted steps since the last switch.
    since_switch: usize,
    /// Time in the current base step during which any contact stuck, then
    /// each contact, s.
    stick_time: Vec<f64>,
    /// Lowest and highest velocity along y at the ends of the accepted
    /// pieces of the current base step, m/s.
    velocity_range: [f64; 2],
}

/// What a rollback restores: the state of [`Stepper`] before a step.
#[derive(Clone)]
struct Snapshot {
    bodies: RigidBodySet,
    colliders: ColliderSet,
    joints: ImpulseJointSet,
    sim: Simulation,
    tracker: ContactTracker,
    drives: TipDrives,
    last: Vec<ContactSample>,
}

impl<'a> Stepper<'a> {
    pub(super) fn new(setup: &'a EngineSetup) -> Result<Self, EngineError> {
        let mut world = build_world(setup)?;
        apply_preload(setup, &mut world);
        let params = integration_parameters(setup);
        let gravity = Vector::new(
            setup.world.gravity[0],
            setup.world.gravity[1],
            setup.world.gravity[2],
        );
        let hooks = TipHooks::new(
            &world.driven.iter().map(|d| d.collider).collect::<Vec<_>>(),
            setup.world.solver.prediction_distance,
        );
        let n = world.driven.len();
        let hold_span = world
            .driven
            .iter()
            .map(|d| {
                (setup.world.mu_s + setup.world.mu_k) * setup.actuators[d.actuator].friction_scale
            })
            .collect();
        let tracker = ContactTracker::new(
            n,
            0.5 * setup.world.mu_k * gravity.length(),
            setup.world.solver.dt,
            hold_span,
        );
        Ok(Stepper {
            setup,
            world,
            sim: Simulation::default(),
            hooks,
            params,
            gravity,
            tracker,
            drives: TipDrives::new(setup),
            last: vec![ContactSample::default(); n],
            counts: StepCounts::default(),
            switches: Vec::new(),
            sliding_rate: vec![0.0; n],
            ratio_rate: vec![0.0; n],
            turning_rate: vec![0.0; n],
            since_switch: 0,
            stick_time: vec![0.0; n + 1],
            velocity_range: [0.0; 2],
        })
    }

    /// Let the device settle on its contacts (fixed steps of `engine.dt`),
    /// then start the tips from the settled state.
    pub(super) fn settle(&mut self) {
        let setup = self.setup;
        let g = self.gravity.length();
        let settle_steps = (setup.world.settle_time / setup.world.solver.dt).round() as usize;
        // Settle with gravity along the track normal for the first half, then
        // turn it smoothly to the tilted direction: a device put down on an
        // incline has loaded contacts before the downhill pull acts on it.
        // (Placed exactly touching, its contacts carry no load in the first
        // steps, and a tangential pull then would start a slide that static
        // friction, once loaded, should have prevented.)
        let normal = Vector::new(0.0, 0.0, -g);
        let gravity = self.gravity;
        let settle_gravity = |k: usize| -> Vector {
            if setup.world.release {
                return normal;
            }
            let s = ((2.0 * k as f64 / settle_steps.max(1) as f64) - 1.0).clamp(0.0, 1.0);
            let s = s * s * (3.0 - 2.0 * s);
            (normal * (1.0 - s) + gravity * s).normalize() * g
        };
        let level =
            setup.world.release || (setup.world.gravity[0] == 0.0 && setup.world.gravity[1] == 0.0);
        let at_rest = vec![0.0; setup.actuators.len()];
        for k in 0..settle_steps {
            let w = &self.world;
            let mut tips = tip_contacts(
                setup,
                w,
                &self.tracker,
                &self.last,
                &at_rest,
                &self.drives,
                setup.world.solver.dt,
            );
            if k < settle_steps / 2 || level {
                // Frictionless while the contacts load: otherwise the small
                // slides of touch-down are locked in by static friction as a
                // self-equilibrated pattern (measured on the tripod: ±0.04 N
                // along y and ±0.05 N across, 70–90 % of μ_s N), which makes
                // the legs break away one by one. Friction is on before the
                // tilt is ramped in, so a tilted device is held from the start.
                tips.iter_mut().for_each(|t| t.friction = 0.0);
            }
            self.last = self.solve(&tips, settle_gravity(k + 1));
        }
        self.tracker.stick_touching(&self.last);
        self.drives
            .start(setup, &self.world, &self.tracker, &self.last);
    }

    /// Drive from `t0` to `t1` (one base step `engine.dt`): in one step, or,
    /// with event location (`engine.min_dt`), in as many as it takes to
    /// place every stick/slip switch within a step of at most `min_dt` and
    /// to step onto the drive's turning points.
    ///
    /// Location is by rollback and prediction: a step in which any contact
    /// changes state is undone (the Rapier sets, narrow phase, islands and
    /// our contact and tip states are restored from a snapshot), the
    /// instant of the switch inside it is estimated
    /// ([`Stepper::switch_estimate`]: where the sliding speed reaches zero,
    /// or where the friction force reaches `μ_s N`), and the step is
    /// retaken up to half a floor before that instant; a step of one floor
    /// then takes the switch. A prediction the motion does not bear out
    /// (no switch in the floor step, or a switch before it) narrows the
    /// step known to hold the switch: from there the rest of it is halved,
    /// or a new prediction made, until the switching step is at the floor.
    /// The rest of the base step is then taken whole (and cut again if
    /// another switch falls in it).
    ///
    /// The snapshot is skipped when no switch can happen in the step (see
    /// [`Stepper::switch_possible`]): cloning the world costs about as much
    /// as a step.
    pub(super) fn advance(&mut self, t0: f64, t1: f64) {
        self.stick_time.iter_mut().for_each(|s| *s = 0.0);
        self.velocity_range = [f64::INFINITY, f64::NEG_INFINITY];
        let Some(floor) = self.setup.world.solver.min_dt else {
            let before = self.tracker.states().to_vec();
            self.step(t1, t1 - t0);
            self.counts.taken += 1;
            self.log_switches(&before, t1);
            self.count_stick(t1 - t0);
            self.note_velocity();
            return;
        };
        let base = t1 - t0;
        let (mut t, mut h) = (t0, base);
        // Once a switch has been found in this base step, every piece of
        // it is snapshotted (the guard's rate is no guide there).
        let mut locating = false;
        // The switch being located: its predicted instant and the end of
        // the shortest step known to hold it, s.
        let mut target: Option<(f64, f64)> = None;
        while t1 - t > 0.5 * floor {
            let end = self.step_end(t, h, t1, floor);
            let step = end - t;
            let before = self.tracker.states().to_vec();
            let samples = self.last.clone();
            // A step within 1.5 floors counts as at the floor (so the
            // location, whose end may snap onto `t1`, always terminates).
            let above_floor = step > 1.5 * floor;
            let guarded = locating || self.switch_possible(step) || self.turn_possible(step);
            let snapshot = (above_floor && guarded).then(|| self.snapshot());
            self.step(end, step);
            let switched =
                self.tracker.states() != before.as_slice() || self.tracker.any_reversed();
            match (switched, snapshot) {
                (true, Some(s)) => {
                    let at = t + self.switch_estimate(&samples, &before) * step;
                    self.restore(s);
                    self.counts.rejected += 1;
                    locating = true;
                    target = Some((at, end));
                    // At most three quarters of the rejected step, so that
                    // a run of poor predictions still closes in on it.
                    h = approach(at - t, floor).min(0.75 * step);
                    continue;
                }
                (true, None) if above_floor => self.counts.unlocated += 1,
                (false, Some(s)) => {
                    let turn = self.sliding_turn(&samples, &before);
                    if turn > TURN_MAX {
                        // The friction direction is held through a step:
                        // retake it short enough to follow the turn.
                        self.restore(s);
                        self.counts.rejected += 1;
                        locating = true;
                        h = (0.7 * TURN_MAX / turn * step).max(floor);
                        continue;
                    }
                }
                _ => {}
            }
            self.note_rates(&samples, step);
            self.since_switch = if switched { 0 } else { self.since_switch + 1 };
            self.count_stick(step);
            self.note_velocity();
            self.counts.taken += 1;
            if step < base * (1.0 - 1e-9) {
                self.counts.refined += 1;
            }
            t = end;
            if switched {
                self.log_switches(&before, end);
                h = t1 - t;
                target = None;
            } else if target.is_some_and(|(_, bound)| t >= bound - 0.5 * floor) {
                // The step that held the switch is behind without it (the
                // retaken pieces moved differently): nothing left to
                // locate there, so the rest of the base step, guarded.
                target = None;
                h = t1 - t;
            } else if let Some((at, bound)) = target {
                h = if t < at - 0.25 * floor {
                    approach(at - t, floor)
                } else {
                    // Past the predicted instant without the switch: halve
                    // what is left of the step that holds it.
                    let half = (0.5 * (bound - t)).max(floor);
                    target = Some((t + half, bound));
                    half
                };
            }
        }
    }

    /// Where, as a fraction of the step just taken (and about to be rolled
    /// back), the first of its switches most likely fell, from the
    /// contacts before it (`samples`, states `before`) and after it
    /// (`self.last`): a slipping contact that re-stuck, where its sliding
    /// speed along its old direction crossed `v_tol` (linear in between);
    /// a sticking contact that broke away, where its friction force would
    /// reach `μ_s N` at the rate it rose over the step before (the middle
    /// of the step when it was not rising, or when an estimate falls
    /// outside the step).
    fn switch_estimate(&self, samples: &[ContactSample], before: &[bool]) -> f64 {
        let states = self.tracker.states();
        let v_tol = self.tracker.v_tol();
        let fraction = |i: usize| -> f64 {
            let (old, new) = (&samples[i], &self.last[i]);
            let s0 = Vector::from(old.sliding);
            if !before[i] {
                let a = s0.length();
                let b = Vector::from(new.sliding).dot(s0) / a.max(f64::MIN_POSITIVE);
                return if a - b > 0.0 {
                    (a - v_tol) / (a - b)
                } else {
                    0.5
                };
            }
            let step = self.params.dt;
            let ratio = self.friction_ratio(i, old);
            let rise = self.ratio_rate[i] * step;
            if rise > 0.0 {
                (1.0 - ratio) / rise
            } else {
                0.5
            }
        };
        let inside = |x: f64| if (0.0..1.0).contains(&x) { x } else { 0.5 };
        (0..states.len())
            .filter(|&i| states[i] != before[i] || self.tracker.reversed(i))
            .map(|i| inside(fraction(i)))
            .fold(1.0, f64::min)
    }

    /// Contact `i`'s friction force over its static limit `μ_s N` (with
    /// its tip's wear scale) in `sample`.
    fn friction_ratio(&self, i: usize, sample: &ContactSample) -> f64 {
        let limit = static_limit(self.setup, &self.world, i, sample.normal_force);
        if limit > 0.0 {
            Vector::from(sample.friction).length() / limit
        } else {
            0.0
        }
    }

    /// After an accepted step of `step` s from the contacts `samples`: how
    /// fast each contact's sliding velocity and friction ratio changed.
    fn note_rates(&mut self, samples: &[ContactSample], step: f64) {
        for (i, (old, new)) in samples.iter().zip(&self.last).enumerate() {
            let (s0, s1) = (Vector::from(old.sliding), Vector::from(new.sliding));
            let change = s1 - s0;
            self.sliding_rate[i] = change.length() / step;
            let along = s0.normalize_or_zero();
            self.turning_rate[i] = (change - along * along.dot(change)).length() / step;
            self.ratio_rate[i] = (self.friction_ratio(i, new) - self.friction_ratio(i, old)) / step;
        }
    }

    /// Add an accepted step of `h` s to the stick time of every contact
    /// that sticks after it (and to "any" if one does).
    fn count_stick(&mut self, h: f64) {
        let states = self.tracker.states();
        for (i, _) in states.iter().enumerate().filter(|(_, &s)| s) {
            self.stick_time[i + 1] += h;
        }
        if states.iter().any(|&s| s) {
            self.stick_time[0] += h;
        }
    }

    /// Widen the base step's velocity range by the velocity after the
    /// piece just accepted.
    fn note_velocity(&mut self) {
        let v = self.velocity_y();
        let [lo, hi] = &mut self.velocity_range;
        *lo = lo.min(v);
        *hi = hi.max(v);
    }

    /// The stick shares of the base step of `base` s just advanced: any
    /// contact, then each (see [`EngineRun::stick_share`]).
    fn stick_shares(&self, base: f64) -> impl Iterator<Item = f64> + '_ {
        self.stick_time.iter().map(move |t| (t / base).min(1.0))
    }

    /// Drive from `t0` to `t1` on the base grid (multiples of `engine.dt`),
    /// with a shorter first or last step where `t0` or `t1` falls between
    /// grid points. A gap shorter than [`SLIVER`] base steps, to `t1` or
    /// to a grid point, is no step: it is rounding in the caller's clock.
    pub(super) fn drive_between(&mut self, t0: f64, t1: f64) {
        let dt = self.setup.world.solver.dt;
        let mut t = t0;
        while t1 - t > SLIVER * dt {
            let next = ((t / dt + SLIVER).floor() + 1.0) * dt;
            let end = if next > t1 - SLIVER * dt { t1 } else { next };
            self.advance(t, end);
            t = end;
        }
    }

    /// The moving body's centre of mass along the device's y axis, m.
    pub(super) fn position_y(&self) -> f64 {
        self.world.bodies[self.world.moving].center_of_mass().y
    }

    /// Play a closed loop's voltages from `origin` s on
    /// ([`super::actuation::TipDrives::set_program`]).
    pub(super) fn set_program(
        &mut self,
        origin: f64,
        volts: Vec<crate::piezo::SampledSignal>,
        cross: Option<Vec<crate::piezo::SampledSignal>>,
        held: bool,
    ) {
        self.drives.set_program(origin, volts, cross, held);
    }

    /// Put the voltage-driven tips at rest under `volts` (V, one per
    /// signal; [`super::actuation::TipDrives::rest_under`]).
    pub(super) fn rest_tips(&mut self, volts: &[f64]) {
        self.drives.rest_under(self.setup, volts);
    }

    /// The moving body's velocity along the device's y axis, m/s.
    pub(super) fn velocity_y(&self) -> f64 {
        self.world.bodies[self.world.moving].linvel().y
    }

    /// Set the moving body's velocity along y to `v` m/s, every other
    /// state as it is: the touching contacts' sliding velocities change
    /// with it (each tip's body or the body it touches is the moving one),
    /// and with them their stick/slip states.
    pub(super) fn set_velocity_y(&mut self, v: f64) {
        let moving = self.world.moving;
        let body = &mut self.world.bodies[moving];
        let mut linvel = body.linvel();
        let dv = Vector::new(0.0, v - linvel.y, 0.0);
        linvel.y = v;
        body.set_linvel(linvel, true);
        for (i, s) in self.last.iter_mut().enumerate() {
            if !s.touching {
                continue;
            }
            let n = Vector::from(s.normal);
            let sign = if self.world.driven[i].body == moving {
                1.0
            } else {
                -1.0
            };
            let sliding = Vector::from(s.sliding) + (dv - n * n.dot(dv)) * sign;
            s.sliding = sliding.into();
            self.tracker.kick(i, sliding);
            s.stick = self.tracker.sticks(i);
        }
        // A switch is likely right after the kick: let the guard snapshot.
        self.since_switch = 0;
    }

    /// Whether a contact may switch in a step of `h` s: right after a
    /// switch, while any touching contact sticks (break-away depends on
    /// forces the solver has yet to find), or when a slipping contact's
    /// sliding speed is within reach of zero — twice what its last rate of
    /// change would take off in `h`, plus twice the tolerance (the drive is
    /// C³, so that rate changes little within a step).
    fn switch_possible(&self, h: f64) -> bool {
        if self.since_switch < 2 {
            return true;
        }
        let v_tol = self.tracker.v_tol_rate() * h;
        self.last
            .iter()
            .zip(&self.sliding_rate)
            .enumerate()
            .any(|(i, (s, rate))| {
                s.touching
                    && (self.tracker.sticks(i)
                        || Vector::from(s.sliding).length() <= 2.0 * (rate * h + v_tol))
            })
    }

    /// Whether a contact sliding in two dimensions may turn its sliding
    /// direction by more than [`TURN_MAX`] in a step of `h` s: its sliding
    /// velocity, changing at its last rate, could turn by twice that.
    fn turn_possible(&self, h: f64) -> bool {
        self.last.iter().enumerate().any(|(i, s)| {
            let speed = Vector::from(s.sliding).length();
            s.touching
                && !self.tracker.sticks(i)
                && self.turning_rate[i] > 1e-2 * self.sliding_rate[i]
                && speed * TURN_MAX <= 2.0 * self.sliding_rate[i] * h
        })
    }

    /// The largest angle (rad) by which a contact that slipped through the
    /// step just taken (from `samples`, states `before`) turned its sliding
    /// direction while sliding in two dimensions: its sliding velocity,
    /// linear over the step, passed no closer than `v_tol` to zero (a pass
    /// through zero is a reversal along one line, the switch logic's).
    fn sliding_turn(&self, samples: &[ContactSample], before: &[bool]) -> f64 {
        let states = self.tracker.states();
        let v_tol = self.tracker.v_tol();
        (0..samples.len())
            .filter(|&i| !before[i] && !states[i] && samples[i].touching && self.last[i].touching)
            .map(|i| {
                (
                    Vector::from(samples[i].sliding),
                    Vector::from(self.last[i].sliding),
                )
            })
            .filter(|&(a, b)| closest_approach(a, b) > v_tol)
            .map(|(a, b)| a.angle_between(b))
            .fold(0.0, f64::max)
    }

    /// Where a step from `t` of at most `h` ends: not past `t1` (nor within
    /// half the floor of it) and not past the next turning point of any
    /// actuator's drive.
    fn step_end(&self, t: f64, h: f64, t1: f64, floor: f64) -> f64 {
        let mut end = if t1 - (t + h) < 0.5 * floor {
            t1
        } else {
            t + h
        };
        for a in &self.setup.actuators {
            let turn = a.drive.piece(t + 0.5 * floor).end;
            if turn < end - 0.5 * floor {
                end = turn;
            }
        }
        end
    }

    /// One driven step of `h` s ending at `t_end`.
    fn step(&mut self, t_end: f64, h: f64) {
        let setup = self.setup;
        self.params.dt = h;
        // Impose the tip velocity at the end of the step: the solver works on
        // end-of-step velocities (as the fixed-step reference does).
        let speeds = self
            .drives
            .speeds(setup, &self.world, &self.tracker, t_end, h);
        let tips = tip_contacts(
            setup,
            &self.world,
            &self.tracker,
            &self.last,
            &speeds,
            &self.drives,
            h,
        );
        let mut samples = self.solve(&tips, self.gravity);
        self.drives
            .measure(setup, &self.world, &mut self.tracker, &mut samples, h);
        self.tracker.note_drift(&samples, h);
        self.last = samples;
    }

    /// One Rapier step of `params.dt` with the tips imposing `tips` under
    /// `gravity`; the contacts measured after it (tracker advanced).
    fn solve(&mut self, tips: &[TipContact], gravity: Vector) -> Vec<ContactSample> {
        self.hooks.set(tips);
        let readback = self
            .sim
            .step(&mut self.world, &self.params, gravity, &self.hooks);
        let w: Vec<Vector> = tips.iter().map(|t| t.velocity).collect();
        self.tracker
            .update(&self.world, &self.sim.narrow, &w, &self.params, &readback)
    }

    /// Record the contacts whose state differs from `before` after the
    /// step ending at `t`, and those that reversed in it.
    fn log_switches(&mut self, before: &[bool], t: f64) {
        let now = self.tracker.states();
        for (contact, (&was, &is)) in before.iter().zip(now).enumerate() {
            let reversal = self.tracker.reversed(contact);
            if was != is || reversal {
                self.switches.push(Switch {
                    t,
                    contact,
                    stick: is,
                    reversal,
                });
            }
        }
    }

    fn snapshot(&self) -> Snapshot {
        Snapshot {
            bodies: self.world.bodies.clone(),
            colliders: self.world.colliders.clone(),
            joints: self.world.joints.clone(),
            sim: self.sim.clone(),
            tracker: self.tracker.clone(),
            drives: self.drives.clone(),
            last: self.last.clone(),
        }
    }

    fn restore(&mut self, s: Snapshot) {
        self.world.bodies = s.bodies;
        self.world.colliders = s.colliders;
        self.world.joints = s.joints;
        self.sim = s.sim;
        self.tracker = s.tracker;
        self.drives = s.drives;
        self.last = s.last;
    }
}

/// The next step towards a switch predicted `ahead` s from now: to half a
/// floor before it (so that a step of one floor then takes it), or one
/// floor when it is that close.
fn approach(ahead: f64, floor: f64) -> f64 {
    (ahead - 0.5 * floor).max(floor)
}

/// Preload springs: constant forces on the moving body above each actuator's
/// spheres (user forces persist across Rapier steps).
fn apply_preload(setup: &EngineSetup, world: &mut World) {
    let Some(forces) = &setup.world.preload else {
        return;
    };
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
    h: f64,
) -> Vec<TipContact> {
    world
        .driven
        .iter()
        .enumerate()
        .map(|(i, d)| {
            let a = &setup.actuators[d.actuator];
            let speed = speeds[d.actuator];
            let axis = world.bodies[d.body].rotation() * Vector::new(d.axis.x, d.axis.y, d.axis.z);
            let (margin, breakaway) = drives.contact_terms(i);
            let kinetic = match breakaway {
                Some(dir) => Some((dir, 1.0)),
                None => tracker.slip_friction(i, &last[i], axis * speed, h),
            };
            let direction = kinetic.map(|(dir, _)| dir);
            let slipping = !tracker.sticks(i) && direction.is_some();
            let mu = if slipping {
                setup.world.mu_k * kinetic.map_or(1.0, |(_, share)| share)
            } else {
                setup.world.mu_s * margin
            };
            TipContact {
                velocity: axis * speed,
                friction: mu * a.friction_scale,
                slip: direction.filter(|_| slipping),
                anchor: if slipping || !drives.held() {
                    Vector::ZERO
                } else {
                    tracker.anchor_velocity(i, setup.world.solver.dt, h)
                },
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

/// Rapier's per-world state other than bodies, colliders and joints (the
/// pipeline holds only scratch buffers, so a clone starts it empty).
#[derive(Default)]
struct Simulation {
    /// The length of the last step, s (0 before the first): what the
    /// contacts' warm-start impulses were accumulated over.
    last_dt: f64,
    pipeline: PhysicsPipeline,
    islands: IslandManager,
    broad: BroadPhaseBvh,
    narrow: NarrowPhase,
    multibody_joints: MultibodyJointSet,
    soft_bodies: SoftBodySet,
    ccd: CCDSolver,
}

impl Clone for Simulation {
    fn clone(&self) -> Self {
        Simulation {
            last_dt: self.last_dt,
            pipeline: PhysicsPipeline::default(),
            islands: self.islands.clone(),
            broad: self.broad.clone(),
            narrow: self.narrow.clone(),
            multibody_joints: self.multibody_joints.clone(),
            soft_bodies: self.soft_bodies.clone(),
            ccd: self.ccd.clone(),
        }
    }
}

impl Simulation {
    /// One step of `params.dt` s; returns the parameters of the last
    /// Rapier call, which the contact impulses read back belong to.
    ///
    /// Rapier warm-starts each contact with the impulse of the previous
    /// step's last substep whatever that step's length; after a much
    /// longer step (event location shortens a 2e-5 s step to a 1e-7 s
    /// floor in one go) that start is the old impulse, up to 200 times
    /// what the short step's substep needs, and with several coupled
    /// contacts one iteration per substep does not take the excess back:
    /// the stage's loads jumped threefold in such a step and the sliding
    /// was kicked sideways. Rapier's only handle, `warmstart_coefficient`,
    /// scales every substep's warm start, so a step that shrinks by more
    /// than [`WARM_START_SHRINK`] takes its first substep as a call of its
    /// own, scaled by the ratio of the substep lengths, and the rest at 1.
    fn step(
        &mut self,
        world: &mut World,
        params: &IntegrationParameters,
        gravity: Vector,
        hooks: &TipHooks,
    ) -> IntegrationParameters {
        let substeps = params.num_solver_iterations;
        let ratio = params.dt / self.last_dt;
        self.last_dt = params.dt;
        // (The first step has no last one: the ratio is infinite.)
        let shrinks = ratio < 1.0 / WARM_START_SHRINK;
        if substeps < 2 || !shrinks {
            self.call(world, params, gravity, hooks);
            return *params;
        }
        let substep = params.dt / substeps as f64;
        let first = IntegrationParameters {
            dt: substep,
            num_solver_iterations: 1,
            warmstart_coefficient: params.warmstart_coefficient * ratio,
            ..*params
        };
        self.call(world, &first, gravity, hooks);
        let rest = IntegrationParameters {
            dt: params.dt - substep,
            num_solver_iterations: substeps - 1,
            ..*params
        };
        self.call(world, &rest, gravity, hooks);
        rest
    }

    fn call(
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
