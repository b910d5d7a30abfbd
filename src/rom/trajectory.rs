//! The piecewise trajectory produced by the integrators: a list of segments
//! between switching instants (and, for the voltage-driven tip, between
//! integration steps). Prescribed-tip segments are exact closed forms
//! (constant acceleration while slipping, the tip's polynomial while
//! sticking); integrated segments carry both end states and are evaluated by
//! cubic Hermite interpolation.

use super::system::{ContactState, FrictionSystem};
use crate::poly::Poly;
use smallvec::SmallVec;

/// Per-contact values of one segment, stored inline for the one or two
/// contacts the devices have (an integration step allocates nothing).
pub type PerContact<T> = SmallVec<[T; 2]>;

/// Most segments one trajectory may hold: the memory budget of a run
/// (a [`Segment`] is ~330 bytes, so ≈ 0.5 GB; a run from rest may be held
/// twice while the steady orbit is appended). The shipped scenes need
/// at most a few 10⁵ (the voltage tripod, one segment per DAC sample over
/// 400 cycles: 2.9 × 10⁵).
pub const MAX_SEGMENTS: usize = 1_500_000;

/// Where an integrator keeps its steps, and how many it may keep (what is
/// left of [`MAX_SEGMENTS`] beside the run it continues).
pub(crate) struct Recorder<'a> {
    /// The steps so far.
    pub segments: &'a mut Vec<Segment>,
    /// Most steps it may hold.
    pub limit: usize,
}

impl Recorder<'_> {
    /// Keep `segment` (reached at `t`, s), or refuse past the limit.
    pub fn push(&mut self, segment: Segment, t: f64) -> Result<(), super::IntegrationError> {
        if self.segments.len() >= self.limit {
            return Err(super::IntegrationError::budget(t));
        }
        self.segments.push(segment);
        Ok(())
    }
}

/// How the body moves on one segment.
// Integrated steps are stored inline: a voltage-driven run is one segment
// per DAC sample, and a box per step was a sixth of its time; prescribed
// runs have a few segments per period, so their padding costs little.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Debug, PartialEq)]
pub enum Motion {
    /// All contacts slip: constant acceleration `accel` (m/s²).
    Free {
        /// Constant body acceleration, m/s².
        accel: f64,
    },
    /// The body moves with the (prescribed) tip of contact `lead` and any
    /// other contact sticking with it.
    Stuck {
        /// Index of the contact whose tip carries the body.
        lead: usize,
    },
    /// One step of the voltage-driven tip integration.
    Integrated(IntegratedStep),
}

/// End states of one integration step of a model with voltage-driven tips.
#[derive(Clone, Debug, PartialEq)]
pub struct IntegratedStep {
    /// Body position, velocity, acceleration at the start and the end.
    pub body: [BodyState; 2],
    /// Per contact, at both ends.
    pub contacts: PerContact<ContactEnds>,
}

/// One contact's end states over an integration step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ContactEnds {
    /// The actuator's tip deflection `y` (m), velocity (m/s), acceleration
    /// (m/s²): the modal state, or the waveform for a prescribed tip.
    pub tip: [BodyState; 2],
    /// Velocity at which the contact does not slide (m/s) and its rate (m/s²).
    pub velocity: [(f64, f64); 2],
    /// Friction force on the body, N.
    pub friction: [f64; 2],
    /// Bristle deflection `z` (m) and its rate `ż` (m/s) of a bristle
    /// friction law ([`crate::rom::friction`]); zero for the others.
    pub bristle: [(f64, f64); 2],
}

/// One interval between switching instants.
#[derive(Clone, Debug)]
pub struct Segment {
    /// Start time, s.
    pub t0: f64,
    /// End time, s.
    pub t1: f64,
    /// Body position at `t0`, m.
    pub y0: f64,
    /// Body velocity at `t0`, m/s.
    pub v0: f64,
    /// How the body moves.
    pub motion: Motion,
    /// Stick/slip state of each contact on this segment.
    pub states: PerContact<ContactState>,
}

/// Kinematics of a body (or a tip) at one instant.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct BodyState {
    /// Position, m.
    pub y: f64,
    /// Velocity, m/s.
    pub v: f64,
    /// Acceleration, m/s².
    pub a: f64,
}

/// A velocity polynomial piece: `v(t) = poly(t − origin)` for
/// `t − origin ∈ [x0, x1]`.
#[derive(Clone, Copy, Debug)]
pub struct VelocityPiece {
    /// Time origin of the local variable, s.
    pub origin: f64,
    /// Local start, s.
    pub x0: f64,
    /// Local end, s.
    pub x1: f64,
    /// Velocity polynomial, m/s.
    pub poly: Poly,
}

/// A simulated run: the system and its segments, contiguous in time.
#[derive(Clone, Debug)]
pub struct Trajectory {
    /// The simulated system (for the voltage-driven model: its nominal,
    /// prescribed-tip counterpart).
    pub system: FrictionSystem,
    /// Segments in time order; `segments[k].t1 == segments[k + 1].t0`.
    pub segments: Vec<Segment>,
}

