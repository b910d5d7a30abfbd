//! Periodic sampled signals (DAC voltages, coupling displacements), their
//! CSV form and the actuators' input limits.
//!
//! A DAC plays sample `k` at `t = k h` (`h = T/N`); between samples the
//! signal is taken as linearly interpolated — the DAC followed by its
//! reconstruction filter. (A bare zero-order hold would add a half-sample
//! delay: 2.5 µs at 200 kHz.)

use serde::Serialize;
use std::fmt::Write as _;
use std::path::Path;

/// One period of a periodic signal, sampled uniformly from t = 0.
#[derive(Clone, Debug, PartialEq)]
pub struct SampledSignal {
    /// Period, s.
    pub period: f64,
    /// Values at `t = k T/N`, `k = 0 … N−1`.
    pub values: Vec<f64>,
}

impl SampledSignal {
    /// Sample `f` at `n` points over one period `period`.
    pub fn sample(period: f64, n: usize, f: impl Fn(f64) -> f64) -> Self {
        let h = period / n as f64;
        SampledSignal {
            period,
            values: (0..n).map(|k| f(k as f64 * h)).collect(),
        }
    }

    /// Sample spacing, s.
    pub fn spacing(&self) -> f64 {
        self.period / self.values.len() as f64
    }

    /// `t` folded into one period, `[0, T)`. (`floor`, not `rem_euclid`:
    /// libm's `fmod` was 10 % of a voltage-driven ROM run.)
    fn fold(&self, t: f64) -> f64 {
        let x = t - (t / self.period).floor() * self.period;
        if x >= self.period || x < 0.0 {
            0.0
        } else {
            x
        }
    }

    /// Value at any time `t` (periodic, linear between samples).
    pub fn at(&self, t: f64) -> f64 {
        let n = self.values.len();
        let x = self.fold(t) / self.spacing();
        let k = (x.floor() as usize).min(n - 1);
        let w = x - k as f64;
        self.values[k] * (1.0 - w) + self.values[(k + 1) % n] * w
    }

    /// Slope of the interpolated signal at `t` (that of the sample interval
    /// holding `t`), per second.
    pub fn slope(&self, t: f64) -> f64 {
        let n = self.values.len();
        let h = self.spacing();
        let k = ((self.fold(t) / h).floor() as usize).min(n - 1);
        (self.values[(k + 1) % n] - self.values[k]) / h
    }

    /// The next sample instant strictly after `t` (a kink of the
    /// interpolated signal), s.
    pub fn next_sample_after(&self, t: f64) -> f64 {
        let h = self.spacing();
        let k = (t / h).floor() + 1.0;
        let next = k * h;
        if next - t <= 1e-9 * h {
            next + h
        } else {
            next
        }
    }

    /// Smallest and largest sample.
    pub fn range(&self) -> (f64, f64) {
        self.values
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &v| {
                (lo.min(v), hi.max(v))
            })
    }
}

/// How one signal relates to the actuator's allowed input range.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct LimitReport {
    /// Signal number (1-based).
    pub signal: usize,
    /// Smallest and largest voltage before clipping, V.
    pub min: f64,
    /// Largest voltage before clipping, V.
    pub max: f64,
    /// Allowed range, V.
    pub range: [f64; 2],
    /// Samples outside the range.
    pub samples_outside: usize,
    /// Whether they were clipped to the range.
    pub clipped: bool,
}

impl LimitReport {
    /// One line for a terminal, or `None` if the signal is within range.
    pub fn warning(&self) -> Option<String> {
        (self.samples_outside > 0).then(|| {
            format!(
                "warning: voltage {} spans {:.2} … {:.2} V, outside the actuator range {} … {} V at {} samples{}",
                self.signal,
                self.min,
                self.max,
                self.range[0],
                self.range[1],
                self.samples_outside,
                if self.clipped { " (clipped)" } else { " (not clipped: set voltage.clip = true to clip)" }
            )
        })
    }
}

/// Check `signals` against `range` (V) and clip them if `clip`.
pub fn apply_limits(
    signals: &mut [SampledSignal],
    range: Option<[f64; 2]>,
    clip: bool,
) -> Vec<LimitReport> {
    let Some([lo, hi]) = range else {
        return Vec::new();
    };
    signals
        .iter_mut()
        .enumerate()
        .map(|(i, s)| {
            let (min, max) = s.range();
            let outside = s.values.iter().filter(|&&v| v < lo || v > hi).count();
            if clip {
                s.values.iter_mut().for_each(|v| *v = v.clamp(lo, hi));
            }
            LimitReport {
                signal: i + 1,
                min,
                max,
                range: [lo, hi],
                samples_outside: outside,
                clipped: clip && outside > 0,
            }
        })
        .collect()
}

/// Why a voltage CSV could not be used.
#[derive(Debug, thiserror::Error)]
pub enum SignalFileError {
    /// I/O.
    #[error("{path}: {source}")]
    Io {
        /// File.
        path: String,
        /// Cause.
        source: std::io::Error,
    },
    /// Content.
    #[error("{path}: {message}")]
    Content {
        /// File.
        path: String,
        /// What is wrong and what is allowed.
        message: String,
    },
}

