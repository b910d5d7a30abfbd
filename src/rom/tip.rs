//! Model A with voltage-driven tips (MODEL §3): the first bending mode of the
//! bimorph legs, driven by a voltage and coupled to the body's acceleration
//! and to the friction force it transmits,
//!
//! `ÿ_p + 2ζ₁ω₁ ẏ_p + ω₁² y_p = K₁ ÿ_b + K₂ F/3 + K₃ V`,
//!
//! co-integrated with the body `M_t ÿ_b = F + F_ext` under the same Coulomb
//! law as the prescribed model. Between switches the system is smooth and is
//! integrated by adaptive Dormand–Prince steps; switching instants are
//! located by re-stepping from the last accepted state (Illinois on the step
//! size), so each event is placed to the integrator's tolerance.
//!
//! While the sphere sticks, `ẏ_b = −ẏ_p` and `F = −M_t ÿ_p − F_ext`, so the
//! tip equation becomes `(1 + K₁ + K₂M_t/3) ÿ_p = −2ζ₁ω₁ẏ_p − ω₁²y_p −
//! K₂F_ext/3 + K₃V`: the leg carries the body's inertia. The factor in
//! front must be positive ([`stick_mass_factor`]).

use super::events::IntegrationError;
use super::ode::{dopri5_step, error_norm};
use super::stepper::{stepper_system, StepperParams};
use super::system::{ContactState, FrictionSystem};
use super::trajectory::{BodyState, IntegratedStep, Motion, Segment, Trajectory};
use crate::piezo::{SampledSignal, TipModel};
use crate::poly::{illinois, Bracket};
use crate::waveform::Waveform;

/// `1 + K₁ + K₂ M_t/3`: the leg tip's effective inertia factor while the
/// body sticks to it. Must be positive for the stick phase to be well posed.
pub fn stick_mass_factor(tip: &TipModel, total_mass: f64) -> f64 {
    1.0 + tip.accel_gain + tip.force_gain * total_mass / 3.0
}

/// Which feedforward voltage drives the legs (MODEL §3).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum InputKind {
    /// `V_DC = y_p / K_DC`: static gain only.
    Dc,
    /// `V_piezo`: inversion of the tip dynamics.
    Inverse,
    /// `V_piezo + V_friction`: also cancels the steady-state body-acceleration
    /// and friction coupling.
    InverseFriction,
}

/// A periodic voltage computed once from nominal parameters and then held
/// fixed (so that a plant with perturbed parameters sees the same input):
/// either the ideal continuous feedforward or samples played by a DAC.
#[derive(Clone, Debug)]
pub enum VoltageInput {
    /// Evaluated exactly at any time (an ideal, infinitely fast DAC).
    Continuous(Box<ContinuousInput>),
    /// One period of DAC samples, linearly interpolated.
    Sampled(SampledSignal),
}

impl VoltageInput {
    /// Voltage at time `t`, V.
    pub fn voltage(&self, t: f64) -> f64 {
        match self {
            VoltageInput::Continuous(c) => c.voltage(t),
            VoltageInput::Sampled(s) => s.at(t),
        }
    }

    /// The next time after `t` at which the voltage may jump or kink (the
    /// integrator steps to it), s.
    pub fn next_discontinuity(&self, t: f64) -> f64 {
        match self {
            VoltageInput::Continuous(c) => c.next_discontinuity(t),
            VoltageInput::Sampled(s) => s.next_sample_after(t),
        }
    }
}

/// The continuous feedforward of MODEL §3 for one leg.
#[derive(Clone, Debug)]
pub struct ContinuousInput {
    kind: InputKind,
    desired: Waveform,
    nominal: TipModel,
    /// Nominal prescribed-tip steady cycle on `[0, T]`, for `V_friction`.
    steady: Option<Trajectory>,
}

impl ContinuousInput {
    /// Input of kind `kind` for the desired deflection of `params.drive`,
    /// inverting the nominal tip model `nominal`. `V_friction` uses the
    /// steady cycle of the nominal prescribed-tip model, `steady` (one period
    /// starting at t = 0).
    pub fn new(
        kind: InputKind,
        params: &StepperParams,
        nominal: TipModel,
        steady: Option<Trajectory>,
    ) -> Self {
        ContinuousInput {
            kind,
            desired: params.drive,
            nominal,
            steady: if kind == InputKind::InverseFriction {
                steady
            } else {
                None
            },
        }
    }

    /// Kind of input.
    pub fn kind(&self) -> InputKind {
        self.kind
    }

    /// Voltage at time `t`, V.
    pub fn voltage(&self, t: f64) -> f64 {
        let m = &self.nominal;
        let w = &self.desired;
        let (y, v, a) = (w.position(t), w.velocity(t), w.acceleration(t));
        match self.kind {
            InputKind::Dc => y / m.dc_gain(),
            InputKind::Inverse => self.v_piezo(y, v, a),
            InputKind::InverseFriction => self.v_piezo(y, v, a) + self.v_friction(t),
        }
    }

