//! Position control in the pattern commercial stick-slip controllers
//! share (vendor closed-loop manuals): step coarsely toward the target,
//! scan within one actuator stroke, hold inside a dead band, and slip on
//! purpose to leave the actuator near mid-stroke.
//!
//! - **Step** (one drive cycle per update): the velocity command moves
//!   toward `sign(e)·min(v_max, √(2 a_max |e|))` (the braking profile of
//!   the acceleration limit) by at most `a_max T` per cycle, and a profile
//!   position `p` advances with it. The amplitude is the nominal v̄(u)
//!   map's inverse (the forward map for `v > 0`, the reversed one for
//!   `v < 0`, extrapolated beyond its ends, limited to ±`amplitude_limit`)
//!   at the command plus a tracking term, `v + k_t (p − y)/T` with
//!   `k_t` = [`TRACKING_GAIN`]: a plant slower than the map is pushed
//!   harder. If the measured position still falls further than
//!   `following_error` behind the profile, the controller stops and holds
//!   (a fault, reported).
//! - **Scan** (one control sample per update, `1/rate`): once `|e|` is
//!   within `scan_switch`, PID on the measured position moves the
//!   actuators' slow deflection `d` (as the body displacement it carries),
//!   in velocity form: `Δd_k = k_p (e_k − e_{k−1}) + k_i e_k + k_d (e_k −
//!   2e_{k−1} + e_{k−2})`, limited to `±scan_velocity · h` per sample and
//!   `d` to `±scan_stroke` about the run's start (no integrator to wind
//!   up; at the stroke with the error still outside the window, one step
//!   cycle is taken). With the body stuck to the tips, `y = d + const`,
//!   and the integral law alone makes `e_{k+1} = (1 − k_i) e_k`. The
//!   rate limit keeps the body stuck: a change `Δv` of the deflection's
//!   rate rings the actuator with an acceleration up to `Δv ω`, and the
//!   contacts hold the body only below `a_s = Σ μ_s N / M`; the default
//!   `scan_velocity = a_s / (4 ω)` leaves a factor 2 for a reversal.
//! - **Hold**: after `hold_samples` consecutive samples inside `window`,
//!   `d` is held; scanning resumes only if `|e|` exceeds `dead_band`.
//!   A dead band below the sensor's noise floor makes the hold hunt.
//! - **Slip**: holding with `|d|` beyond `recentre`, the deflection is
//!   returned to mid-stroke in `slip_time` s, so fast that the body slips
//!   rather than follows; scanning then corrects what the slip moved.
//!
//! Transfers are bumpless: entering scan, the integral is set so that the
//! first command continues from the deflection the actuator has; a step
//! cycle starts and ends at the deflection it found.

use super::velocity::AmplitudeMap;
use super::{Command, Controller, Mode, Reading};

/// Fraction of the profile's lag the stepping amplitude makes up per
/// cycle (module docs).
pub const TRACKING_GAIN: f64 = 0.5;

/// The settings of [`PositionController`] (SI).
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct PositionSettings {
    /// Target position, m (on the true position's axis).
    pub target: f64,
    /// "Target reached" window, ± m.
    pub window: f64,
    /// Hold dead band, ± m.
    pub dead_band: f64,
    /// Consecutive samples inside the window before holding.
    pub hold_samples: usize,
    /// Control sample time in scan and hold, s.
    pub sample_time: f64,
    /// Scan PID gains per sample (dimensionless).
    pub scan_gains: [f64; 3],
    /// Largest deflection about the run's start, m of body motion.
    pub scan_stroke: f64,
    /// Largest deflection rate while scanning, m/s.
    pub scan_velocity: f64,
    /// Distance to the target below which stepping gives way to scanning, m.
    pub scan_switch: f64,
    /// Stepping velocity limit, m/s.
    pub velocity_limit: f64,
    /// Stepping acceleration limit, m/s².
    pub acceleration_limit: f64,
    /// Largest lag of the measured position behind the stepping profile, m.
    pub following_error: f64,
    /// Deflection beyond which a hold re-centres by a forced slip, m.
    pub recentre: f64,
    /// Duration of the forced slip's return, s.
    pub slip_time: f64,
    /// Drive period, s.
    pub period: f64,
    /// Largest |stepping amplitude scale|.
    pub amplitude_limit: f64,
    /// The notch the scan PID's error passes through first, if any.
    pub scan_notch: Option<Notch>,
}

