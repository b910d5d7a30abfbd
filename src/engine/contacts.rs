//! Per-contact measurements and the stick/slip state machine of the 3-D
//! engine.
//!
//! After each step, for every driven collider: the normal force and the
//! friction force (contact impulses / dt, summed over its contact points),
//! and the sliding velocity of the tip surface over the other body at the
//! contact (tangential part of `v_tip_body + w − v_other`).
//!
//! States (thresholds, SI): a sticking contact keeps μ_s in the solver; it
//! **breaks away** when the solver lets it slide faster than `v_tol`, which
//! happens only once the force needed exceeds `μ_s N`. A slipping contact
//! uses μ_k; it **re-sticks** when its sliding speed drops below `v_tol` or
//! its sliding direction reverses within a step. `v_tol = ½ μ_k g dt` is half
//! the sliding-speed change one step of kinetic friction produces, so a
//! slipping contact cannot pass through zero without being caught, while a
//! sticking contact's solver residual (≪ 1e-9 m/s) stays far below it. `dt`
//! is the step just taken: with event location (see [`super::run`]) steps
//! shrink near a switch, and so does the tolerance.

use super::build::World;
use rapier3d_f64::geometry::{NarrowPhase, PairContacts};
use rapier3d_f64::math::Vector;

/// One driven contact after a step.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ContactSample {
    /// Contact point (mean over the manifold points), world frame, m.
    pub point: [f64; 3],
    /// Normal force on the tip's body, N.
    pub normal_force: f64,
    /// Direction of that normal force, world frame (unit; zero when not touching).
    pub normal: [f64; 3],
    /// Friction force on the tip's body, world frame, N.
    pub friction: [f64; 3],
    /// Sliding velocity of the tip surface over the other body, m/s.
    pub sliding: [f64; 3],
    /// Velocity the actuator gives the tip surface relative to its body in
    /// this step (world frame), m/s.
    pub tip_velocity: [f64; 3],
    /// Whether the contact sticks after this step.
    pub stick: bool,
    /// Whether the tip touches anything.
    pub touching: bool,
    /// The body the tip touches (if any).
    pub other_body: Option<rapier3d_f64::dynamics::RigidBodyHandle>,
}

/// Stick/slip memory of every driven contact.
#[derive(Clone, Debug)]
pub struct ContactTracker {
    stick: Vec<bool>,
    last_sliding: Vec<Vector>,
    /// `v_tol` per second of step, m/s².
    v_tol_rate: f64,
    /// The step last measured, s.
    step: f64,
}

impl ContactTracker {
    /// `n` contacts, all sticking (at rest) to begin with; `v_tol_rate`
    /// times the step is the tolerance (`½ μ_k g`, m/s²), `dt` the first step.
    pub fn new(n: usize, v_tol_rate: f64, dt: f64) -> Self {
        ContactTracker {
            stick: vec![true; n],
            last_sliding: vec![Vector::ZERO; n],
            v_tol_rate,
            step: dt,
        }
    }

    /// The stick/slip state of every contact.
    pub fn states(&self) -> &[bool] {
        &self.stick
    }

    /// Mark every touching contact as sticking (the device is at rest).
    pub fn stick_touching(&mut self, samples: &[ContactSample]) {
        for (i, s) in samples.iter().enumerate() {
            self.stick[i] = s.touching;
            self.last_sliding[i] = Vector::ZERO;
        }
    }

    /// Whether contact `i` sticks.
    pub fn sticks(&self, i: usize) -> bool {
        self.stick[i]
    }

    /// `v_tol` per second of step, m/s².
    pub fn v_tol_rate(&self) -> f64 {
        self.v_tol_rate
    }

    /// Sliding speed below which a contact counts as sticking after the
    /// step last measured, m/s.
    pub fn v_tol(&self) -> f64 {
        self.v_tol_rate * self.step
    }

