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
//! uses μ_k, held against its sliding's mean direction over the step
//! ([`ContactTracker::slip_friction`]); it **re-sticks** when its sliding
//! speed drops below `v_tol` or its sliding direction reverses within a
//! step and static friction can hold it there
//! ([`ContactTracker::can_hold`]). A crossing that static friction cannot
//! hold is a **reversal**: the contact slides straight on the other way (an
//! event for the step control like a switch, see
//! [`ContactTracker::reversed`]). `v_tol = ½ μ_k g dt` is half
//! the sliding-speed change one step of kinetic friction produces, so a
//! slipping contact cannot pass through zero without being caught, while a
//! sticking contact's solver residual (≪ 1e-9 m/s) stays far below it. `dt`
//! is the step just taken: with event location (see [`super::run`]) steps
//! shrink near a switch, and so does the tolerance.

use super::build::World;
use rapier3d_f64::dynamics::RigidBodyHandle;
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
    /// Per contact: whether it slipped through the last step and came out
    /// slipping the other way (a reversal without a stick).
    reversed: Vec<bool>,
    /// Per contact: the translational part of its sliding velocity after
    /// the last step (the bodies' linear velocities and the tip's), m/s.
    last_translational: Vec<Vector>,
    /// Per contact: the largest change of its friction force at a
    /// reversal, over the normal force: `(μ_s + μ_k) × wear scale`.
    hold_span: Vec<f64>,
    /// Per contact: how fast the bodies changed its sliding velocity over
    /// the last step (its change less the tip's own), m/s².
    body_rate: Vec<Vector>,
    /// Per slipping contact: whether static friction could not hold it if
    /// its sliding came to zero now ([`Self::can_hold`] at its current
    /// direction and rate): it would slide straight through.
    slides_through: Vec<bool>,
    /// Per contact: the tip surface's velocity in the last step, m/s.
    last_tip: Vec<Vector>,
    /// Per contact: steps since it last stuck (0 while sticking).
    slipping_steps: Vec<usize>,
    /// `v_tol` per second of step, m/s².
    v_tol_rate: f64,
    /// The step last measured, s.
    step: f64,
    /// Per contact: how far it has slid since it last stuck, world frame,
    /// m (zero while it slips): the creep a stuck contact's anchor takes
    /// back ([`Self::anchor_velocity`]).
    drift: Vec<Vector>,
}

/// Time over which a sticking contact's anchor takes back its creep, in
/// base steps ([`ContactTracker::anchor_velocity`]).
pub const ANCHOR_STEPS: f64 = 10.0;

/// The largest anchor velocity, as a fraction of `v_tol`: the correction
/// must never by itself read as slip.
pub const ANCHOR_SHARE: f64 = 0.5;

impl ContactTracker {
    /// `n` contacts, all sticking (at rest) to begin with; `v_tol_rate`
    /// times the step is the tolerance (`½ μ_k g`, m/s²), `dt` the first step.
    /// `hold_span` holds each contact's `(μ_s + μ_k) × wear scale`
    /// ([`ContactTracker::can_hold`]).
    pub fn new(n: usize, v_tol_rate: f64, dt: f64, hold_span: Vec<f64>) -> Self {
        ContactTracker {
            stick: vec![true; n],
            last_sliding: vec![Vector::ZERO; n],
            reversed: vec![false; n],
            last_translational: vec![Vector::ZERO; n],
            body_rate: vec![Vector::ZERO; n],
            last_tip: vec![Vector::ZERO; n],
            slides_through: vec![false; n],
            slipping_steps: vec![0; n],
            hold_span,
            v_tol_rate,
            step: dt,
            drift: vec![Vector::ZERO; n],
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
            self.last_translational[i] = Vector::ZERO;
            self.reversed[i] = false;
            self.body_rate[i] = Vector::ZERO;
            self.slides_through[i] = false;
            self.slipping_steps[i] = 0;
            self.drift[i] = Vector::ZERO;
        }
    }

