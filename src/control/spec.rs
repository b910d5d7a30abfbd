//! The `[control]` scene section: its keys, defaults and rules in one
//! place.

use serde::{Deserialize, Serialize};

/// Closed-loop control (`piezostep control`): the controller, its gains,
/// the sensor delay and the run length. Every key has a default, so any
/// scene can be run in closed loop; `--velocity` sets the target.
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct ControlSpec {
    /// Target mean velocity, m/s (velocity control; `--velocity` overrides).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub velocity: Option<f64>,
    /// Proportional loop gain per cycle, dimensionless (divided by the
    /// map's slope dv̄/du; see docs/control.md), ≥ 0.
    pub kp: f64,
    /// Integral loop gain per cycle, dimensionless, ≥ 0 (on a plant that
    /// settles within a cycle the error shrinks by 1 − ki per cycle).
    pub ki: f64,
    /// Largest |amplitude scale| the controller commands (1 = the scene's
    /// drive amplitude), > 0.
    pub amplitude_limit: f64,
    /// Amplitude scales at which the nominal plant's open-loop v̄ map
    /// (the feedforward's inverse) is computed: at least 2 distinct
    /// values inside ±amplitude_limit.
    pub map: Vec<f64>,
    /// Drive cycles per closed-loop run, 2 … 1e6.
    pub cycles: usize,
    /// Cycles at the end over which the closed-loop v̄ is averaged,
    /// 1 … cycles.
    pub average_cycles: usize,
    /// Delay between the sensor's sample and the controller's use of it
    /// (conversion, computation, amplifier latency), s, ≥ 0.
    pub delay: f64,
    /// Seed of the sensor noise in the loop; run i of `--seeds N` uses
    /// `seed + i`.
    pub seed: u64,
    /// Target position, m from the start (position control; `--position`
    /// overrides).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub position: Option<f64>,
    /// "Target reached" window, ± m (`--window` overrides), > 0.
    pub window: f64,
    /// Hold dead band, ± m: holding, scanning resumes when the measured
    /// error exceeds it; omitted = the window (a wider band lets the true
    /// position leave the window while holding). At least the window.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub dead_band: Option<f64>,
    /// Consecutive samples inside the window before holding, 1 … 1e6.
    pub hold_samples: usize,
    /// Control sample rate while scanning and holding, Hz: at least 2 per
    /// drive period, at most 1 MHz.
    pub rate: f64,
    /// Scan PID gains per sample `[kp, ki, kd]`, dimensionless, each 0 …
    /// 2 (ki alone contracts a stuck body's error by 1 − ki per sample).
    pub scan_gains: [f64; 3],
    /// Largest scan deflection about the run's start, m of body motion;
    /// omitted = half the drive amplitude.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub scan_stroke: Option<f64>,
    /// Largest deflection rate while scanning, m/s; omitted = a_s/(4 ω),
    /// with a_s = Σ μ_s N / M the acceleration the contacts hold the body
    /// at and ω the fastest actuator mode (docs/control.md).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub scan_velocity: Option<f64>,
    /// Distance to the target below which stepping gives way to scanning,
    /// m; omitted = half the scan stroke. At most the scan stroke.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub scan_switch: Option<f64>,
    /// Stepping velocity limit, m/s; omitted = the nominal map's v̄ at the
    /// scene's own amplitude (1).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub velocity_limit: Option<f64>,
    /// Stepping acceleration limit, m/s²; omitted = the velocity limit
    /// reached in 4 drive periods.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub acceleration_limit: Option<f64>,
    /// Largest lag of the measured position behind the stepping profile
    /// before the controller stops with a fault, m; omitted = 10 periods
    /// at the velocity limit.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub following_error: Option<f64>,
    /// Held deflection beyond which a forced slip re-centres the
    /// actuators, m; omitted = 0.8 × the scan stroke.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub recentre: Option<f64>,
    /// Notch on the scan error, Hz, below the sample rate's Nyquist
    /// frequency; 0 = none; omitted = the stuck mode of the nominal plant
    /// (the body stuck to all its actuators, docs/control.md), which
    /// integral action at the control rate would otherwise destabilise.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub notch: Option<f64>,
    /// Radius of the notch's poles, in (0, 1): smaller is wider (0.7
    /// keeps the lab stage's scan stable over ±5 % of its mode).
    pub notch_pole: f64,
    /// Duration of the forced slip's return to mid-stroke, s, > 0.
    pub slip_time: f64,
    /// Length of a position run, s, > 0 (at most 1e4 drive periods).
    pub duration: f64,
}

impl Default for ControlSpec {
    fn default() -> Self {
        ControlSpec {
            velocity: None,
            kp: 0.0,
            ki: 0.5,
            amplitude_limit: 2.0,
            map: (0..=8).map(|k| 0.5 + 0.125 * k as f64).collect(),
            cycles: 200,
            average_cycles: 20,
            delay: 0.0,
            seed: 1,
            position: None,
            window: 5e-9,
            dead_band: None,
            hold_samples: 20,
            rate: 20e3,
            scan_gains: [0.0, 0.1, 0.0],
            scan_stroke: None,
            scan_velocity: None,
            scan_switch: None,
            velocity_limit: None,
            acceleration_limit: None,
            following_error: None,
            recentre: None,
            notch: None,
            notch_pole: 0.7,
            slip_time: 50e-6,
            duration: 0.3,
        }
    }
}

