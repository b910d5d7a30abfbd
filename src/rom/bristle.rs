//! The reduced-order models under a bristle friction law (Dahl, LuGre,
//! elasto-plastic; [`super::friction`]): the body, each contact's bristle
//! deflection `z_i` and, for voltage-driven tips, the modal tips of
//! [`super::dynamic`], integrated together as one smooth, stiff ODE
//!
//! `M ÿ_b = Σ F_i(z_i, ż_i, v_i) + F_ext`, `ż_i = law(z_i, v_i)`,
//! `v_i = ẏ_b − u_i` (the sliding velocity past contact `i`'s tip).
//!
//! The bristle laws have no switching: there is nothing to locate, and a
//! linearly implicit Rosenbrock method ([`super::rosenbrock`]) takes steps
//! set by accuracy, not by the bristles' microsecond time scales. Steps
//! still stop at the input's kinks (DAC samples) and are at most 1/200 of a
//! period, as in the modal model.
//!
//! **Sticking, for a law that never truly sticks**: a contact is reported
//! stuck while its sliding velocity is below the stick velocity
//! (`|v_i| < v_stick`, by default the Stribeck velocity; the bristle then
//! carries the load in pre-sliding). The crossings of `|v_i| = v_stick` are
//! located (a step that crosses is re-taken up to the crossing, found on the
//! step's Hermite cubic), so the analysis's sticking fractions are those of
//! the continuous motion, not of the step grid.

use super::dynamic::{ContactTip, ModalSystem, StepDrive, MAX_CONTACTS};
use super::events::IntegrationError;
use super::friction::FrictionLaw;
use super::ode::Step;
use super::rosenbrock::{linearise, rosenbrock_step};
use super::system::ContactState;
use super::trajectory::{
    hermite_poly, BodyState, ContactEnds, IntegratedStep, Motion, Recorder, Segment, Trajectory,
    MAX_SEGMENTS,
};

/// Body `[y_b, v_b]`, `[y_i, v_i]` per contact (modal tips), then `z_i` per contact.
const N: usize = 2 + 3 * MAX_CONTACTS;
type State = [f64; N];
/// Index of contact `i`'s bristle deflection in [`State`].
const fn bristle(i: usize) -> usize {
    2 + 2 * MAX_CONTACTS + i
}

/// A device whose contacts follow a bristle friction law.
#[derive(Clone, Debug)]
pub struct BristleSystem {
    /// Body, contacts and tips (prescribed or modal), as for Coulomb.
    modal: ModalSystem,
    /// The law and its parameters.
    law: FrictionLaw,
    /// Sliding speed below which a contact counts as stuck, m/s.
    stick_velocity: f64,
    /// Relative error allowed per step, –.
    tolerance: f64,
}

/// What the right-hand side yields at one instant.
type Rates = super::dynamic::Rates<State>;

/// The integrator's counts over one run.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct StepCounts {
    /// Steps accepted.
    pub accepted: usize,
    /// Steps rejected by the error test.
    pub rejected: usize,
}

impl BristleSystem {
    /// `modal`'s body, contacts and tips under `law`, with sticking reported
    /// below `stick_velocity` (m/s) and a per-step relative `tolerance`.
    pub fn new(modal: ModalSystem, law: FrictionLaw, stick_velocity: f64, tolerance: f64) -> Self {
        BristleSystem {
            modal,
            law,
            stick_velocity,
            tolerance,
        }
    }

    /// The body, contacts and tips.
    pub fn modal(&self) -> &ModalSystem {
        &self.modal
    }

    /// The friction law.
    pub fn law(&self) -> &FrictionLaw {
        &self.law
    }

    /// Coulomb and static levels `(F_c, F_s)` of contact `i`, N.
    fn levels(&self, i: usize) -> (f64, f64) {
        self.modal.system().contacts[i].levels()
    }

    /// The modal model's part of the state.
    fn modal_part(x: &State) -> super::dynamic::State {
        let mut m = [0.0; 2 + 2 * MAX_CONTACTS];
        m.copy_from_slice(&x[..2 + 2 * MAX_CONTACTS]);
        m
    }

