//! Contact hooks: the piezo-tip kinematics and the static/kinetic choice.
//!
//! Rapier solves each contact's friction so that the relative tangential
//! velocity `v₂ − v₁` at the contact equals the solver contact's
//! `tangent_velocity`, within the Coulomb cone `μ N`. A driven tip's surface
//! moves with velocity `w` (actuator axis × tip velocity) relative to its
//! body, so "no sliding" means `v_tip_body + w = v_other`: the hook writes
//! `tangent_velocity = +w` when the tip is collider 1 and `−w` when it is
//! collider 2 (tangential part only). The friction coefficient of the
//! manifold is set to μ_s while the contact sticks and μ_k while it slips
//! ([`super::contacts`] keeps that state), times the tip's wear scale; a
//! slipping contact's μ_k is also scaled by the share of it that the
//! sliding's mean direction over the step keeps (below 1 where the
//! sliding turns or reverses within the step:
//! [`super::contacts::ContactTracker::slip_friction`]).
//!
//! Slipping contacts need one more step. Rapier solves a contact's two
//! friction components together, `Δλ = −K_t⁻¹ Δv`, and then caps `|λ|` at
//! `μ N`; when the effective-mass matrix `K_t` is anisotropic (contacts far
//! from the centre of mass, as the tripod's outer legs) the capped impulse
//! is not opposite to the sliding: measured 32° off, losing 12 % of the
//! braking. Coulomb's law needs it exactly opposite. For a slipping contact
//! the hook therefore sets the target relative velocity to a large multiple
//! of `K_t ŝ` (ŝ: sliding direction of body 1 over body 2): the solver's
//! update is then `−K_t⁻¹ K_t ŝ C = −C ŝ`, capped at `μ_k N`, i.e. exactly
//! kinetic Coulomb friction, still implicit (stable) in the normal force.
//!
//! The hooks also filter contact pairs by reach. Rapier's broad phase
//! pairs colliders whose bounding boxes, fattened by a skin of 4 % of the
//! length unit (4 cm in SI), overlap: on the stage 27 pairs, of which 4
//! (sphere on flank) ever have a contact point; on the tripod 8, of which
//! 3. The narrow phase ran a full manifold computation (cuboid–cuboid
//! separating-axis tests, mostly) for every one of them every step.
//! [`PhysicsHooks::filter_contact_pair`] drops a pair for the step when
//! the gap between its colliders' tight bounding boxes exceeds the
//! contact prediction distance: that gap never exceeds the true distance,
//! so a dropped pair is one for which Rapier would have made no contact
//! point — the results are unchanged (bit-identical, tested).

use rapier3d_f64::dynamics::RigidBody;
use rapier3d_f64::geometry::{Aabb, ColliderHandle, SolverFlags};
use rapier3d_f64::math::Vector;
use rapier3d_f64::pipeline::{ContactModificationContext, PairFilterContext, PhysicsHooks};
use std::sync::Mutex;

/// What the hook imposes at one driven collider during the next step.
#[derive(Clone, Copy, Debug, Default)]
pub struct TipContact {
    /// Surface velocity of the tip relative to its body, world frame, m/s.
    pub velocity: Vector,
    /// Friction coefficient to use, times wear: μ_s, or μ_k times the
    /// share of it the step's mean sliding direction keeps
    /// ([`super::contacts::ContactTracker::slip_friction`]).
    pub friction: f64,
    /// While slipping: direction in which the tip surface slides over the
    /// other body (world frame, unit); `None` while sticking.
    pub slip: Option<Vector>,
    /// While sticking: the anchor's correction added to `velocity` in the
    /// solver only ([`super::contacts::ContactTracker::anchor_velocity`]),
    /// world frame, m/s.
    pub anchor: Vector,
}

/// Target speed that makes the friction solve saturate along `K_t ŝ`, m/s:
/// far above any sliding speed of a stepper (< 1 m/s).
const SATURATING_SPEED: f64 = 1.0e3;

/// `K ŝ` of one body at contact point `p`: `m⁻¹ ŝ + (I⁻¹ (r × ŝ)) × r`.
fn effective_mass_times(body: &RigidBody, p: Vector, s: Vector) -> Vector {
    if !body.is_dynamic() {
        return Vector::ZERO;
    }
    let mp = body.mass_properties();
    let r = p - mp.world_com;
    let i = &mp.effective_world_inv_inertia;
    let a = r.cross(s);
    let ia = Vector::new(
        i.m11 * a.x + i.m12 * a.y + i.m13 * a.z,
        i.m12 * a.x + i.m22 * a.y + i.m23 * a.z,
        i.m13 * a.x + i.m23 * a.y + i.m33 * a.z,
    );
    mp.effective_inv_mass * s + ia.cross(r)
}