/// Write `signals` (same period and length) as CSV: `time_s, v1_V, v2_V, …`,
/// one row per sample of one period.
pub fn write_voltage_csv(path: &Path, signals: &[SampledSignal]) -> std::io::Result<()> {
    let mut out = String::from("time_s");
    for i in 1..=signals.len() {
        let _ = write!(out, ",v{i}_V");
    }
    out.push('\n');
    let h = signals[0].spacing();
    for k in 0..signals[0].values.len() {
        let _ = write!(out, "{:e}", k as f64 * h);
        for s in signals {
            let _ = write!(out, ",{:e}", s.values[k]);
        }
        out.push('\n');
    }
    std::fs::write(path, out)
}

/// Read a voltage CSV written by [`write_voltage_csv`] (or by hand): a
/// header, then uniformly spaced times from 0 covering one period `period`
/// (the last row at `T − h`), `signals` voltage columns, all finite.
pub fn read_voltage_csv(
    path: &Path,
    period: f64,
    signals: usize,
) -> Result<Vec<SampledSignal>, SignalFileError> {
    let (text, bad) = read_text(path)?;
    let mut reader = csv::ReaderBuilder::new().from_reader(text.as_bytes());
    let columns = reader
        .headers()
        .map_err(|e| bad(format!("header: {e}")))?
        .len();
    if columns != signals + 1 {
        return Err(bad(format!(
            "{columns} columns; expected time_s and {signals} voltage column(s) (one per signal)"
        )));
    }
    let mut times = Vec::new();
    let mut values = vec![Vec::new(); signals];
    for (row, record) in reader.records().enumerate() {
        let line = row + 2;
        let record = record.map_err(|e| bad(format!("line {line}: {e}")))?;
        for (c, field) in record.iter().enumerate() {
            let x: f64 = field.trim().parse().map_err(|_| {
                bad(format!(
                    "line {line}, column {}: {field:?} is not a number",
                    c + 1
                ))
            })?;
            if !x.is_finite() {
                return Err(bad(format!(
                    "line {line}, column {}: {x} is not finite",
                    c + 1
                )));
            }
            if c == 0 {
                times.push(x);
            } else {
                values[c - 1].push(x);
            }
        }
    }
    check_time_column(&times, period).map_err(bad)?;
    Ok(values
        .into_iter()
        .map(|v| SampledSignal { period, values: v })
        .collect())
}

/// A data file's text and the constructor of its content errors.
pub fn read_text(
    path: &Path,
) -> Result<(String, impl Fn(String) -> SignalFileError), SignalFileError> {
    let name = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|source| SignalFileError::Io {
        path: name.clone(),
        source,
    })?;
    Ok((text, move |message| SignalFileError::Content {
        path: name.clone(),
        message,
    }))
}

fn check_time_column(times: &[f64], period: f64) -> Result<(), String> {
    if times.len() < 8 {
        return Err(format!(
            "{} rows; one drive period needs at least 8 samples",
            times.len()
        ));
    }
    let h = period / times.len() as f64;
    for (k, &t) in times.iter().enumerate() {
        if (t - k as f64 * h).abs() > 1e-6 * h {
            return Err(format!(
                "line {}: time_s = {t:e}, expected {:e}: rows must be uniformly spaced from 0 over one drive period T = {period:e} s (last row T − T/N)",
                k + 2,
                k as f64 * h
            ));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn interpolation_is_exact_for_linear_pieces_and_periodic() {
        let s = SampledSignal {
            period: 1.0,
            values: vec![0.0, 1.0, 0.0, -1.0],
        };
        assert_eq!(s.at(0.125), 0.5);
        assert_eq!(s.at(0.875), -0.5);
        assert_eq!(s.at(1.125), 0.5);
        assert_eq!(s.next_sample_after(0.25), 0.5);
    }

    #[test]
    fn csv_round_trip_and_bad_rows() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("v.csv");
        let a = SampledSignal::sample(0.002, 400, |t| (t * 3000.0).sin());
        let b = SampledSignal::sample(0.002, 400, |t| (t * 3000.0).cos());
        write_voltage_csv(&p, &[a.clone(), b.clone()]).unwrap();
        let back = read_voltage_csv(&p, 0.002, 2).unwrap();
        assert_eq!(back, vec![a, b]);
        let e = read_voltage_csv(&p, 0.001, 2).unwrap_err().to_string();
        assert!(e.contains("uniformly spaced") && e.contains("v.csv"), "{e}");
        let e = read_voltage_csv(&p, 0.002, 1).unwrap_err().to_string();
        assert!(e.contains("3 columns"), "{e}");
        std::fs::write(&p, "time_s,v1_V\n0,1\n1e-4,NaN\n").unwrap();
        let e = read_voltage_csv(&p, 0.002, 1).unwrap_err().to_string();
        assert!(e.contains("line 3, column 2"), "{e}");
    }

    #[test]
    fn limits_report_and_clip() {
        let mut s = vec![SampledSignal {
            period: 1.0,
            values: vec![-30.0, 0.0, 140.0, 10.0],
        }];
        let r = apply_limits(&mut s, Some([-20.0, 130.0]), true);
        assert_eq!(r[0].samples_outside, 2);
        assert_eq!((r[0].min, r[0].max), (-30.0, 140.0));
        assert_eq!(s[0].values, vec![-20.0, 0.0, 130.0, 10.0]);
        assert!(r[0].warning().unwrap().contains("clipped"));
    }
}
