//! Position sensor, amplifier and ADC.
//!
//! The sensor turns the position relative to the record's reference into a
//! voltage, `V = gain · amplifier · (y − y_ref + start + noise)`; readings
//! outside its valid range saturate at the range's ends (an inductive
//! sensor gives no valid reading outside its calibrated range). The ADC
//! clips to its input range and rounds to the nearest of its `2^bits`
//! levels; the reading is converted back to metres with the nominal gains.

use super::InstrumentError;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

/// A displacement sensor with its amplifier.
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Sensor {
    /// Sensitivity, V/m (the lab's inductive sensors: 0.2012 V/µm = 2.012e5 V/m).
    pub gain: f64,
    /// Valid measuring range [lo, hi], m; readings saturate outside.
    /// Omitted = unlimited.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub range: Option<[f64; 2]>,
    /// Where in its range the sensor reads at the start of the record, m;
    /// omitted = the middle of the range (0 without a range).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub start: Option<f64>,
    /// RMS noise referred to the position, m (white, Gaussian from a seeded
    /// ChaCha8, one value per sample).
    #[serde(default)]
    pub noise: f64,
    /// Voltage gain of the amplifier between sensor and ADC (lab stacks: 10).
    #[serde(default = "one")]
    pub amplifier: f64,
}

fn one() -> f64 {
    1.0
}

/// An analog-to-digital converter.
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Adc {
    /// Resolution, bits (1 … 32).
    pub bits: u32,
    /// Input range [min, max], V (clipped outside).
    pub range: [f64; 2],
    /// Sample rate, Hz.
    pub rate: f64,
}

impl Sensor {
    /// Check the values.
    pub fn check(&self) -> Result<(), InstrumentError> {
        let bad = |key: &str, allowed: &str| {
            Err(InstrumentError {
                key: format!("instrument.sensor.{key}"),
                allowed: allowed.into(),
            })
        };
        if !(self.gain.is_finite() && self.gain > 0.0) {
            return bad("gain", "a finite sensitivity > 0 V/m");
        }
        if !(self.noise.is_finite() && self.noise >= 0.0) {
            return bad("noise", "a finite RMS noise ≥ 0 m");
        }
        if !(self.amplifier.is_finite() && self.amplifier > 0.0) {
            return bad("amplifier", "a finite gain > 0");
        }
        if let Some([lo, hi]) = self.range {
            if !(lo.is_finite() && hi.is_finite() && lo < hi) {
                return bad("range", "[lo, hi] in m with lo < hi");
            }
            if let Some(s) = self.start {
                if !(s.is_finite() && (lo..=hi).contains(&s)) {
                    return bad("start", "a position inside sensor.range, m");
                }
            }
        } else if self.start.is_some_and(|s| !s.is_finite()) {
            return bad("start", "a finite position, m");
        }
        Ok(())
    }

    fn start_position(&self) -> f64 {
        self.start
            .unwrap_or_else(|| self.range.map_or(0.0, |[lo, hi]| 0.5 * (lo + hi)))
    }
}

impl Adc {
    /// Check the values.
    pub fn check(&self) -> Result<(), InstrumentError> {
        let bad = |key: &str, allowed: &str| {
            Err(InstrumentError {
                key: format!("instrument.adc.{key}"),
                allowed: allowed.into(),
            })
        };
        if !(1..=32).contains(&self.bits) {
            return bad("bits", "an integer 1 … 32");
        }
        let [lo, hi] = self.range;
        if !(lo.is_finite() && hi.is_finite() && lo < hi) {
            return bad("range", "[min, max] in V with min < max");
        }
        if !(self.rate.is_finite() && self.rate > 0.0) {
            return bad("rate", "a finite sample rate > 0 Hz");
        }
        Ok(())
    }

    /// The quantisation step, V.
    pub fn step(&self) -> f64 {
        (self.range[1] - self.range[0]) / 2f64.powi(self.bits as i32)
    }

    /// Clip and quantise one voltage: the nearest level `min + k·step`,
    /// `k = 0 … 2^bits − 1`. Returns the level and whether it was clipped.
    pub fn quantise(&self, volts: f64) -> (f64, bool) {
        let step = self.step();
        let top = 2f64.powi(self.bits as i32) - 1.0;
        let k = ((volts - self.range[0]) / step).round();
        let clipped = !(0.0..=top).contains(&k);
        (self.range[0] + k.clamp(0.0, top) * step, clipped)
    }
}

/// Read positions `y` (m) through `sensor` and `adc`; `reference` is the
/// true position at the record start. Returns the readings converted back
/// to m (on the true position's axis) and a saturation flag per sample.
pub fn read(
    sensor: &Sensor,
    adc: &Adc,
    y: &[f64],
    reference: f64,
    seed: u64,
) -> (Vec<f64>, Vec<bool>) {
    let mut reader = Reader::new(sensor, adc, reference, seed);
    y.iter().map(|&yk| reader.read(yk)).unzip()
}

/// The chain of [`read`] one sample at a time (a controller's sensor):
/// the same readings, in the same order, from the same seed.
#[derive(Clone, Debug)]
pub struct Reader {
    sensor: Sensor,
    adc: Adc,
    reference: f64,
    rng: ChaCha8Rng,
    noise: Normal<f64>,
}

impl Reader {
    /// A reader of `sensor` and `adc` whose record starts at the true
    /// position `reference`, m, its noise seeded with `seed`.
    pub fn new(sensor: &Sensor, adc: &Adc, reference: f64, seed: u64) -> Self {
        Reader {
            sensor: sensor.clone(),
            adc: adc.clone(),
            reference,
            rng: ChaCha8Rng::seed_from_u64(seed),
            noise: Normal::new(0.0, sensor.noise.max(0.0)).expect("checked: finite noise ≥ 0"),
        }
    }

    /// Read the true position `y`, m: the reading on the true position's
    /// axis, m, and whether the sensor saturated or the ADC clipped.
    pub fn read(&mut self, y: f64) -> (f64, bool) {
        let sensor = &self.sensor;
        let start = sensor.start_position();
        let volts_per_m = sensor.gain * sensor.amplifier;
        let mut x = y - self.reference + start;
        if sensor.noise > 0.0 {
            x += self.noise.sample(&mut self.rng);
        }
        let mut saturated = false;
        if let Some([lo, hi]) = sensor.range {
            saturated = x < lo || x > hi;
            x = x.clamp(lo, hi);
        }
        let (v, clipped) = self.adc.quantise(x * volts_per_m);
        (
            v / volts_per_m - start + self.reference,
            saturated || clipped,
        )
    }
}
