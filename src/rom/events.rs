//! Event-driven, exact integration of the discontinuous Coulomb law.
//!
//! Between switching instants the motion is known in closed form: a body that
//! slips on every contact has constant acceleration, a body that sticks moves
//! with the tip's polynomial. The integrator walks the waveform piece by
//! piece ("windows"); in each window every switching condition is a
//! polynomial in the local time, and its first sign change is located by
//! exact root isolation ([`crate::poly`]). Nothing is stepped, so the result
//! is exact to rounding and the cost is a few root solves per switch.
//!
//! State machine per contact (thresholds are the model's, MODEL §3–4):
//! - **slip → stick** when the sliding velocity `v − u` reaches zero and the
//!   force needed to hold the body on that tip, `|M u̇ − ΣF_other − F_ext|`,
//!   is below the static limit `μ_s N` (strictly);
//! - **slip → slip (reversal)** when it reaches zero but the holding force
//!   exceeds `μ_s N`: the contact slides on in the direction `−sign(F_hold)`;
//! - **stick → slip (break-away)** when the holding force reaches `±μ_s N`;
//!   from then on the kinetic force `μ_k N` acts.
//! - a contact that slips while the body sticks to another tip reverses its
//!   kinetic force when the two tip velocities cross.

use super::system::{ContactState, FrictionSystem};
use super::trajectory::{Motion, Segment, Trajectory};
use crate::poly::Poly;
use thiserror::Error;

/// Why an integration stopped.
#[derive(Debug, Error)]
pub enum IntegrationError {
    /// Switching events did not advance time (a Zeno-like chatter).
    #[error(
        "integration stalled at t = {time} s after {events} switches without progress (stick/slip switches chatter at \
         one instant: a contact held at the edge between sticking and slipping, which the scene's friction.mu_s, \
         friction.mu_k, track.tilt and drive set)"
    )]
    Stalled {
        /// Time of the stall, s.
        time: f64,
        /// Number of switches at that time.
        events: usize,
    },
    /// A non-finite state appeared (bad parameters slipped through).
    #[error("non-finite body state at t = {time} s")]
    NonFinite {
        /// Time, s.
        time: f64,
    },
    /// The trajectory kept in memory would exceed
    /// [`MAX_SEGMENTS`](crate::rom::trajectory::MAX_SEGMENTS) steps: the
    /// scene asks for steps too short (a stiff friction law, a tight
    /// tolerance) for a run of its length.
    #[error(
        "the run needs more than {limit} integration steps in memory (the memory budget, ≈ {mb} MB) by t = {time:.4} s: \
         the friction law's stiffness and damping (friction.sigma0, friction.sigma1, friction.sigma2), its velocities \
         (friction.stribeck_velocity, friction.stick_velocity), simulation.bristle_tolerance, simulation.max_cycles or, for a \
         3-D run's reduced-order comparison, engine.cycles ask for more steps than a run may keep; soften them \
         (docs/commands.md, memory budget)"
    )]
    Budget {
        /// Time reached, s.
        time: f64,
        /// The ceiling, steps.
        limit: usize,
        /// The ceiling's size, MB.
        mb: usize,
    },
}

impl IntegrationError {
    /// The budget error at `time`.
    pub fn budget(time: f64) -> Self {
        use crate::rom::trajectory::{Segment, MAX_SEGMENTS};
        IntegrationError::Budget {
            time,
            limit: MAX_SEGMENTS,
            mb: MAX_SEGMENTS * std::mem::size_of::<Segment>() / 1_000_000,
        }
    }

    /// Whether the scene's settings caused it (refused as input, exit 2)
    /// rather than the integrator failing.
    pub fn is_input(&self) -> bool {
        matches!(self, IntegrationError::Budget { .. })
    }
}

/// Tip motion of one contact expanded about the current time.
struct LocalTip {
    position: Poly,
    velocity: Poly,
    acceleration: Poly,
    /// Length of the window in which these polynomials hold, s.
    reach: f64,
}

fn local_tip(sys: &FrictionSystem, i: usize, t: f64) -> LocalTip {
    let tip = &sys.contacts[i].tip;
    let piece = tip.piece_after(t);
    let position = piece.position.shifted(t - piece.start);
    let velocity = position.derivative();
    LocalTip {
        acceleration: velocity.derivative(),
        position,
        velocity,
        reach: piece.end - t,
    }
}