    /// After a step of `h` s whose stick/slip states are final (the group
    /// law included): add each sticking contact's sliding over the step
    /// to its drift; a slipping or free contact has none.
    pub fn note_drift(&mut self, samples: &[ContactSample], h: f64) {
        for (i, s) in samples.iter().enumerate() {
            self.drift[i] = if s.touching && self.stick[i] {
                self.drift[i] + Vector::from(s.sliding) * h
            } else {
                Vector::ZERO
            };
        }
    }

    /// The velocity, m/s, to add to sticking contact `i`'s tip surface in
    /// the solver (not in what is measured) so that its creep since it
    /// stuck is taken back over [`ANCHOR_STEPS`] base steps of `base` s,
    /// at most [`ANCHOR_SHARE`] of `v_tol` for a step of `h` s.
    ///
    /// Rapier's friction is a velocity constraint solved in a few
    /// iterations, so a "stuck" contact keeps a residual slide below
    /// `v_tol` that nothing takes back. On the lab stage under held
    /// voltages that residual walked the stage 0.16–0.2 µm/s (about 0.2 µm
    /// in 1.2 s), while Coulomb's stick allows none: at nanometre targets
    /// it broke the ±5 nm hold within 20 ms. The anchor is a Baumgarte
    /// term on the stick constraint's position: the surface slides back
    /// by what it crept, a slow shift the measured sliding still sees.
    pub fn anchor_velocity(&self, i: usize, base: f64, h: f64) -> Vector {
        let v = self.drift[i] / (ANCHOR_STEPS * base);
        let cap = ANCHOR_SHARE * self.v_tol_rate * h;
        if v.length() > cap {
            v * (cap / v.length())
        } else {
            v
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

    /// Whether contact `i` slipped through the last step and reversed its
    /// sliding direction without sticking: an event for the step control
    /// like a change of state.
    pub fn reversed(&self, i: usize) -> bool {
        self.reversed[i]
    }

    /// The kinetic friction of slipping contact `i` (after the last step:
    /// `sample`) through the next step of `h` s, its tip surface then
    /// moving at `tip_next` (m/s, world frame): the direction the hook
    /// holds the friction against, and the share of `μ_k N` it takes.
    ///
    /// Coulomb friction opposes the sliding at every instant, but the hook
    /// holds one direction through a step; so this is the mean of the
    /// sliding's unit vector over the step (in closed form), the sliding
    /// taken linear from now to its prediction at the step's end (the tip's
    /// known change plus the bodies' at their rate over the last step).
    /// Where the direction holds still that is the direction now, share 1;
    /// it differs in three places:
    /// - a contact that **slides through zero** within the step
    ///   ([`Self::can_hold`] false): it slides one way for part `f` of the
    ///   step and the other way after, so the mean friction is `1 − 2f` of
    ///   the kinetic one. Held one way through the whole step (the step
    ///   control shortens it only to `min_dt`), its impulse would be off by
    ///   up to `2 f μ_k N min_dt`: on the dual-mode stage both stacks cross
    ///   within ~0.1 µs, and which of them a floor step took first moved
    ///   the p2p velocity by up to 10 %.
    /// - a contact **sliding away from a reversal**: its sliding along the
    ///   motion is still tiny beside any sideways sliding (µm/s on the
    ///   stage's grooves), and the direction now would turn the friction
    ///   sideways for the whole step.
    /// - a **turning** slide (the rolled stage's contacts slide in two
    ///   dimensions): the direction now lags the turn by half a step.
    ///
    /// A contact predicted to cross zero that static friction can hold
    /// keeps the direction now: it will stick at the crossing, which the
    /// step control locates. So does a contact in its first step after a
    /// break-away: the bodies' rate over the break-away step is the
    /// solver's release, not a rate (used there, it moved the tripod's
    /// stick fraction at 100 µm by 1e-3 between floors).
    ///
    /// `None` when there is no sliding either way.
    pub fn slip_friction(
        &self,
        i: usize,
        sample: &ContactSample,
        tip_next: Vector,
        h: f64,
    ) -> Option<(Vector, f64)> {
        let now = Vector::from(sample.sliding);
        let n = Vector::from(sample.normal);
        let change = tip_next - Vector::from(sample.tip_velocity) + self.body_rate[i] * h;
        let next = now + change - n * n.dot(change);
        let held = !self.slides_through[i] && now.dot(next) < 0.0;
        if !held && self.slipping_steps[i] >= 2 {
            let mean = mean_unit(now, next);
            if let Some(dir) = mean.try_normalize() {
                return Some((dir, mean.length().min(1.0)));
            }
        }
        now.try_normalize().map(|d| (d, 1.0))
    }

    /// Whether any contact reversed in the last step ([`Self::reversed`]).
    pub fn any_reversed(&self) -> bool {
        self.reversed.iter().any(|&r| r)
    }

    /// Whether static friction could hold slipping contact `i` where its
    /// sliding along `sliding` comes to zero, at the rate that sliding
    /// changed over the last step of `step` s (`sample`: the contact after
    /// it; `load`: ΣN over the touching contacts of the body it drives).
    /// Asked of a contact that reversed in the step (along its old sliding)
    /// and, for [`Self::slip_friction`], of every slipping contact (along
    /// its sliding now). Holding it stops the relative motion, which
    /// changed at the rate ṡ while kinetic friction
    /// acted: the body it drives (mass `m`) must change its acceleration by
    /// `|ṡ|`. Its share of that, by load, is `m |ṡ| N_i / ΣN` (ΣN over the
    /// body's touching contacts, which stick together when they cross
    /// together, as a tripod's legs under one signal), and its friction can
    /// change by at most `(μ_s + μ_k) N_i` (from `μ_k N_i` one way to
    /// `μ_s N_i` the other): it holds when `|ṡ| ≤ (μ_s + μ_k) ΣN / m`, the
    /// 1-D models' `|ṡ| ≤ (μ_s + μ_k) g` on a level track. Beyond that it
    /// slides straight through into the other direction (the stage's
    /// stacks, whose tips turn at ~15 m/s² against the ~6 m/s² friction
    /// could take); treated as a stick that breaks away at once, its
    /// friction would depend on the step sequence near the crossing.
    pub fn can_hold(
        &self,
        i: usize,
        world: &World,
        sample: &ContactSample,
        load: f64,
        step: f64,
        sliding: Vector,
    ) -> bool {
        let Some(dir) = sliding.try_normalize() else {
            return true;
        };
        let Some(body) = driven_body(world, i, sample) else {
            return true;
        };
        let rate = (translational_sliding(world, i, sample) - self.last_translational[i])
            .dot(dir)
            .abs()
            / step;
        let inverse_mass = world.bodies[body]
            .mass_properties()
            .effective_inv_mass
            .dot(dir * dir);
        inverse_mass <= 0.0 || rate <= self.hold_span[i] * load * inverse_mass
    }

    /// Impose contact `i`'s state (a group decision, see
    /// [`super::actuation`]).
    pub fn set_stick(&mut self, i: usize, stick: bool) {
        self.stick[i] = stick;
        // A group that sticks at a crossing did not slide through it.
        self.reversed[i] &= !stick;
        if stick {
            self.slipping_steps[i] = 0;
        }
    }

    /// Contact `i`'s sliding velocity was changed to `sliding` from outside
    /// the step (a Poincaré map sets the body's velocity): its state follows
    /// the new sliding speed, and its reversal test starts from it.
    pub fn kick(&mut self, i: usize, sliding: Vector) {
        self.stick[i] = sliding.length() <= self.v_tol();
        // The kick moves the body as a whole: the translational part
        // changes with the sliding.
        self.last_translational[i] += sliding - self.last_sliding[i];
        self.last_sliding[i] = sliding;
        self.reversed[i] = false;
        self.body_rate[i] = Vector::ZERO;
        self.slipping_steps[i] = 0;
    }

    /// Measure every driven contact after a step of `params` (its impulses
    /// read back as those of the last Rapier call, `readback`) and advance
    /// its state.
    pub fn update(
        &mut self,
        world: &World,
        narrow: &NarrowPhase,
        tip_velocity: &[Vector],
        params: &rapier3d_f64::dynamics::IntegrationParameters,
        readback: &rapier3d_f64::dynamics::IntegrationParameters,
    ) -> Vec<ContactSample> {
        let step = params.dt;
        self.step = step;
        let v_tol = self.v_tol();
        let mut samples: Vec<ContactSample> = (0..world.driven.len())
            .map(|i| {
                let mut s = measure(world, narrow, i, tip_velocity[i], readback);
                s.tip_velocity = tip_velocity[i].into();
                s
            })
            .collect();
        // Slipping contacts whose sliding direction reversed in the step
        // and that did not come to rest within the tolerance.
        let crossed: Vec<usize> = (0..samples.len())
            .filter(|&i| {
                let v = Vector::from(samples[i].sliding);
                samples[i].touching
                    && !self.stick[i]
                    && v.dot(self.last_sliding[i]) < 0.0
                    && v.length() > v_tol
            })
            .collect();
        let loads = driven_loads(world, &samples);
        let held: Vec<bool> = crossed
            .iter()
            .map(|&i| {
                let old = self.last_sliding[i];
                self.can_hold(i, world, &samples[i], loads[i], step, old)
            })
            .collect();
        for (i, s) in samples.iter_mut().enumerate() {
            let v = Vector::from(s.sliding);
            let crossing = crossed.iter().position(|&c| c == i);
            self.stick[i] =
                s.touching && (v.length() <= v_tol || crossing.is_some_and(|k| held[k]));
            self.reversed[i] = crossing.is_some_and(|k| !held[k]);
            self.slipping_steps[i] = if self.stick[i] {
                0
            } else {
                self.slipping_steps[i] + 1
            };
            let tip = Vector::from(s.tip_velocity);
            self.body_rate[i] = (v - self.last_sliding[i] - (tip - self.last_tip[i])) / step;
            self.last_tip[i] = tip;
            self.last_sliding[i] = v;
            s.stick = self.stick[i];
        }
        // `can_hold` reads the translational sliding before this step, so
        // it is advanced only after.
        for (i, s) in samples.iter().enumerate() {
            let v = Vector::from(s.sliding);
            self.slides_through[i] =
                s.touching && !self.stick[i] && !self.can_hold(i, world, s, loads[i], step, v);
            self.last_translational[i] = translational_sliding(world, i, s);
        }
        samples
    }
}

/// The dynamic body that contact `i` (`sample`) drives: the tip's own
/// body (a tripod's) or the body it touches (the stage).
fn driven_body(world: &World, i: usize, sample: &ContactSample) -> Option<RigidBodyHandle> {
    let tip = world.driven[i].body;
    if world.bodies[tip].is_dynamic() {
        Some(tip)
    } else {
        sample.other_body.filter(|&b| world.bodies[b].is_dynamic())
    }
}

/// Per contact: the summed normal force of the touching contacts that
/// drive the same body as it (its own included), N; 0 if it drives none.
fn driven_loads(world: &World, samples: &[ContactSample]) -> Vec<f64> {
    let bodies: Vec<_> = (0..samples.len())
        .map(|j| driven_body(world, j, &samples[j]).filter(|_| samples[j].touching))
        .collect();
    (0..samples.len())
        .map(|i| {
            let Some(body) = driven_body(world, i, &samples[i]) else {
                return 0.0;
            };
            (0..samples.len())
                .filter(|&j| bodies[j] == Some(body))
                .map(|j| samples[j].normal_force)
                .sum()
        })
        .collect()
}

/// The part of contact `i`'s sliding velocity (`sample`) that the bodies'
/// linear velocities and the tip's make, without their rotation: what
/// holding the contact by moving the body as a whole must stop, m/s.
fn translational_sliding(world: &World, i: usize, sample: &ContactSample) -> Vector {
    let bodies = &world.bodies;
    let tip = bodies[world.driven[i].body].linvel() + Vector::from(sample.tip_velocity);
    let other = sample
        .other_body
        .map_or(Vector::ZERO, |b| bodies[b].linvel());
    let n = Vector::from(sample.normal);
    let rel = tip - other;
    rel - n * n.dot(rel)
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

/// The mean over `t ∈ [0, 1]` of the unit vector of `a + t (b − a)`: the
/// mean direction of a sliding velocity that changes linearly from `a` to
/// `b` (its length is below 1 where the direction turns; 0 where it
/// reverses half-way).
fn mean_unit(a: Vector, b: Vector) -> Vector {
    let q = b - a;
    let len = q.length();
    // Below this the change is lost in the rounding of |b| − |a|: the
    // direction holds still.
    if len <= 1e-9 * a.length().max(b.length()) {
        return a.try_normalize().unwrap_or(Vector::ZERO);
    }
    let e = q / len;
    // Along e the unit vector's component integrates to (|b| − |a|)/|q|;
    // across it, a⊥/|s(t)| integrates through asinh.
    let along = (b.length() - a.length()) / len;
    let across = a - e * a.dot(e);
    let d = across.length();
    let perpendicular = if d > 0.0 {
        let x0 = a.dot(e);
        across * (((x0 + len) / d).asinh() - (x0 / d).asinh()) / len
    } else {
        Vector::ZERO
    };
    e * along + perpendicular
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Midpoint-rule mean of the unit vector over 200 000 pieces.
    fn quadrature(a: Vector, b: Vector) -> Vector {
        let n = 200_000;
        (0..n)
            .map(|k| (a + (b - a) * ((k as f64 + 0.5) / n as f64)).normalize())
            .fold(Vector::ZERO, |s, v| s + v)
            / n as f64
    }

    #[test]
    fn a_reversal_at_f_keeps_one_minus_two_f_of_the_friction() {
        // Sliding +1 → −3 along x crosses zero at f = 1/4: a quarter of the
        // step one way, three quarters the other: mean −(1 − 2f) = −0.5.
        let m = mean_unit(Vector::new(1.0, 0.0, 0.0), Vector::new(-3.0, 0.0, 0.0));
        assert!((m - Vector::new(-0.5, 0.0, 0.0)).length() < 1e-12, "{m:?}");
        // Reversing half-way: no net friction.
        let m = mean_unit(Vector::new(0.0, 2.0, 0.0), Vector::new(0.0, -2.0, 0.0));
        assert!(m.length() < 1e-12, "{m:?}");
    }

    #[test]
    fn the_closed_form_is_the_mean_of_the_unit_vector() {
        // A turn through the sideways sliding, a near-miss of zero and a
        // slide under way: the closed form against quadrature (error of
        // the midpoint rule ~1e-10 away from zero, ~1e-5 near it).
        for (a, b, tol) in [
            (
                Vector::new(1e-6, 2e-8, 0.0),
                Vector::new(-3e-6, 5e-7, 0.0),
                1e-5,
            ),
            (Vector::new(1.0, 0.0, 0.0), Vector::new(0.0, 1.0, 0.0), 1e-9),
            (
                Vector::new(3.0, 1.0, -2.0),
                Vector::new(3.1, 1.2, -1.9),
                1e-9,
            ),
        ] {
            let (m, q) = (mean_unit(a, b), quadrature(a, b));
            assert!((m - q).length() < tol, "{a:?} → {b:?}: {m:?} vs {q:?}");
            assert!(m.length() <= 1.0 + 1e-12);
        }
        // No change: the direction itself.
        let a = Vector::new(0.0, 3.0, 4.0);
        assert!((mean_unit(a, a) - a / 5.0).length() < 1e-15);
    }
}