    fn rates(&self, t: f64, x: &State, drive: &StepDrive) -> Rates {
        let sys = self.modal.system();
        let xm = Self::modal_part(x);
        let free = self.modal.free_accels(t, &xm, drive);
        let n = sys.contacts.len();
        let mut friction = [0.0; MAX_CONTACTS];
        let mut dx = [0.0; N];
        for (i, f) in friction.iter_mut().enumerate().take(n) {
            let (fc, fs) = self.levels(i);
            let (u, _) = self.modal.contact_motion(i, t, &xm, 0.0);
            let v = x[1] - u;
            let z = x[bristle(i)];
            let zdot = self.law.bristle_rate(z, v, fc, fs);
            dx[bristle(i)] = zdot;
            *f = self.law.bristle_force(z, zdot, v);
        }
        let body_accel = (sys.external_force + friction.iter().sum::<f64>()) / sys.mass;
        dx[0] = x[1];
        dx[1] = body_accel;
        let mut contact = [(0.0, 0.0); MAX_CONTACTS];
        for i in 0..n {
            let mut tip_accel = 0.0;
            if let ContactTip::Modal(m) = &self.modal.tips()[i] {
                tip_accel = free[i] + m.accel_gain() * body_accel + m.force_gain() * friction[i];
                dx[2 + 2 * i] = x[3 + 2 * i];
                dx[3 + 2 * i] = tip_accel;
            }
            contact[i] = self.modal.contact_motion(i, t, &xm, tip_accel);
        }
        Rates {
            dx,
            friction,
            contact,
        }
    }

    /// Magnitude of each state component (error scales and Jacobian
    /// perturbations); 0 marks a component that is not integrated.
    fn scales(&self) -> State {
        let sys = self.modal.system();
        let scale_y = sys.peak_tip_amplitude().max(1e-12);
        let scale_v = self.modal.velocity_scale();
        let mut s = [0.0; N];
        s[0] = scale_y;
        s[1] = scale_v;
        for (i, tip) in self.modal.tips().iter().enumerate() {
            if matches!(tip, ContactTip::Modal(_)) {
                s[2 + 2 * i] = scale_y;
                s[3 + 2 * i] = scale_v;
            }
            let (fc, fs) = self.levels(i);
            s[bristle(i)] = fc.max(fs) / self.law.sigma0;
        }
        s
    }

    /// The start state: body velocity `v0`, each tip as in `tips`, each
    /// bristle deflected by `z`.
    fn start(&self, v0: f64, tips: &[BodyState], z: &[f64]) -> State {
        let mut x = [0.0; N];
        x[1] = v0;
        for (i, s) in tips.iter().enumerate().take(MAX_CONTACTS) {
            x[2 + 2 * i] = s.y;
            x[3 + 2 * i] = s.v;
        }
        for (i, zi) in z.iter().enumerate().take(MAX_CONTACTS) {
            x[bristle(i)] = *zi;
        }
        x
    }

    /// Integrate `[t_start, t_end]` from body velocity `v_start`, tip states
    /// `tips_start` (one per contact; prescribed ones ignored) and bristle
    /// deflections `z_start` (m).
    pub fn simulate(
        &self,
        t_start: f64,
        t_end: f64,
        v_start: f64,
        tips_start: &[BodyState],
        z_start: &[f64],
    ) -> Result<(Trajectory, StepCounts), IntegrationError> {
        self.simulate_within(t_start, t_end, v_start, tips_start, z_start, MAX_SEGMENTS)
    }

    /// [`simulate`](Self::simulate) keeping at most `limit` steps (refused
    /// past them: [`IntegrationError::Budget`]).
    pub fn simulate_within(
        &self,
        t_start: f64,
        t_end: f64,
        v_start: f64,
        tips_start: &[BodyState],
        z_start: &[f64],
        limit: usize,
    ) -> Result<(Trajectory, StepCounts), IntegrationError> {
        let mut segments = Vec::new();
        let x0 = self.start(v_start, tips_start, z_start);
        let record = Recorder {
            segments: &mut segments,
            limit,
        };
        let (_, counts) = self.integrate(t_start, t_end, x0, Some(record))?;
        let trajectory = Trajectory {
            system: self.modal.system().clone(),
            segments,
        };
        Ok((trajectory, counts))
    }

    /// The body velocity (m/s) [`simulate`](Self::simulate) ends with,
    /// without keeping the trajectory.
    pub fn end_velocity(
        &self,
        t_start: f64,
        t_end: f64,
        v_start: f64,
        tips_start: &[BodyState],
        z_start: &[f64],
    ) -> Result<f64, IntegrationError> {
        let x0 = self.start(v_start, tips_start, z_start);
        Ok(self.integrate(t_start, t_end, x0, None)?.0[1])
    }