/// Sliding-velocity polynomial of a contact that has just switched (zero
/// sliding velocity at x = 0) and now slides with sign `sign`. The constant
/// term is exactly zero. If the linear term has the wrong sign but is only
/// rounding (the start is tangential, as at a break-away with μ_s = μ_k),
/// it is zeroed too, so the contact cannot re-switch after a zero-length
/// interval.
fn fresh_relative(rel: Poly, sign: f64, time_scale: f64) -> Poly {
    let rel = rel.with_zero_constant();
    let c = rel.coeffs();
    if c.len() < 3 || c[1] * sign >= 0.0 {
        return rel;
    }
    let curvature: f64 = c[2..]
        .iter()
        .enumerate()
        .map(|(k, ck)| ck.abs() * time_scale.powi(k as i32 + 1))
        .sum();
    if c[1].abs() <= 1e-9 * curvature {
        let mut coeffs = c.to_vec();
        coeffs[1] = 0.0;
        Poly::new(&coeffs)
    } else {
        rel
    }
}

/// Integrate from `t_start` (body velocity `v_start`, position 0) to `t_end`.
pub fn simulate(
    sys: &FrictionSystem,
    t_start: f64,
    t_end: f64,
    v_start: f64,
) -> Result<Trajectory, IntegrationError> {
    simulate_within(
        sys,
        t_start,
        t_end,
        v_start,
        crate::rom::trajectory::MAX_SEGMENTS,
    )
}

/// [`simulate`] keeping at most `limit` segments (refused past them:
/// [`IntegrationError::Budget`]).
pub fn simulate_within(
    sys: &FrictionSystem,
    t_start: f64,
    t_end: f64,
    v_start: f64,
    limit: usize,
) -> Result<Trajectory, IntegrationError> {
    let mut run = Run::new(sys, t_start, v_start);
    let mut stalls = 0usize;
    while run.t < t_end {
        let before = run.t;
        run.advance(t_end);
        if !(run.y.is_finite() && run.v.is_finite()) {
            return Err(IntegrationError::NonFinite { time: run.t });
        }
        if run.segments.len() > limit {
            return Err(IntegrationError::budget(run.t));
        }
        stalls = if run.t > before { 0 } else { stalls + 1 };
        run.stalled = stalls;
        if stalls > 64 {
            return Err(IntegrationError::Stalled {
                time: run.t,
                events: stalls,
            });
        }
    }
    Ok(Trajectory {
        system: sys.clone(),
        segments: run.segments,
    })
}

/// The integrator's running state.
struct Run<'a> {
    sys: &'a FrictionSystem,
    t: f64,
    y: f64,
    v: f64,
    states: Vec<ContactState>,
    /// Contacts whose sliding velocity is exactly zero at `t` (just switched).
    fresh: Vec<bool>,
    segments: Vec<Segment>,
    /// Tolerance for "the same instant", s.
    time_tol: f64,
    /// Tolerance for "the same tip acceleration", m/s².
    accel_tol: f64,
    /// Drive period, s.
    period: f64,
    /// Switches since time last advanced; past two, static friction is not
    /// offered again at this instant (breaks stick/slip chatter at tangencies).
    stalled: usize,
    /// Reused buffers of the inner loop.
    tips: Vec<LocalTip>,
    stuck_buf: Vec<usize>,
    hits: Vec<(f64, usize)>,
}

impl<'a> Run<'a> {
    fn new(sys: &'a FrictionSystem, t: f64, v: f64) -> Self {
        let n = sys.contacts.len();
        let mut run = Run {
            sys,
            t,
            y: 0.0,
            v,
            states: vec![ContactState::Slip(1.0); n],
            fresh: vec![false; n],
            segments: Vec::new(),
            time_tol: 1e-13 * sys.period(),
            accel_tol: 1e-10 * sys.peak_tip_acceleration().max(1e-300),
            period: sys.period(),
            stalled: 0,
            tips: Vec::with_capacity(n),
            stuck_buf: Vec::with_capacity(n),
            hits: Vec::with_capacity(n),
        };
        let scale = sys.tip_velocity_range().1 - sys.tip_velocity_range().0;
        let mut zero = Vec::new();
        for i in 0..n {
            let rel = v - sys.contacts[i].tip.velocity(t);
            if rel.abs() <= 1e-14 * scale {
                zero.push(i);
            } else {
                run.states[i] = ContactState::Slip(rel.signum());
            }
        }
        run.resolve(&zero);
        run
    }

