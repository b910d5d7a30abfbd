//! The single-mode actuator model of MODEL §3 (bimorph leg) and §4 (stack):
//!
//! `ÿ + 2ζω ẏ + ω² y = K_a ÿ_b + K_f F + K_V V`,
//!
//! `y` the tip deflection along the actuator axis, `ÿ_b` the acceleration of
//! the body carrying the actuator (zero for a stack on a fixed base), `F` the
//! friction force the contact exerts on this tip and `V` the input voltage.
//! The bimorph has `K_a = K₁`, `K_f = K₂` (with `F` the force on one leg, so
//! that three equal legs give MODEL's `K₂ F/3`) and `K_V = K₃`; a stack has
//! `K_a = 0`, `K_f = K₁`, `K_V = K₂` in MODEL §4's letters.
//!
//! [`TipIntegrator`] advances it in step with an engine that supplies `F`
//! and `ÿ_b` only after its own step (see there for the coupling scheme).

use rustfft::num_complex::Complex;

/// First mode of one actuator.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TipModel {
    /// Natural frequency ω, rad/s.
    pub omega: f64,
    /// Damping ratio ζ.
    pub zeta: f64,
    /// Body-acceleration coupling `K_a` (dimensionless; bimorph K₁).
    pub accel_gain: f64,
    /// Tip-force coupling `K_f`, 1/kg (bimorph K₂, stack K₁).
    pub force_gain: f64,
    /// Voltage gain `K_V`, m/(V s²) (bimorph K₃, stack K₂).
    pub voltage_gain: f64,
}

impl TipModel {
    /// Static gain `K_DC = K_V/ω²`, m/V.
    pub fn dc_gain(&self) -> f64 {
        self.voltage_gain / (self.omega * self.omega)
    }

    /// Tip acceleration from the modal equation, m/s², for tip state
    /// `(y, ẏ)`, body acceleration `body_accel`, force on the tip `force` and
    /// voltage `volts`.
    pub fn accel(&self, tip: (f64, f64), body_accel: f64, force: f64, volts: f64) -> f64 {
        let (y, v) = tip;
        -2.0 * self.zeta * self.omega * v - self.omega * self.omega * y
            + self.accel_gain * body_accel
            + self.force_gain * force
            + self.voltage_gain * volts
    }

    /// Voltage that makes the unloaded tip follow `(y, ẏ, ÿ)` exactly:
    /// `V_piezo = (ÿ + 2ζω ẏ + ω² y)/K_V`, V.
    pub fn inverse_voltage(&self, y: f64, v: f64, a: f64) -> f64 {
        (a + 2.0 * self.zeta * self.omega * v + self.omega * self.omega * y) / self.voltage_gain
    }

    /// Voltage that cancels the mechanical forcing `K_a ÿ_b + K_f F`:
    /// `V_friction = −(K_a ÿ_b + K_f F)/K_V`, V.
    pub fn load_voltage(&self, body_accel: f64, force: f64) -> f64 {
        -(self.accel_gain * body_accel + self.force_gain * force) / self.voltage_gain
    }

    /// Frequency response voltage → deflection at `w` rad/s,
    /// `K_V/(ω² − w² + 2jζωw)`, m/V.
    pub fn frequency_response(&self, w: f64) -> Complex<f64> {
        let den = Complex::new(
            self.omega * self.omega - w * w,
            2.0 * self.zeta * self.omega * w,
        );
        Complex::new(self.voltage_gain, 0.0) / den
    }
}

/// Tip deflection, velocity and acceleration along the actuator axis.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TipState {
    /// Deflection, m.
    pub y: f64,
    /// Velocity, m/s.
    pub v: f64,
    /// Acceleration, m/s².
    pub a: f64,
}