    fn v_piezo(&self, y: f64, v: f64, a: f64) -> f64 {
        self.nominal.inverse_voltage(y, v, a)
    }

    /// `V_friction = −(K₁ ÿ_b + K₂ F/3)/K₃` from the nominal steady cycle.
    fn v_friction(&self, t: f64) -> f64 {
        let Some(steady) = &self.steady else {
            return 0.0;
        };
        let local = t.rem_euclid(self.desired.period());
        let accel = steady.state(local).a;
        let friction = steady.friction_forces(local)[0];
        self.nominal.load_voltage(accel, friction / 3.0)
    }

    /// The next time after `t` at which the voltage may jump (a switch of
    /// the nominal steady cycle), or infinity.
    pub fn next_discontinuity(&self, t: f64) -> f64 {
        let Some(steady) = &self.steady else {
            return f64::INFINITY;
        };
        let period = self.desired.period();
        let tol = 1e-9 * period;
        let base = (t / period).floor() * period;
        let local = t - base;
        // Switch times of the steady cycle, repeated over the next period too,
        // so that a time just before a period end still finds one ahead.
        let ends = steady.segments.iter().map(|s| s.t1);
        ends.clone()
            .chain(ends.map(|b| b + period))
            .find(|&b| b > local + tol)
            .map_or(f64::INFINITY, |b| base + b)
    }
}

/// Model A with voltage-driven tips: the plant (mass, friction, tilt), its
/// tip model, and the voltage played to it.
#[derive(Clone, Debug)]
pub struct VoltageStepper {
    /// Plant parameters; `drive` is the desired deflection (the input's target).
    pub plant: StepperParams,
    /// Plant tip model.
    pub tip: TipModel,
    /// The voltage input.
    pub input: VoltageInput,
    /// The prescribed-tip system of the same plant (cached: the right-hand
    /// side needs its normal load and external force at every stage).
    system: FrictionSystem,
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Mode {
    Slip(f64),
    Stick,
}

/// Body `[y_b, v_b]` and tip `[y_p, v_p]` state.
type State = [f64; 4];

impl VoltageStepper {
    /// Plant `plant` with tip model `tip`, driven by `input`.
    pub fn new(plant: StepperParams, tip: TipModel, input: VoltageInput) -> Self {
        VoltageStepper {
            system: stepper_system(&plant),
            plant,
            tip,
            input,
        }
    }

    /// The prescribed-tip system with the same plant (used for the period,
    /// the normal load and the analysis's potential sticking set).
    pub fn system(&self) -> &FrictionSystem {
        &self.system
    }

    /// Tip state at rest under the voltage at `t`: static deflection `K_DC V`.
    pub fn rest_tip(&self, t: f64) -> BodyState {
        BodyState {
            y: self.tip.dc_gain() * self.input.voltage(t),
            v: 0.0,
            a: 0.0,
        }
    }

    /// Derivative of the state and the friction force on the body in `mode`.
    fn rhs(&self, mode: Mode, t: f64, x: &State) -> (State, f64) {
        let sys = &self.system;
        let c = &sys.contacts[0];
        let volts = self.input.voltage(t);
        let mass = self.plant.total_mass;
        match mode {
            Mode::Slip(s) => {
                let friction = c.kinetic_force(s);
                let body_accel = (friction + sys.external_force) / mass;
                let tip_accel = self
                    .tip
                    .accel((x[2], x[3]), body_accel, friction / 3.0, volts);
                ([x[1], body_accel, x[3], tip_accel], friction)
            }
            Mode::Stick => {
                let tip_accel = self.stick_tip_accel(t, x, sys);
                let friction = -mass * tip_accel - sys.external_force;
                ([x[1], -tip_accel, x[3], tip_accel], friction)
            }
        }
    }

    fn stick_tip_accel(&self, t: f64, x: &State, sys: &FrictionSystem) -> f64 {
        let m = &self.tip;
        let drive = -2.0 * m.zeta * m.omega * x[3]
            - m.omega * m.omega * x[2]
            - m.force_gain * sys.external_force / 3.0
            + m.voltage_gain * self.input.voltage(t);
        drive / stick_mass_factor(m, self.plant.total_mass)
    }

    /// Event function of a mode: crosses zero at a switch.
    fn switch_function(&self, mode: Mode, t: f64, x: &State) -> f64 {
        match mode {
            // Sliding velocity of the sphere over the track, times the slip sign:
            // positive while the slip continues.
            Mode::Slip(s) => s * (x[1] + x[3]),
            // Static margin: positive while static friction can hold.
            Mode::Stick => {
                let (_, friction) = self.rhs(mode, t, x);
                self.system.contacts[0].static_limit() - friction.abs()
            }
        }
    }

    /// Stick if static friction can hold the body on the tip, else slip in
    /// the direction the holding force would have to oppose.
    fn resolve(&self, t: f64, x: &mut State) -> Mode {
        x[1] = -x[3];
        let sys = &self.system;
        let hold = -self.plant.total_mass * self.stick_tip_accel(t, x, sys) - sys.external_force;
        if hold.abs() < sys.contacts[0].static_limit() {
            Mode::Stick
        } else {
            Mode::Slip(-hold.signum())
        }
    }