impl Trajectory {
    /// Append `later` (a continuation simulated from this trajectory's end,
    /// whose body position restarts at 0), moving its positions onto this
    /// one's so that `y` stays continuous.
    pub fn append(&mut self, mut later: Trajectory) {
        let dy = self.state(self.t_end()).y;
        for seg in &mut later.segments {
            seg.y0 += dy;
            if let Motion::Integrated(step) = &mut seg.motion {
                for end in &mut step.body {
                    end.y += dy;
                }
            }
        }
        self.segments.extend(later.segments);
    }

    /// Start time, s.
    pub fn t_start(&self) -> f64 {
        self.segments.first().map_or(0.0, |s| s.t0)
    }
    /// End time, s.
    pub fn t_end(&self) -> f64 {
        self.segments.last().map_or(0.0, |s| s.t1)
    }

    /// The segment containing `t` (the last one starting at or before `t`).
    pub fn segment_at(&self, t: f64) -> &Segment {
        let k = self.segments.partition_point(|s| s.t0 <= t);
        &self.segments[k.saturating_sub(1)]
    }

    /// Body position, velocity and acceleration at `t`.
    pub fn state(&self, t: f64) -> BodyState {
        segment_state(&self.system, self.segment_at(t), t)
    }

    /// Tip state of each contact's actuator at `t` for a model with
    /// voltage-driven tips (`None` for prescribed-tip trajectories, whose
    /// tips are the waveforms).
    pub fn tip_states(&self, t: f64) -> Option<Vec<BodyState>> {
        let seg = self.segment_at(t);
        match &seg.motion {
            Motion::Integrated(step) => Some(
                step.contacts
                    .iter()
                    .map(|c| hermite(&c.tip, seg.t1 - seg.t0, t - seg.t0))
                    .collect(),
            ),
            _ => None,
        }
    }

    /// Bristle deflection of each contact at `t`, m, for a trajectory of a
    /// bristle friction law (`None` for prescribed-tip trajectories).
    pub fn bristle_states(&self, t: f64) -> Option<Vec<f64>> {
        let seg = self.segment_at(t);
        match &seg.motion {
            Motion::Integrated(step) => Some(
                step.contacts
                    .iter()
                    .map(|c| {
                        let [(z0, r0), (z1, r1)] = c.bristle;
                        hermite_poly(z0, r0, z1, r1, seg.t1 - seg.t0).eval(t - seg.t0)
                    })
                    .collect(),
            ),
            _ => None,
        }
    }

    /// Velocity at which each contact does not slide at `t`, m/s: the tip
    /// velocity (`−ẏ_p` for body-carried tips).
    pub fn contact_velocities(&self, t: f64) -> Vec<f64> {
        let seg = self.segment_at(t);
        match &seg.motion {
            Motion::Integrated(step) => step
                .contacts
                .iter()
                .map(|c| {
                    let [(v0, a0), (v1, a1)] = c.velocity;
                    let ends = [
                        BodyState {
                            y: 0.0,
                            v: v0,
                            a: a0,
                        },
                        BodyState {
                            y: 0.0,
                            v: v1,
                            a: a1,
                        },
                    ];
                    hermite_velocity(&ends, seg.t1 - seg.t0).eval(t - seg.t0)
                })
                .collect(),
            _ => self
                .system
                .contacts
                .iter()
                .map(|c| c.tip.velocity(t))
                .collect(),
        }
    }

    /// Friction force on the body from each contact at `t`, N.
    pub fn friction_forces(&self, t: f64) -> Vec<f64> {
        let seg = self.segment_at(t);
        let sys = &self.system;
        if let Motion::Integrated(step) = &seg.motion {
            let w = ((t - seg.t0) / (seg.t1 - seg.t0)).clamp(0.0, 1.0);
            return step
                .contacts
                .iter()
                .map(|c| c.friction[0] * (1.0 - w) + c.friction[1] * w)
                .collect();
        }
        let stuck: Vec<usize> = (0..seg.states.len())
            .filter(|&i| seg.states[i].is_stick())
            .collect();
        let (holding, net) = match seg.motion {
            Motion::Stuck { lead } => (
                sys.holding_force(lead, &stuck, &seg.states, t),
                sys.net_friction(sys.contacts[lead].tip.acceleration(t)),
            ),
            _ => (0.0, sys.free_friction(&seg.states)),
        };
        let load = |i: usize| sys.contacts[i].load_at(net);
        let stuck_load: f64 = stuck.iter().map(|&i| load(i)).sum();
        seg.states
            .iter()
            .enumerate()
            .map(|(i, s)| match s {
                ContactState::Slip(sign) => -sys.contacts[i].mu_k * load(i) * sign,
                // The split among several sticking contacts is statically
                // indeterminate; share it by normal load.
                ContactState::Stick => holding * load(i) / stuck_load,
            })
            .collect()
    }

