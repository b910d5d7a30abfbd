//! The voltages the reduced-order models with tip dynamics play
//! ([`super::dynamic`]): the continuous feedforward of MODEL §3 for the
//! tripod's legs, or DAC samples (any method, either device).
//!
//! While the tripod's body sticks to its legs, `ẏ_b = −ẏ_p` and
//! `F = −M_t ÿ_p − F_ext`, so the tip equation becomes `(1 + K₁ + K₂M_t/3)
//! ÿ_p = −2ζ₁ω₁ẏ_p − ω₁²y_p − K₂F_ext/3 + K₃V`: the leg carries the body's
//! inertia. The factor in front must be positive (scene validation checks
//! it); it is the determinant of the stick system in [`super::dynamic`].

use super::stepper::StepperParams;
use super::trajectory::Trajectory;
use crate::piezo::{SampledSignal, TipModel};
use crate::waveform::Waveform;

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
