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
    /// Check every value.
    pub fn check(&self) -> Result<(), ControlError> {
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
            || self
                .map
                .iter()
                .any(|u| !u.is_finite() || u.abs() > limit)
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
        Ok(())
    }
}