    /// Advance to the next switching event or window end, whichever is first.
    fn advance(&mut self, t_end: f64) {
        // Reuse the buffers: this is the integrator's inner loop.
        let mut tips = std::mem::take(&mut self.tips);
        tips.clear();
        tips.extend((0..self.sys.contacts.len()).map(|i| local_tip(self.sys, i, self.t)));
        let h = tips.iter().map(|l| l.reach).fold(t_end - self.t, f64::min);
        let mut stuck = std::mem::take(&mut self.stuck_buf);
        stuck.clear();
        stuck.extend((0..self.states.len()).filter(|&i| self.states[i].is_stick()));
        if stuck.is_empty() {
            self.advance_free(&tips, h);
        } else {
            self.advance_stuck(&tips, &stuck, h);
        }
        self.tips = tips;
        self.stuck_buf = stuck;
    }

    fn push_segment(&mut self, dt: f64, motion: Motion) {
        self.segments.push(Segment {
            t0: self.t,
            t1: self.t + dt,
            y0: self.y,
            v0: self.v,
            motion,
            states: self.states.iter().copied().collect(),
        });
    }

    fn advance_free(&mut self, tips: &[LocalTip], h: f64) {
        let accel = self.sys.free_acceleration(&self.states);
        // Sliding velocity v + a x − u_i(x) of each contact; first zero.
        let mut hits = std::mem::take(&mut self.hits);
        hits.clear();
        for (i, tip) in tips.iter().enumerate() {
            let ContactState::Slip(sign) = self.states[i] else {
                continue;
            };
            let mut rel = tip.velocity.scaled(-1.0).add_linear(self.v, accel);
            if self.fresh[i] || rel.eval(0.0).signum() != sign {
                rel = fresh_relative(rel, sign, self.period);
            }
            if let Some(x) = rel.first_sign_change(0.0, h) {
                hits.push((x, i));
            }
        }
        let first = hits.iter().map(|h| h.0).fold(f64::INFINITY, f64::min);
        let dt = first.min(h);
        self.push_segment(dt, Motion::Free { accel });
        self.y += self.v * dt + 0.5 * accel * dt * dt;
        self.v += accel * dt;
        self.t += dt;
        self.fresh.fill(false);
        if first <= h {
            let zero: Vec<usize> = hits
                .iter()
                .filter(|(x, _)| *x <= first + self.time_tol.max(4.0 * f64::EPSILON * self.t.abs()))
                .map(|&(_, i)| i)
                .collect();
            // The body meets the tip exactly: take the tip's velocity.
            self.v = self.sys.contacts[zero[0]].tip.velocity(self.t);
            self.resolve(&zero);
        }
        self.hits = hits;
    }