/// The hooks' shared state: one entry per driven collider.
#[derive(Debug, Default)]
pub struct TipHooks {
    /// Driven slot of each collider, indexed by the collider's arena index
    /// (the hook runs for every solver contact each step: a direct look-up,
    /// not a hash).
    index: Vec<Option<usize>>,
    tips: Mutex<Vec<TipContact>>,
    /// Gap below which a pair of colliders is handed to the narrow phase,
    /// m (the contact prediction distance).
    reach: f64,
}

impl Clone for TipHooks {
    fn clone(&self) -> Self {
        TipHooks {
            index: self.index.clone(),
            tips: Mutex::new(self.tips.lock().expect("hook state lock").clone()),
            reach: self.reach,
        }
    }
}

impl TipHooks {
    /// Hooks for the driven colliders `colliders` (in order); pairs farther
    /// apart than `reach` m get no contact computation.
    pub fn new(colliders: &[ColliderHandle], reach: f64) -> Self {
        let arena = |c: &ColliderHandle| c.into_raw_parts().0 as usize;
        let mut index = vec![None; colliders.iter().map(|c| arena(c) + 1).max().unwrap_or(0)];
        for (i, c) in colliders.iter().enumerate() {
            index[arena(c)] = Some(i);
        }
        TipHooks {
            index,
            tips: Mutex::new(vec![TipContact::default(); colliders.len()]),
            reach,
        }
    }

    /// The driven slot of collider `c`, if it is driven.
    fn slot(&self, c: ColliderHandle) -> Option<usize> {
        let (i, _) = c.into_raw_parts();
        self.index.get(i as usize).copied().flatten()
    }

    /// Set what each driven collider imposes during the next step.
    pub fn set(&self, tips: &[TipContact]) {
        self.tips
            .lock()
            .expect("hook state lock")
            .copy_from_slice(tips);
    }
}

/// Distance between two axis-aligned boxes, m (0 when they overlap): a
/// lower bound on the distance between any shapes they contain.
fn box_gap(a: &Aabb, b: &Aabb) -> f64 {
    let gap = (a.mins - b.maxs).max(b.mins - a.maxs).max(Vector::ZERO);
    gap.length()
}

impl PhysicsHooks for TipHooks {
    fn filter_contact_pair(&self, context: &PairFilterContext) -> Option<SolverFlags> {
        let aabb = |c: ColliderHandle| context.colliders[c].compute_aabb();
        let gap = box_gap(&aabb(context.collider1), &aabb(context.collider2));
        (gap <= self.reach).then(SolverFlags::default)
    }

    fn modify_solver_contacts(&self, context: &mut ContactModificationContext) {
        let (slot, sign) = match (self.slot(context.collider1), self.slot(context.collider2)) {
            (Some(i), _) => (i, 1.0),
            (None, Some(i)) => (i, -1.0),
            (None, None) => return,
        };
        let tip = self.tips.lock().expect("hook state lock")[slot];
        let bodies = context.bodies;
        let (b1, b2) = (context.rigid_body1, context.rigid_body2);
        let Some(manifold) = context.rigid_mut() else {
            return;
        };
        *manifold.friction = tip.friction;
        let n = *manifold.normal;
        let tangential = |v: Vector| v - n * n.dot(v);
        for contact in manifold.solver_contacts.iter_mut() {
            contact.tangent_velocity = match tip.slip {
                None => tangential(tip.velocity + tip.anchor) * sign,
                Some(dir) => {
                    // Sliding of body 1 over body 2.
                    let s = dir * sign;
                    let p = contact.anchor1;
                    let k: Vector = [b1, b2]
                        .iter()
                        .flatten()
                        .map(|h| effective_mass_times(&bodies[*h], p, s))
                        .fold(Vector::ZERO, |acc, v| acc + v);
                    let t = tangential(k);
                    if t.length() > 0.0 {
                        t.normalize() * SATURATING_SPEED
                    } else {
                        tangential(tip.velocity) * sign
                    }
                }
            };
        }
    }
}