/// The modal tip advanced one engine step at a time.
///
/// The engine needs the tip velocity at the end of a step *before* it
/// solves the step, and it yields the friction force and the body's
/// acceleration only *after*. Using the last step's force explicitly is
/// unstable while the contact sticks: the tip then carries the inertia `m_c`
/// of whatever sticks to it, and the lagged force feeds back with gain
/// `β = K_f m_c + K_a` (about 24 for the tripod legs, MODEL §1A), which a
/// one-step delay turns into an oscillation growing by `β` per step.
/// The standard added-mass cure is used: while sticking, the forcing is
/// predicted as `u_last + β (d_last − a_new)`, `d_last` the relative
/// acceleration the engine measured over the last step (that of the body
/// the tip touches minus that of the body carrying it, which equals the
/// tip's acceleration while they stick). It is exact when the sticking load
/// really is `m_c` — also in the first sticking step after a slip, where
/// `u_last` still holds kinetic friction and `β d_last` removes exactly the
/// inertial part of it — and leaves an error factor `(β − β_true)/(1 + β)`
/// per step otherwise. While slipping the friction is kinetic and does not
/// depend on the tip's acceleration, so `β = 0`.
///
/// Steps are Newmark average-acceleration (trapezoidal): second order and
/// free of numerical damping, which matters with ζ as small as 0.016. The
/// trapezoid assumes a continuous acceleration; where the forcing jumps (a
/// stick/slip switch changes the friction by up to μ_s N + μ_k N) the step
/// after it is a backward step instead ([`TipIntegrator::restart`]), which
/// does not carry half of the old acceleration across the jump.
#[derive(Clone, Debug)]
pub struct TipIntegrator {
    /// The model.
    pub model: TipModel,
    /// Current state.
    pub state: TipState,
    /// The next step starts after a jump of the forcing.
    restart: bool,
    /// How the last step's end acceleration, velocity and deflection move
    /// per m/s² of extra forcing in it (1/s⁰, s, s²): see [`Self::nudge`].
    reach: [f64; 3],
}

impl TipIntegrator {
    /// The tip at rest under a constant voltage `volts` and constant
    /// mechanical forcing `forcing` (`K_a ÿ_b + K_f F`): static deflection.
    pub fn at_rest(model: TipModel, volts: f64, forcing: f64) -> Self {
        let y = (model.voltage_gain * volts + forcing) / (model.omega * model.omega);
        TipIntegrator {
            model,
            state: TipState { y, v: 0.0, a: 0.0 },
            restart: false,
            reach: [0.0; 3],
        }
    }

    /// Treat the next step as following a jump of the forcing.
    pub fn restart(&mut self) {
        self.restart = true;
    }

    /// Advance by `dt` to a time where the voltage is `volts`, with the
    /// measured mechanical forcing `forcing` (`K_a ÿ_b + K_f F` from the
    /// latest engine step, m/s²), the added-mass estimate `added_mass` (β,
    /// dimensionless: 0 while slipping) and the relative acceleration
    /// measured over that step, `relative_accel` (m/s²). Returns the new state.
    pub fn step(
        &mut self,
        dt: f64,
        volts: f64,
        forcing: f64,
        added_mass: f64,
        relative_accel: f64,
    ) -> TipState {
        let m = &self.model;
        let (w, z) = (m.omega, m.zeta);
        let TipState { y, v, a } = self.state;
        let beta = added_mass;
        // Weight of the new acceleration in the step: ½ (trapezoid) or 1
        // (backward step after a jump).
        let (c, a_old) = if std::mem::take(&mut self.restart) {
            (1.0, 0.0)
        } else {
            (0.5, a)
        };
        let rhs = m.voltage_gain * volts + forcing + beta * relative_accel
            - 2.0 * z * w * (v + 0.5 * dt * a_old)
            - w * w * (y + dt * v + 0.25 * dt * dt * a_old);
        let den = 1.0 + beta + 2.0 * c * z * w * dt + 0.5 * c * w * w * dt * dt;
        let a_new = rhs / den;
        self.reach = [1.0 / den, dt * c / den, 0.5 * dt * dt * c / den];
        let v_new = v + dt * (0.5 * a_old + c * a_new);
        let y_new = y + dt * v + 0.5 * dt * dt * (0.5 * a_old + c * a_new);
        self.state = TipState {
            y: y_new,
            v: v_new,
            a: a_new,
        };
        self.state
    }
}

impl TipIntegrator {
    /// How far the last step's end velocity moves per m/s² of extra
    /// forcing in that step, s.
    pub fn velocity_reach(&self) -> f64 {
        self.reach[1]
    }