    fn advance_stuck(&mut self, tips: &[LocalTip], stuck: &[usize], h: f64) {
        let sys = self.sys;
        let lead = stuck[0];
        // Net friction F = M u̇ − F_ext; the others' kinetic sum K₀ + K₁ F
        // and the static limit L₀ + L₁ F follow it (fixed loads: K₁ = L₁ = 0).
        let (k0, k1) = sys.kinetic_sum(stuck, &self.states);
        let (l0, l1) = sys.static_limit(stuck);
        let hold = tips[lead]
            .acceleration
            .scaled(sys.mass * (1.0 - k1))
            .add_linear(-k0 - sys.external_force * (1.0 - k1), 0.0);
        let net = tips[lead]
            .acceleration
            .scaled(sys.mass)
            .add_linear(-sys.external_force, 0.0);
        let limit_at = |x: f64| l0 + l1 * net.eval(x);
        let limit = limit_at(0.0);
        if hold.eval(0.0).abs() >= limit {
            // Rounding put the start just past the static limit: break away now.
            let sign = -hold.eval(0.0).signum();
            for &i in stuck {
                self.states[i] = ContactState::Slip(sign);
                self.fresh[i] = true;
            }
            return;
        }
        let varying = net.scaled(l1);
        let break_at = [
            hold.add_linear(-l0, 0.0)
                .sub(&varying)
                .first_sign_change(0.0, h),
            hold.add_linear(l0, 0.0)
                .add(&varying)
                .first_sign_change(0.0, h),
        ]
        .into_iter()
        .flatten()
        .fold(f64::INFINITY, f64::min);
        // Crossings of the lead tip's velocity with the other (slipping) tips.
        let mut crossing = (f64::INFINITY, usize::MAX);
        for (k, tip) in tips.iter().enumerate() {
            let ContactState::Slip(sign) = self.states[k] else {
                continue;
            };
            let mut rel = tips[lead].velocity.sub(&tip.velocity);
            if self.fresh[k] || rel.eval(0.0).signum() != sign {
                rel = fresh_relative(rel, sign, self.period);
            }
            if let Some(x) = rel.first_sign_change(0.0, h) {
                if x < crossing.0 {
                    crossing = (x, k);
                }
            }
        }
        let dt = break_at.min(crossing.0).min(h);
        self.push_segment(dt, Motion::Stuck { lead });
        self.y += tips[lead].position.eval(dt) - tips[lead].position.eval(0.0);
        self.t += dt;
        self.v = sys.contacts[lead].tip.velocity(self.t);
        self.fresh.fill(false);
        if break_at <= dt {
            let sign = -hold.eval(dt).signum();
            for &i in stuck {
                self.states[i] = ContactState::Slip(sign);
                self.fresh[i] = true;
            }
        } else if crossing.0 <= dt {
            let k = crossing.1;
            let rel_acc = tips[lead].acceleration.eval(dt) - tips[k].acceleration.eval(dt);
            if rel_acc.abs() <= self.accel_tol {
                // Tips meet with equal acceleration: let the resolver decide.
                let mut zero = stuck.to_vec();
                zero.push(k);
                self.resolve(&zero);
            } else {
                self.states[k] = ContactState::Slip(rel_acc.signum());
                self.fresh[k] = true;
                // The flipped kinetic force may exceed what static friction holds.
                let hold_now = sys.holding_force(lead, stuck, &self.states, self.t);
                if hold_now.abs() >= limit_at(dt) {
                    for &i in stuck {
                        self.states[i] = ContactState::Slip(-hold_now.signum());
                        self.fresh[i] = true;
                    }
                }
            }
        }
    }

    /// Decide stick or slip for the contacts in `zero`, whose sliding
    /// velocity is zero at `t`. Prefers sticking (static friction holds if it
    /// can); otherwise finds slip directions consistent with the resulting
    /// acceleration.
    fn resolve(&mut self, zero: &[usize]) {
        let sys = self.sys;
        let t = self.t;
        let tip_acc: Vec<f64> = sys.contacts.iter().map(|c| c.tip.acceleration(t)).collect();
        let offer_stick = self.stalled < 2;
        for &i in zero.iter().filter(|_| offer_stick) {
            let group: Vec<usize> = zero
                .iter()
                .copied()
                .filter(|&k| (tip_acc[k] - tip_acc[i]).abs() <= self.accel_tol)
                .collect();
            let mut trial = self.states.clone();
            for &k in zero {
                trial[k] = if group.contains(&k) {
                    ContactState::Stick
                } else {
                    ContactState::Slip((tip_acc[i] - tip_acc[k]).signum())
                };
            }
            let hold = sys.holding_force(i, &group, &trial, t);
            if hold.abs() < sys.static_limit_at(&group, sys.net_friction(tip_acc[i])) {
                self.states = trial;
                self.fresh.fill(false);
                for &k in zero {
                    self.fresh[k] = !group.contains(&k);
                }
                return;
            }
        }
        self.resolve_slip(zero, &tip_acc);
    }

    /// All of `zero` slip: choose the sign pattern that is self-consistent,
    /// `sign(a − u̇_k) = s_k` for every `k` in `zero`.
    fn resolve_slip(&mut self, zero: &[usize], tip_acc: &[f64]) {
        let sys = self.sys;
        let mut fallback = None;
        for mask in 0..(1usize << zero.len()) {
            let mut trial = self.states.clone();
            for (bit, &k) in zero.iter().enumerate() {
                trial[k] = ContactState::Slip(if mask >> bit & 1 == 1 { 1.0 } else { -1.0 });
            }
            let a = sys.free_acceleration(&trial);
            let consistent = zero.iter().all(|&k| match trial[k] {
                ContactState::Slip(s) => (a - tip_acc[k]).signum() == s,
                ContactState::Stick => false,
            });
            if consistent {
                fallback = Some(trial);
                break;
            }
            fallback.get_or_insert(trial);
        }
        self.states = fallback.expect("at least one sign pattern");
        for &k in zero {
            self.fresh[k] = true;
        }
    }
}