    /// Impose contact `i`'s state (a group decision, see
    /// [`super::actuation`]).
    pub fn set_stick(&mut self, i: usize, stick: bool) {
        self.stick[i] = stick;
    }

    /// Contact `i`'s sliding velocity was changed to `sliding` from outside
    /// the step (a Poincaré map sets the body's velocity): its state follows
    /// the new sliding speed, and its reversal test starts from it.
    pub fn kick(&mut self, i: usize, sliding: Vector) {
        self.stick[i] = sliding.length() <= self.v_tol();
        self.last_sliding[i] = sliding;
    }

    /// Measure every driven contact after a step and advance its state.
    pub fn update(
        &mut self,
        world: &World,
        narrow: &NarrowPhase,
        tip_velocity: &[Vector],
        params: &rapier3d_f64::dynamics::IntegrationParameters,
    ) -> Vec<ContactSample> {
        self.step = params.dt;
        let v_tol = self.v_tol();
        (0..world.driven.len())
            .map(|i| {
                let mut s = measure(world, narrow, i, tip_velocity[i], params);
                s.tip_velocity = tip_velocity[i].into();
                let v = Vector::from(s.sliding);
                let speed = v.length();
                let reversed = v.dot(self.last_sliding[i]) < 0.0;
                self.stick[i] = if self.stick[i] {
                    speed <= v_tol
                } else {
                    speed <= v_tol || reversed
                };
                if !s.touching {
                    self.stick[i] = false;
                }
                self.last_sliding[i] = v;
                s.stick = self.stick[i];
                s
            })
            .collect()
    }
}

fn measure(
    world: &World,
    narrow: &NarrowPhase,
    i: usize,
    w: Vector,
    params: &rapier3d_f64::dynamics::IntegrationParameters,
) -> ContactSample {
    let dt = params.dt;
    let tip = &world.driven[i];
    let mut out = ContactSample::default();
    let (mut normal_impulse, mut friction_impulse, mut point_sum, mut count) =
        (0.0, Vector::ZERO, Vector::ZERO, 0.0);
    let mut normal = Vector::ZERO;
    let mut other_body = None;
    for pair in narrow.contact_pairs_with(tip.collider) {
        let PairContacts::Rigid(rigid) = &pair.contacts else {
            continue;
        };
        // Impulses are "applied to the first collider's body": flip for collider 2.
        let sign = if pair.collider1 == tip.collider {
            1.0
        } else {
            -1.0
        };
        let other = if sign > 0.0 {
            pair.collider2
        } else {
            pair.collider1
        };
        let c1 = &world.colliders[pair.collider1];
        for m in &rigid.manifolds {
            for p in &m.points {
                if p.data.impulse == 0.0 && p.dist > 0.0 {
                    continue;
                }
                let n = m.data.normal;
                normal_impulse += p.data.impulse;
                friction_impulse += p.data.warmstart_tangent_world * sign;
                normal += n * p.data.impulse * sign;
                point_sum += c1.position() * p.local_p1;
                count += 1.0;
            }
        }
        other_body = world.colliders[other].parent();
    }
    if count == 0.0 {
        return out;
    }
    let point = point_sum / count;
    let bodies = &world.bodies;
    let v_tip = bodies[tip.body].velocity_at_point(point) + w;
    let v_other = other_body.map_or(Vector::ZERO, |b| bodies[b].velocity_at_point(point));
    let n = if normal.length() > 0.0 {
        normal.normalize()
    } else {
        Vector::Z
    };
    let rel = v_tip - v_other;
    let sliding = rel - n * n.dot(rel);
    out.point = point.into();
    out.normal = n.into();
    out.normal_force = normal_impulse / dt;
    // The stored friction impulse is that of one solver substep.
    out.friction = (friction_impulse * params.num_solver_iterations as f64 / dt).into();
    out.other_body = other_body;
    out.sliding = sliding.into();
    out.touching = true;
    out
}