    fn integrate(
        &self,
        t_start: f64,
        t_end: f64,
        mut x: State,
        mut record: Option<Recorder>,
    ) -> Result<(State, StepCounts), IntegrationError> {
        let period = self.modal.system().period();
        let scale = self.scales();
        let atol = scale.map(|s| s * self.tolerance);
        let h_max = period / 200.0;
        let mut t = t_start;
        let mut h = period / 2000.0;
        let mut counts = StepCounts::default();
        let mut rejects = 0usize;
        while t < t_end {
            let limit = (t_end - t)
                .min(self.modal.next_discontinuity(t) - t)
                .min(h_max);
            let drive = self.modal.drive_on(t, t + limit);
            let h_try = h.min(limit);
            let f = |tt: f64, xx: &State| self.rates(tt, xx, &drive).dx;
            let start = self.rates(t, &x, &drive);
            let lin = linearise(&f, t, &x, &start.dx, &scale, period);
            let step = rosenbrock_step(&f, t, &x, &start.dx, &lin, h_try);
            let err = step
                .as_ref()
                .map_or(f64::INFINITY, |s| error_norm(s, &x, &atol, self.tolerance));
            // A NaN error (a singular stage matrix) is a rejection too.
            let accepted = err <= 1.0;
            if !accepted {
                counts.rejected += 1;
                rejects += 1;
                if rejects > 200 || h_try <= 1e-14 * period {
                    return Err(match step {
                        Some(_) if err.is_finite() => IntegrationError::Stalled {
                            time: t,
                            events: rejects,
                        },
                        _ => IntegrationError::NonFinite { time: t },
                    });
                }
                let shrink = if err.is_finite() {
                    (0.9 * err.powf(-1.0 / 3.0)).max(0.2)
                } else {
                    0.25
                };
                h = h_try * shrink;
                continue;
            }
            rejects = 0;
            counts.accepted += 1;
            let step = step.expect("an accepted step exists");
            let mut done = (h_try, step.x, self.rates(t + h_try, &step.x, &drive));
            if let Some(at) = self.stick_crossing(&x, &start, &done.1, &done.2, h_try) {
                if let Some(s) = rosenbrock_step(&f, t, &x, &start.dx, &lin, at) {
                    done = (at, s.x, self.rates(t + at, &s.x, &drive));
                }
            }
            let (h_done, x_new, end) = done;
            if let Some(r) = record.as_mut() {
                r.push(self.segment(t, (&x, &start), h_done, (&x_new, &end)), t)?;
            }
            t += h_done;
            x = x_new;
            if !x.iter().all(|v| v.is_finite()) {
                return Err(IntegrationError::NonFinite { time: t });
            }
            h = (h_try * (0.9 * err.max(1e-10).powf(-1.0 / 3.0)).clamp(0.2, 5.0))
                .max(1e-9 * period);
        }
        Ok((x, counts))
    }

    /// Sliding velocity of each contact over a step of length `h`, as the
    /// Hermite cubic through its end values and rates.
    fn sliding_cubic(&self, i: usize, ends: [(&State, &Rates); 2], h: f64) -> crate::poly::Poly {
        let [(x0, r0), (x1, r1)] = ends;
        let (u0, du0) = r0.contact[i];
        let (u1, du1) = r1.contact[i];
        hermite_poly(x0[1] - u0, r0.dx[1] - du0, x1[1] - u1, r1.dx[1] - du1, h)
    }

    /// If some contact's sliding speed crosses the stick velocity within
    /// the step, the step length to the first crossing.
    fn stick_crossing(
        &self,
        x0: &State,
        r0: &Rates,
        x1: &State,
        r1: &Rates,
        h: f64,
    ) -> Option<f64> {
        let n = self.modal.system().contacts.len();
        let vs = self.stick_velocity;
        let mut first: Option<f64> = None;
        for i in 0..n {
            let cubic = self.sliding_cubic(i, [(x0, r0), (x1, r1)], h);
            // Skip the step's own start: it may sit on the threshold.
            let lo = 1e-9 * h;
            for level in [vs, -vs] {
                if let Some(r) = cubic.add_linear(-level, 0.0).first_sign_change(lo, h) {
                    if r < h * (1.0 - 1e-9) {
                        first = Some(first.map_or(r, |f: f64| f.min(r)));
                    }
                }
            }
        }
        first
    }