/// A `[control]` value out of range: the key and what is allowed.
#[derive(Clone, Debug, PartialEq)]
pub struct ControlError {
    /// The key, e.g. `control.ki`.
    pub key: String,
    /// The value as given.
    pub value: String,
    /// What is allowed.
    pub allowed: String,
}

impl ControlSpec {
    /// Check every value; `period` is the drive period, s.
    pub fn check(&self, period: f64) -> Result<(), ControlError> {
        let bad = |key: &str, value: String, allowed: &str| {
            Err(ControlError {
                key: format!("control.{key}"),
                value,
                allowed: allowed.into(),
            })
        };
        if let Some(v) = self.velocity {
            if !v.is_finite() {
                return bad("velocity", v.to_string(), "a finite velocity, m/s");
            }
        }
        for (key, g) in [("kp", self.kp), ("ki", self.ki)] {
            if !(g.is_finite() && (0.0..=100.0).contains(&g)) {
                return bad(key, g.to_string(), "a loop gain per cycle, 0 … 100");
            }
        }
        let limit = self.amplitude_limit;
        if !(limit.is_finite() && limit > 0.0 && limit <= 10.0) {
            return bad(
                "amplitude_limit",
                limit.to_string(),
                "a scale of the drive amplitude, > 0 and ≤ 10",
            );
        }
        let mut sorted = self.map.clone();
        sorted.sort_by(f64::total_cmp);
        let distinct = sorted.windows(2).all(|w| w[1] > w[0]);
        if self.map.len() < 2
            || !distinct
            || self.map.iter().any(|u| !u.is_finite() || u.abs() > limit)
        {
            return bad(
                "map",
                format!("{:?}", self.map),
                "at least 2 distinct finite amplitude scales within ±control.amplitude_limit",
            );
        }
        if !(2..=1_000_000).contains(&self.cycles) {
            return bad("cycles", self.cycles.to_string(), "an integer 2 … 1000000");
        }
        if !(1..=self.cycles).contains(&self.average_cycles) {
            return bad(
                "average_cycles",
                self.average_cycles.to_string(),
                "an integer 1 … control.cycles",
            );
        }
        if !(self.delay.is_finite() && self.delay >= 0.0 && self.delay <= 1.0) {
            return bad("delay", self.delay.to_string(), "a delay 0 … 1 s");
        }
        if let Some(p) = self.position {
            if !p.is_finite() {
                return bad("position", p.to_string(), "a finite position, m");
            }
        }
        let positive = |key: &str, v: f64, unit: &str| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                bad(key, v.to_string(), &format!("a finite value > 0 {unit}"))
            }
        };
        positive("window", self.window, "m")?;
        if let Some(d) = self.dead_band {
            if !(d.is_finite() && d >= self.window) {
                return bad(
                    "dead_band",
                    d.to_string(),
                    "a finite band ≥ control.window, m",
                );
            }
        }
        if !(1..=1_000_000).contains(&self.hold_samples) {
            return bad(
                "hold_samples",
                self.hold_samples.to_string(),
                "an integer 1 … 1000000",
            );
        }
        if !(self.rate.is_finite() && self.rate >= 2.0 / period && self.rate <= 1e6) {
            return bad(
                "rate",
                self.rate.to_string(),
                &format!(
                    "a sample rate from 2 per drive period ({:.0} Hz) to 1e6 Hz",
                    2.0 / period
                ),
            );
        }
        if self
            .scan_gains
            .iter()
            .any(|g| !(g.is_finite() && (0.0..=2.0).contains(g)))
        {
            return bad(
                "scan_gains",
                format!("{:?}", self.scan_gains),
                "[kp, ki, kd], each 0 … 2 per sample",
            );
        }
        for (key, v, unit) in [
            ("scan_stroke", self.scan_stroke, "m"),
            ("scan_velocity", self.scan_velocity, "m/s"),
            ("scan_switch", self.scan_switch, "m"),
            ("velocity_limit", self.velocity_limit, "m/s"),
            ("acceleration_limit", self.acceleration_limit, "m/s²"),
            ("following_error", self.following_error, "m"),
            ("recentre", self.recentre, "m"),
        ] {
            if let Some(v) = v {
                positive(key, v, unit)?;
            }
        }
        if let (Some(w), Some(st)) = (self.scan_switch, self.scan_stroke) {
            if w > st {
                return bad(
                    "scan_switch",
                    w.to_string(),
                    "at most control.scan_stroke, m",
                );
            }
        }
        if let Some(f) = self.notch {
            if !(f.is_finite() && f >= 0.0 && f < 0.5 * self.rate) {
                return bad(
                    "notch",
                    f.to_string(),
                    &format!(
                        "0 (none) or a frequency below the control rate's Nyquist frequency {} Hz",
                        0.5 * self.rate
                    ),
                );
            }
        }
        if !(self.notch_pole > 0.0 && self.notch_pole < 1.0) {
            return bad(
                "notch_pole",
                self.notch_pole.to_string(),
                "a pole radius in (0, 1)",
            );
        }
        positive("slip_time", self.slip_time, "s")?;
        if !(self.duration.is_finite() && self.duration > 0.0 && self.duration <= 1e4 * period) {
            return bad(
                "duration",
                self.duration.to_string(),
                &format!(
                    "a run length > 0 and ≤ 1e4 drive periods ({:.3} s)",
                    1e4 * period
                ),
            );
        }
        Ok(())
    }
}