/// A second-order notch on the scan error: zeros on the unit circle at
/// `frequency`, poles at `pole_radius` on the same angle, unit gain at DC,
/// `H(z) = g (1 − 2cos θ z⁻¹ + z⁻²)/(1 − 2r cos θ z⁻¹ + r² z⁻²)`,
/// `θ = 2π f h` (the standard digital notch: the zeros null the
/// frequency, the poles set the width).
///
/// Why the scan needs one: stuck to its actuators, the body rides their
/// lightly damped mode (the lab stage: one mode of both stacks and the
/// stage, 2.6 kHz with ζ = 0.008), and integral action sampled at 20 kHz
/// destabilises it for every `k_i > 0` (ρ = 1.041 per sample at the
/// shipped 0.1, tested against the linear loop in `tests/control.rs`).
/// With the notch at that mode (pole radius 0.7) the linear loop is
/// stable up to `k_i` = 0.3 and over ±5 % of the mode's frequency.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Notch {
    /// Notched frequency, Hz.
    pub frequency: f64,
    /// Radius of the poles, in (0, 1): smaller is wider.
    pub pole_radius: f64,
}

impl Notch {
    /// `[b0, b1, b2, a1, a2]` at sample time `h` s (DC gain 1).
    fn coefficients(&self, h: f64) -> [f64; 5] {
        let c = (std::f64::consts::TAU * self.frequency * h).cos();
        let r = self.pole_radius;
        let (a1, a2) = (-2.0 * r * c, r * r);
        let g = (1.0 + a1 + a2) / (2.0 - 2.0 * c);
        [g, -2.0 * c * g, g, a1, a2]
    }
}

/// The vendor-style position controller (module docs).
#[derive(Clone, Debug)]
pub struct PositionController {
    s: PositionSettings,
    forward: AmplitudeMap,
    backward: AmplitudeMap,
    mode: Mode,
    /// Scan only: never step, hold or slip (the scan loop's step map).
    scan_only: bool,
    /// The last two errors, e_{k−1} and e_{k−2}, m.
    errors: [f64; 2],
    offset: f64,
    inside: usize,
    velocity: f64,
    profile: Option<f64>,
    /// Set when the following error was exceeded.
    fault: Option<f64>,
    /// The notch's last two inputs and outputs `[x₋₁, x₋₂, u₋₁, u₋₂]`, m.
    notch: [f64; 4],
}

impl PositionController {
    /// A controller with settings `s`, stepping by the forward map (`u >
    /// 0`, v̄ > 0) and the backward one (`u < 0`, v̄ < 0), starting in
    /// step mode with the actuators at their start deflection.
    pub fn new(s: PositionSettings, forward: AmplitudeMap, backward: AmplitudeMap) -> Self {
        PositionController {
            s,
            forward,
            backward,
            mode: Mode::Step,
            scan_only: false,
            errors: [0.0; 2],
            offset: 0.0,
            inside: 0,
            velocity: 0.0,
            profile: None,
            fault: None,
            notch: [0.0; 4],
        }
    }

    /// The same controller scanning only, from deflection `offset` (the
    /// scan loop whose step map gives the fine positioning's stability).
    pub fn scan_only(&self, offset: f64) -> Self {
        let mut c = self.clone();
        c.scan_only = true;
        c.fault = None;
        c.mode = Mode::Scan;
        c.offset = offset;
        c.errors = [0.0; 2];
        c.notch = [0.0; 4];
        c
    }

    /// The change of [`Controller::state`] along which the deflection
    /// moves by one metre (the step map's neutral direction).
    pub fn actuator_shift(&self) -> Vec<f64> {
        let mut v = vec![0.0, 0.0, 1.0];
        if self.s.scan_notch.is_some() {
            v.extend([0.0; 4]);
        }
        v
    }