    /// Integrate from `t_start` to `t_end` with body velocity `v_start` and
    /// tip state `tip_start` (deflection and velocity).
    pub fn simulate(
        &self,
        t_start: f64,
        t_end: f64,
        v_start: f64,
        tip_start: BodyState,
    ) -> Result<Trajectory, IntegrationError> {
        let period = self.plant.drive.period();
        let scale_y = self.plant.drive.amplitude().max(1e-12);
        let scale_v = self.plant.drive.peak_velocity().max(1e-12);
        let atol = [
            1e-10 * scale_y,
            1e-10 * scale_v,
            1e-10 * scale_y,
            1e-10 * scale_v,
        ];
        let rtol = 1e-10;
        let h_max = period / 200.0;
        let mut t = t_start;
        let mut x: State = [0.0, v_start, tip_start.y, tip_start.v];
        let rel = x[1] + x[3];
        let mut mode = if rel.abs() <= 1e-14 * scale_v {
            self.resolve(t, &mut x)
        } else {
            Mode::Slip(rel.signum())
        };
        let mut h = period / 2000.0;
        let mut segments = Vec::new();
        let mut rejects = 0usize;
        while t < t_end {
            let limit = (t_end - t)
                .min(self.input.next_discontinuity(t) - t)
                .min(h_max);
            let h_try = h.min(limit);
            let f = |tt: f64, xx: &State| self.rhs(mode, tt, xx).0;
            let step = dopri5_step(&f, t, &x, h_try);
            let err = error_norm(&step, &x, &atol, rtol);
            if !err.is_finite() {
                return Err(IntegrationError::NonFinite { time: t });
            }
            if err > 1.0 {
                h = h_try * (0.9 * err.powf(-0.2)).max(0.2);
                rejects += 1;
                if rejects > 200 {
                    return Err(IntegrationError::Stalled {
                        time: t,
                        events: rejects,
                    });
                }
                continue;
            }
            rejects = 0;
            let (h_done, x_new, switched) = self.locate_switch(mode, t, &x, h_try, step.x);
            segments.push(self.segment(mode, t, &x, h_done, &x_new));
            t += h_done;
            x = x_new;
            if switched {
                mode = match mode {
                    Mode::Slip(_) => self.resolve(t, &mut x),
                    Mode::Stick => {
                        let (_, friction) = self.rhs(mode, t, &x);
                        Mode::Slip(-friction.signum())
                    }
                };
            }
            h = (h_try * (0.9 * err.max(1e-10).powf(-0.2)).clamp(0.2, 5.0)).max(1e-9 * period);
        }
        Ok(Trajectory {
            system: self.system.clone(),
            segments,
        })
    }

    /// If the accepted step crosses the mode's switch, shorten it to the
    /// crossing (Illinois on the step length, re-stepping from `x`).
    fn locate_switch(
        &self,
        mode: Mode,
        t: f64,
        x: &State,
        h: f64,
        x_end: State,
    ) -> (f64, State, bool) {
        let g = |hh: f64| -> (f64, State) {
            let f = |tt: f64, xx: &State| self.rhs(mode, tt, xx).0;
            let xs = if hh == h {
                x_end
            } else {
                dopri5_step(&f, t, x, hh).x
            };
            (self.switch_function(mode, t + hh, &xs), xs)
        };
        let (g_end, _) = g(h);
        if g_end > 0.0 {
            return (h, x_end, false);
        }
        let start = Bracket {
            a: 0.0,
            fa: self.switch_function(mode, t, x).max(f64::MIN_POSITIVE),
            b: h,
            fb: g_end,
        };
        // Keep the end just past the switch (g ≤ 0), so the new mode starts there.
        let b = illinois(|hh| g(hh).0, start, 1e-13 * h.max(f64::MIN_POSITIVE)).b;
        let (_, xb) = g(b);
        (b, xb, true)
    }

    fn segment(&self, mode: Mode, t: f64, x0: &State, h: f64, x1: &State) -> Segment {
        let (d0, f0) = self.rhs(mode, t, x0);
        let (d1, f1) = self.rhs(mode, t + h, x1);
        let state = match mode {
            Mode::Slip(s) => ContactState::Slip(s),
            Mode::Stick => ContactState::Stick,
        };
        Segment {
            t0: t,
            t1: t + h,
            y0: x0[0],
            v0: x0[1],
            motion: Motion::Integrated(Box::new(IntegratedStep {
                body: [
                    BodyState {
                        y: x0[0],
                        v: x0[1],
                        a: d0[1],
                    },
                    BodyState {
                        y: x1[0],
                        v: x1[1],
                        a: d1[1],
                    },
                ],
                tip: [
                    BodyState {
                        y: x0[2],
                        v: x0[3],
                        a: d0[3],
                    },
                    BodyState {
                        y: x1[2],
                        v: x1[3],
                        a: d1[3],
                    },
                ],
                friction: [f0, f1],
            })),
            states: vec![state],
        }
    }
}