    /// Add `forcing` m/s² to the last step's forcing, as if it had been
    /// there (its implicit update, with the same added mass): the end
    /// state moves along the step's own response. A constraint force
    /// found after the step (tips stuck to one rigid body,
    /// [`crate::engine::actuation`]) enters this way.
    pub fn nudge(&mut self, forcing: f64) {
        let [a, v, y] = self.reach;
        self.state.a += a * forcing;
        self.state.v += v * forcing;
        self.state.y += y * forcing;
    }
}

/// Simulate one unloaded-or-prescribed tip: body acceleration `body_accel(t)`
/// and force `force(t)` given as functions (no feedback), voltage `volts(t)`,
/// from rest under `volts(t0)` at `t0`, `steps` steps of `dt`. Returns the
/// state after every step (index 0 = the start).
pub fn simulate_prescribed(
    model: TipModel,
    volts: impl Fn(f64) -> f64,
    body_accel: impl Fn(f64) -> f64,
    force: impl Fn(f64) -> f64,
    t0: f64,
    dt: f64,
    steps: usize,
) -> Vec<TipState> {
    let forcing = |t: f64| model.accel_gain * body_accel(t) + model.force_gain * force(t);
    let mut tip = TipIntegrator::at_rest(model, volts(t0), forcing(t0));
    let mut out = Vec::with_capacity(steps + 1);
    out.push(tip.state);
    for k in 1..=steps {
        let t = t0 + k as f64 * dt;
        out.push(tip.step(dt, volts(t), forcing(t), 0.0, 0.0));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    const LEG: TipModel = TipModel {
        omega: 1501.0,
        zeta: 0.045,
        accel_gain: -1.57,
        force_gain: 2.8e3,
        voltage_gain: 5.22,
    };

    #[test]
    fn harmonic_response_matches_the_frequency_response() {
        // Drive at 200 Hz for 60 periods (the transient decays as
        // exp(−ζω t) = e^−20), then compare the amplitude with |G|·V₀.
        // Newmark's period error is (ω dt)²/12 ≈ 2e-7 at dt = 1e-6 s.
        let w = 2.0 * std::f64::consts::PI * 200.0;
        let dt = 1e-6;
        let steps = (0.3 / dt) as usize;
        let out = simulate_prescribed(LEG, |t| (w * t).sin(), |_| 0.0, |_| 0.0, 0.0, dt, steps);
        let tail = &out[steps - 5000 * 3..];
        let amp = tail.iter().map(|s| s.y.abs()).fold(0.0, f64::max);
        let expected = LEG.frequency_response(w).norm();
        assert!((amp / expected - 1.0).abs() < 1e-4, "{amp} vs {expected}");
    }

    #[test]
    fn added_mass_prediction_keeps_a_sticking_tip_stable() {
        // A tip carrying mass m_c through a sticking contact: the engine's
        // force is −m_c × (the tip's mean acceleration over the last step).
        // Explicit (β = 0) grows by |β_true| per step; with β = β_true the
        // scheme reproduces (1 + β) ÿ = −2ζωẏ − ω²y exactly: the static
        // deflection decays at the heavier mode's frequency ω/√(1+β).
        let m_c = 0.0276 / 3.0;
        let beta = LEG.force_gain * m_c;
        let run = |beta_used: f64| {
            let mut tip = TipIntegrator::at_rest(LEG, 10.0, 0.0);
            let (mut force, mut accel) = (0.0, 0.0);
            let mut peak: f64 = 0.0;
            for _ in 0..20_000 {
                let s0 = tip.state;
                let s = tip.step(1e-5, 0.0, LEG.force_gain * force, beta_used, accel);
                accel = (s.v - s0.v) / 1e-5;
                force = -m_c * accel;
                peak = peak.max(s.y.abs());
            }
            peak
        };
        let y0 = LEG.dc_gain() * 10.0;
        assert!(run(0.0) > 1e3 * y0 || run(0.0).is_nan());
        assert!(run(beta) <= y0 * (1.0 + 1e-9), "{} vs {y0}", run(beta));
    }
}