    /// The settings.
    pub fn settings(&self) -> &PositionSettings {
        &self.s
    }

    /// The measured position at which the following error was exceeded.
    pub fn fault(&self) -> Option<f64> {
        self.fault
    }

    /// The amplitude that steps at `v` m/s in the direction `direction`
    /// (its map's slowest stepping below that map's range).
    fn amplitude_for(&self, v: f64, direction: f64) -> f64 {
        let map = if direction >= 0.0 {
            &self.forward
        } else {
            &self.backward
        };
        let (lo, hi) = map.range();
        let slowest = if direction >= 0.0 { lo } else { hi };
        let v = if direction * v < direction * slowest {
            slowest
        } else {
            v
        };
        let limit = self.s.amplitude_limit;
        map.inverse_extrapolated(v)
            .map_or(0.0, |u| u.clamp(-limit, limit))
    }

    fn enter_scan(&mut self, error: f64) {
        self.mode = Mode::Scan;
        // Bumpless: the increments start from the deflection held, with no
        // proportional or derivative kick from an error history.
        self.errors = [error; 2];
        // The notch as if the error had been constant (unit DC gain).
        self.notch = [error; 4];
        self.inside = 0;
    }

    /// The error through the notch (unchanged without one).
    fn notched(&mut self, error: f64) -> f64 {
        let Some(n) = self.s.scan_notch else {
            return error;
        };
        let [b0, b1, b2, a1, a2] = n.coefficients(self.s.sample_time);
        let [x1, x2, u1, u2] = self.notch;
        let u = b0 * error + b1 * x1 + b2 * x2 - a1 * u1 - a2 * u2;
        self.notch = [error, x1, u, u1];
        u
    }

    fn scan(&mut self, error: f64) -> Command {
        let [kp, ki, kd] = self.s.scan_gains;
        let [e1, e2] = self.errors;
        let raw = error;
        let error = self.notched(raw);
        let step = kp * (error - e1) + ki * error + kd * (error - 2.0 * e1 + e2);
        let rate = self.s.scan_velocity * self.s.sample_time;
        let limit = self.s.scan_stroke;
        let d = (self.offset + step.clamp(-rate, rate)).clamp(-limit, limit);
        self.errors = [error, e1];
        self.offset = d;
        if !self.scan_only {
            if raw.abs() <= self.s.window {
                self.inside += 1;
            } else {
                self.inside = 0;
            }
            if self.inside >= self.s.hold_samples {
                self.mode = Mode::Hold;
            }
        }
        Command::ramp(Mode::Scan, d, self.s.sample_time)
    }

    fn step(&mut self, error: f64, position: f64) -> Command {
        let s = &self.s;
        let brake = (2.0 * s.acceleration_limit * error.abs()).sqrt();
        let want = error.signum() * s.velocity_limit.min(brake);
        let dv = s.acceleration_limit * s.period;
        self.velocity += (want - self.velocity).clamp(-dv, dv);
        let profile = self.profile.get_or_insert(position);
        *profile += self.velocity * s.period;
        let lag = *profile - position;
        if lag.abs() > s.following_error {
            self.fault = Some(position);
            self.mode = Mode::Hold;
            return Command::ramp(Mode::Hold, self.offset, s.sample_time);
        }
        let v = self.velocity + TRACKING_GAIN * lag / s.period;
        let u = self.amplitude_for(v, error.signum());
        Command::step(u, self.offset)
    }
}