    /// The trajectory segment of one step of length `h`.
    fn segment(&self, t: f64, start: (&State, &Rates), h: f64, end: (&State, &Rates)) -> Segment {
        let ends = [start, end];
        let body = ends.map(|(x, r)| BodyState {
            y: x[0],
            v: x[1],
            a: r.dx[1],
        });
        let n = self.modal.system().contacts.len();
        let contacts = (0..n)
            .map(|i| ContactEnds {
                tip: [(t, start), (t + h, end)].map(|(tt, (x, r))| match &self.modal.tips()[i] {
                    ContactTip::Modal(_) => BodyState {
                        y: x[2 + 2 * i],
                        v: x[3 + 2 * i],
                        a: r.dx[3 + 2 * i],
                    },
                    ContactTip::Prescribed => self.modal.waveform_state(i, tt),
                }),
                velocity: ends.map(|(_, r)| r.contact[i]),
                friction: ends.map(|(_, r)| r.friction[i]),
                bristle: ends.map(|(x, r)| (x[bristle(i)], r.dx[bristle(i)])),
            })
            .collect();
        let states = (0..n)
            .map(|i| {
                let mid = self.sliding_cubic(i, ends, h).eval(0.5 * h);
                if mid.abs() < self.stick_velocity {
                    ContactState::Stick
                } else {
                    ContactState::Slip(mid.signum())
                }
            })
            .collect();
        Segment {
            t0: t,
            t1: t + h,
            y0: start.0[0],
            v0: start.0[1],
            motion: Motion::Integrated(IntegratedStep { body, contacts }),
            states,
        }
    }
}

/// Scaled RMS error norm over the integrated components (nonzero `atol`).
fn error_norm(step: &Step<N>, x: &State, atol: &State, rtol: f64) -> f64 {
    let mut sum = 0.0;
    let mut count = 0;
    for i in (0..N).filter(|&i| atol[i] > 0.0) {
        let scale = atol[i] + rtol * x[i].abs().max(step.x[i].abs());
        sum += (step.error[i] / scale).powi(2);
        count += 1;
    }
    (sum / count.max(1) as f64).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rom::friction::LawKind;
    use crate::rom::ode::dopri5_step;
    use crate::rom::stepper::{stepper_system, StepperParams};
    use crate::waveform::Waveform;

    /// The tripod of MODEL §1A on LuGre bristles (kinematic legs).
    fn tripod_lugre() -> BristleSystem {
        let params = StepperParams {
            total_mass: 0.0276,
            mu_k: 0.4,
            mu_s: 0.62,
            tilt: 0.0,
            drive: Waveform::poly5(100.0, 0.35, 200e-6).unwrap(),
        };
        let modal = ModalSystem::new(stepper_system(&params), vec![ContactTip::Prescribed]);
        let law = FrictionLaw {
            kind: LawKind::LuGre,
            sigma0: 1e5,
            sigma1: (1e5f64 * 0.0276).sqrt(),
            sigma2: 0.0,
            stribeck_velocity: 1e-3,
            stribeck_exponent: 2.0,
            breakaway_ratio: 0.5,
        };
        BristleSystem::new(modal, law, 1e-3, 1e-7)
    }

    #[test]
    fn rosenbrock_steps_agree_with_a_fine_explicit_reference() {
        // Two periods from rest: the adaptive Rosenbrock run (tolerance
        // 1e-7) against fixed Dormand–Prince steps of T/400 000, far below
        // the bristle's fastest time scale (σ₀|v|/g ≈ 1e5 /s: hλ ≈ 2.5e-3),
        // an independent method whose error is ~1e-15 here. They agree to
        // 1e-6 of the tip-velocity scale in velocity and 1e-6 of z_ss.
        let sys = tripod_lugre();
        let period = sys.modal.system().period();
        let (_, counts) = sys.simulate(0.0, 2.0 * period, 0.0, &[], &[0.0]).unwrap();
        let x_ros = sys
            .integrate(0.0, 2.0 * period, sys.start(0.0, &[], &[0.0]), None)
            .unwrap()
            .0;
        let n = 800_000;
        let h = 2.0 * period / n as f64;
        let mut x = sys.start(0.0, &[], &[0.0]);
        let drive = sys.modal.drive_on(0.0, h);
        let f = |t: f64, x: &State| sys.rates(t, x, &drive).dx;
        for k in 0..n {
            x = dopri5_step(&f, k as f64 * h, &x, h).x;
        }
        let v_scale = sys.modal.velocity_scale();
        let z_ss = 0.62 * 0.0276 * 9.81 / 1e5;
        assert!(
            (x_ros[1] - x[1]).abs() < 1e-6 * v_scale,
            "v {} vs {}",
            x_ros[1],
            x[1]
        );
        assert!((x_ros[bristle(0)] - x[bristle(0)]).abs() < 1e-6 * z_ss);
        // …in a few thousand steps where the explicit method needs 10⁵⁺.
        assert!(counts.accepted < 20_000, "{counts:?}");
    }
}