    /// Contact states at `t`.
    pub fn contact_states(&self, t: f64) -> &[ContactState] {
        &self.segment_at(t).states
    }

    /// Segments clipped to `[a, b]`, as `(start, end, segment)`.
    pub fn segments_in(&self, a: f64, b: f64) -> impl Iterator<Item = (f64, f64, &Segment)> {
        self.segments
            .iter()
            .filter(move |s| s.t1 > a && s.t0 < b)
            .map(move |s| (s.t0.max(a), s.t1.min(b), s))
    }

    /// The body velocity on `[a, b]` as polynomial pieces (exact for
    /// prescribed tips, the Hermite cubic for integrated steps).
    pub fn velocity_pieces(&self, a: f64, b: f64) -> Vec<VelocityPiece> {
        let mut out = Vec::new();
        for (s0, s1, seg) in self.segments_in(a, b) {
            match &seg.motion {
                Motion::Free { accel } => out.push(VelocityPiece {
                    origin: seg.t0,
                    x0: s0 - seg.t0,
                    x1: s1 - seg.t0,
                    poly: Poly::new(&[seg.v0, *accel]),
                }),
                Motion::Integrated(step) => out.push(VelocityPiece {
                    origin: seg.t0,
                    x0: s0 - seg.t0,
                    x1: s1 - seg.t0,
                    poly: hermite_velocity(&step.body, seg.t1 - seg.t0),
                }),
                Motion::Stuck { lead } => {
                    let tip = &self.system.contacts[*lead].tip;
                    let mut t = s0;
                    while t < s1 {
                        let piece = tip.piece_after(t);
                        let end = piece.end.min(s1);
                        if end <= t {
                            break;
                        }
                        out.push(VelocityPiece {
                            origin: piece.start,
                            x0: t - piece.start,
                            x1: end - piece.start,
                            poly: piece.position.derivative(),
                        });
                        t = end;
                    }
                }
            }
        }
        out
    }

    /// Exact velocity extremes on `[a, b]` (piece ends and critical points).
    pub fn velocity_range(&self, a: f64, b: f64) -> (f64, f64) {
        let mut lo = f64::INFINITY;
        let mut hi = f64::NEG_INFINITY;
        for p in self.velocity_pieces(a, b) {
            let crit = p.poly.derivative().sign_changes(p.x0, p.x1);
            for x in crit.iter().chain([p.x0, p.x1]) {
                let v = p.poly.eval(x);
                lo = lo.min(v);
                hi = hi.max(v);
            }
        }
        (lo, hi)
    }

    /// Times in `(a, b]` where the body velocity crosses `level`.
    pub fn velocity_crossings(&self, level: f64, a: f64, b: f64) -> Vec<f64> {
        self.velocity_pieces(a, b)
            .iter()
            .flat_map(|p| {
                let roots = p.poly.add_linear(-level, 0.0).sign_changes(p.x0, p.x1);
                roots.iter().map(|x| p.origin + x).collect::<Vec<_>>()
            })
            .collect()
    }
}

/// State on a segment at `t` (closed form or Hermite).
pub fn segment_state(sys: &FrictionSystem, seg: &Segment, t: f64) -> BodyState {
    let dt = t - seg.t0;
    match &seg.motion {
        Motion::Free { accel } => BodyState {
            y: seg.y0 + seg.v0 * dt + 0.5 * accel * dt * dt,
            v: seg.v0 + accel * dt,
            a: *accel,
        },
        Motion::Stuck { lead } => {
            let tip = &sys.contacts[*lead].tip;
            BodyState {
                y: seg.y0 + tip.position(t) - tip.position(seg.t0),
                v: tip.velocity(t),
                a: tip.acceleration(t),
            }
        }
        Motion::Integrated(step) => hermite(&step.body, seg.t1 - seg.t0, dt),
    }
}

/// Cubic Hermite through both end states: position from (y, v), velocity
/// from (v, a), at local time `x` of a step of length `h`.
pub(super) fn hermite(ends: &[BodyState; 2], h: f64, x: f64) -> BodyState {
    let y = hermite_poly(ends[0].y, ends[0].v, ends[1].y, ends[1].v, h);
    let v = hermite_velocity(ends, h);
    BodyState {
        y: y.eval(x),
        v: v.eval(x),
        a: v.derivative().eval(x),
    }
}

fn hermite_velocity(ends: &[BodyState; 2], h: f64) -> Poly {
    hermite_poly(ends[0].v, ends[0].a, ends[1].v, ends[1].a, h)
}

/// The cubic with value/slope `(p0, m0)` at 0 and `(p1, m1)` at `h`.
pub(super) fn hermite_poly(p0: f64, m0: f64, p1: f64, m1: f64, h: f64) -> Poly {
    if h <= 0.0 {
        return Poly::new(&[p0, m0]);
    }
    let d = (p1 - p0) / h;
    let c2 = (3.0 * d - 2.0 * m0 - m1) / h;
    let c3 = (m0 + m1 - 2.0 * d) / (h * h);
    Poly::new(&[p0, m0, c2, c3])
}