impl Controller for PositionController {
    fn update(&mut self, r: &Reading) -> Command {
        let error = self.s.target - r.position;
        if self.fault.is_some() {
            return Command::ramp(Mode::Hold, self.offset, self.s.sample_time);
        }
        if self.scan_only {
            return self.scan(error);
        }
        match self.mode {
            Mode::Step => {
                if error.abs() <= self.s.scan_switch {
                    self.profile = None;
                    self.velocity = 0.0;
                    self.enter_scan(error);
                    self.scan(error)
                } else {
                    self.step(error, r.position)
                }
            }
            Mode::Scan => {
                let at_limit = self.offset.abs() >= self.s.scan_stroke
                    && error.signum() == self.offset.signum();
                if error.abs() > 2.0 * self.s.scan_switch || at_limit {
                    // Out of the actuator's reach: one step toward it.
                    self.mode = Mode::Step;
                    self.velocity = 0.0;
                    self.profile = None;
                    self.step(error, r.position)
                } else {
                    self.scan(error)
                }
            }
            Mode::Hold => {
                if error.abs() > self.s.dead_band {
                    self.enter_scan(error);
                    self.scan(error)
                } else if self.offset.abs() > self.s.recentre {
                    self.mode = Mode::Slip;
                    self.offset = 0.0;
                    Command::ramp(Mode::Slip, 0.0, self.s.slip_time)
                } else {
                    Command::ramp(Mode::Hold, self.offset, self.s.sample_time)
                }
            }
            Mode::Slip => {
                self.enter_scan(error);
                self.scan(error)
            }
        }
    }

    fn state(&self) -> Vec<f64> {
        let mut s = vec![self.errors[0], self.errors[1], self.offset];
        if self.s.scan_notch.is_some() {
            s.extend(self.notch);
        }
        s
    }

    fn set_state(&mut self, state: &[f64]) {
        self.errors = [state[0], state[1]];
        self.offset = state[2];
        if let Some(n) = state.get(3..7) {
            self.notch.copy_from_slice(n);
        }
    }

    fn state_scale(&self) -> Option<Vec<f64>> {
        let w = self.s.window.max(1e-12);
        Some(vec![w; self.state().len()])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn settings() -> PositionSettings {
        PositionSettings {
            target: 1e-6,
            window: 5e-9,
            dead_band: 1e-8,
            hold_samples: 5,
            sample_time: 5e-5,
            scan_gains: [0.0, 0.4, 0.0],
            scan_stroke: 2e-6,
            scan_velocity: 1.0,
            scan_switch: 1.5e-6,
            velocity_limit: 1e-3,
            acceleration_limit: 1.0,
            following_error: 1e-5,
            recentre: 0.5e-6,
            slip_time: 5e-5,
            period: 2e-3,
            amplitude_limit: 2.0,
            scan_notch: None,
        }
    }

    fn map(sign: f64) -> AmplitudeMap {
        AmplitudeMap::new(vec![(sign * 0.5, sign * 1e-4), (sign * 1.5, sign * 5e-4)])
    }

    /// On a static plant (the body follows the deflection exactly) the
    /// integral law contracts the error by 1 − k_i per sample, enters the
    /// hold after `hold_samples` inside the window, and re-centres by a
    /// slip once its deflection exceeds `recentre`.
    #[test]
    fn scan_hold_and_slip_on_a_static_plant() {
        let mut c = PositionController::new(settings(), map(1.0), map(-1.0));
        let (mut y, mut offset, mut errors, mut modes) = (0.0, 0.0, vec![], vec![]);
        for k in 0..60 {
            let cmd = c.update(&Reading {
                time: k as f64 * 5e-5,
                position: y,
                cycle: k,
            });
            modes.push(cmd.mode);
            match cmd.mode {
                Mode::Slip => y += 0.0, // the body slips: stays
                _ => y += cmd.offset - offset,
            }
            offset = cmd.offset;
            errors.push(1e-6 - y);
        }
        for k in 1..6 {
            let r = errors[k] / errors[k - 1];
            assert!((r - 0.6).abs() < 1e-9, "sample {k}: ratio {r}");
        }
        // Inside the window for `hold_samples`, the controller holds; held
        // at 1 µm > recentre, its first hold update is a slip (the body
        // stays), then scanning from the centred actuator finds the error
        // unchanged, inside the window, and holds at a small deflection.
        let slip = modes.iter().position(|&m| m == Mode::Slip).unwrap();
        assert!(errors[slip - 5..slip].iter().all(|e| e.abs() <= 5e-9));
        assert!(modes[slip + 1..].contains(&Mode::Hold));
        assert!(c.offset.abs() < 1e-8, "held at {}", c.offset);
        assert!(errors.last().unwrap().abs() < 5e-9);
    }
}
