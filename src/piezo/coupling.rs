//! The actuators as a linear multi-input plant: each one's modal tip on the
//! diagonal, mechanical coupling through the structure off it (MODEL §1B:
//! "G₁₂, G₂₁ grow with frequency").
//!
//! The coupling comes from parameters or from a measured frequency-response
//! table. Parametric: `G_ij(jw) = κ_ij (w/ω_j)² G_jj(jw)` — actuator j's
//! reaction force, proportional to its tip acceleration, shakes the common
//! base under actuator i; it vanishes at DC and grows as w². Measured: a CSV
//! of `frequency_hz, g11_re, g11_im, g12_re, g12_im, g21_re, g21_im, g22_re,
//! g22_im` in m/V, interpolated linearly in frequency.
//!
//! In a simulation the coupling enters as the *steady* periodic displacement
//! `c_i = Σ_{j≠i} G_ij V_j` each actuator's periodic input produces at the
//! other tips (computed by FFT), added to the simulated modal tip. This
//! neglects the coupling path's transient and the friction load of one
//! actuator reaching the other through the structure — both second order for
//! coupling of a few per cent.

use super::modal::TipModel;
use super::signal::{SampledSignal, SignalFileError};
use nalgebra::DMatrix;
use rustfft::num_complex::Complex;
use rustfft::FftPlanner;
use std::f64::consts::PI;
use std::path::Path;

/// A measured 2×2 frequency response.
#[derive(Clone, Debug, PartialEq)]
pub struct FrfTable {
    /// Frequencies, Hz (strictly increasing).
    pub frequency: Vec<f64>,
    /// `g[k][i][j]`: response of tip i to voltage j at `frequency[k]`, m/V.
    pub g: Vec<[[Complex<f64>; 2]; 2]>,
}

impl FrfTable {
    /// `G_ij` at `f` Hz: linear between rows, the first row below the table,
    /// zero above it (nothing was measured there).
    pub fn at(&self, f: f64, i: usize, j: usize) -> Complex<f64> {
        let fr = &self.frequency;
        if f <= fr[0] {
            return self.g[0][i][j];
        }
        if f > fr[fr.len() - 1] {
            return Complex::new(0.0, 0.0);
        }
        let k = fr.partition_point(|&x| x < f).max(1);
        let w = (f - fr[k - 1]) / (fr[k] - fr[k - 1]);
        self.g[k - 1][i][j] * (1.0 - w) + self.g[k][i][j] * w
    }

    /// Read the CSV described in the module docs.
    pub fn read(path: &Path) -> Result<Self, SignalFileError> {
        let (text, bad) = super::signal::read_text(path)?;
        let mut reader = csv::Reader::from_reader(text.as_bytes());
        let mut table = FrfTable {
            frequency: Vec::new(),
            g: Vec::new(),
        };
        for (row, record) in reader.records().enumerate() {
            let line = row + 2;
            let record = record.map_err(|e| bad(format!("line {line}: {e}")))?;
            let x: Vec<f64> = record
                .iter()
                .map(|s| s.trim().parse::<f64>().ok().filter(|v| v.is_finite()))
                .collect::<Option<_>>()
                .ok_or_else(|| bad(format!("line {line}: every field must be a finite number")))?;
            if x.len() != 9 {
                return Err(bad(format!(
                    "line {line}: {} fields; expected frequency_hz and re/im of g11, g12, g21, g22 (9)",
                    x.len()
                )));
            }
            if table.frequency.last().is_some_and(|&f| x[0] <= f) || x[0] < 0.0 {
                return Err(bad(format!(
                    "line {line}: frequency_hz = {} must be ≥ 0 and increase row by row",
                    x[0]
                )));
            }
            let c = |k: usize| Complex::new(x[k], x[k + 1]);
            table.frequency.push(x[0]);
            table.g.push([[c(1), c(3)], [c(5), c(7)]]);
        }
        if table.frequency.len() < 2 {
            return Err(bad("fewer than 2 rows of frequency response".into()));
        }
        Ok(table)
    }

    /// Write a table in the same format.
    pub fn write(&self, path: &Path) -> std::io::Result<()> {
        let mut out =
            String::from("frequency_hz,g11_re,g11_im,g12_re,g12_im,g21_re,g21_im,g22_re,g22_im\n");
        for (f, g) in self.frequency.iter().zip(&self.g) {
            out.push_str(&format!("{f:e}"));
            for c in [g[0][0], g[0][1], g[1][0], g[1][1]] {
                out.push_str(&format!(",{:e},{:e}", c.re, c.im));
            }
            out.push('\n');
        }
        std::fs::write(path, out)
    }
}

/// Where the cross terms come from.
#[derive(Clone, Debug, PartialEq)]
pub enum Coupling {
    /// No coupling.
    None,
    /// `G_ij = κ_ij (w/ω_j)² G_jj`, with `[κ₁₂, κ₂₁]`.
    Inertial([f64; 2]),
    /// Measured table (off-diagonal terms for the plant; all four for an
    /// inverse designed from data).
    Measured(FrfTable),
}

/// The actuators as one linear plant.
#[derive(Clone, Debug, PartialEq)]
pub struct ActuatorPlant {
    /// Each actuator's modal tip (one per signal).
    pub tips: Vec<TipModel>,
    /// Cross coupling (two actuators only).
    pub coupling: Coupling,
}

impl ActuatorPlant {
    /// Number of actuators (signals).
    pub fn size(&self) -> usize {
        self.tips.len()
    }

    /// Off-diagonal response `G_ij` at `w` rad/s, m/V.
    pub fn cross(&self, w: f64, i: usize, j: usize) -> Complex<f64> {
        match &self.coupling {
            Coupling::None => Complex::new(0.0, 0.0),
            Coupling::Inertial(kappa) => {
                let k = if i == 0 { kappa[0] } else { kappa[1] };
                let r = w / self.tips[j].omega;
                self.tips[j].frequency_response(w) * (k * r * r)
            }
            Coupling::Measured(t) => t.at(w / (2.0 * PI), i, j),
        }
    }

    /// The full response matrix at `w` rad/s, m/V. With `from_data` and a
    /// measured table, the diagonal is measured too (an inverse designed
    /// from data); otherwise it is the modal model.
    pub fn response(&self, w: f64, from_data: bool) -> DMatrix<Complex<f64>> {
        let n = self.size();
        DMatrix::from_fn(n, n, |i, j| match (&self.coupling, from_data, i == j) {
            (Coupling::Measured(t), true, true) => t.at(w / (2.0 * PI), i, i),
            (_, _, true) => self.tips[i].frequency_response(w),
            _ => self.cross(w, i, j),
        })
    }

    /// Steady displacement and velocity that the other actuators' periodic
    /// inputs `volts` (one per actuator, same sampling) produce at each tip
    /// through the coupling, sampled like the inputs.
    pub fn cross_motion(&self, volts: &[SampledSignal]) -> Vec<[SampledSignal; 2]> {
        let n = volts[0].values.len();
        let period = volts[0].period;
        let spectra: Vec<Vec<Complex<f64>>> = volts.iter().map(|v| fft(&v.values)).collect();
        (0..self.size())
            .map(|i| {
                let mut pos = vec![Complex::new(0.0, 0.0); n];
                let mut vel = pos.clone();
                for k in 0..n {
                    let w = harmonic(k, n, period);
                    let mut c = Complex::new(0.0, 0.0);
                    for (j, spec) in spectra.iter().enumerate().filter(|(j, _)| *j != i) {
                        c += conj_if_negative(self.cross(w.abs(), i, j), w) * spec[k];
                    }
                    pos[k] = c;
                    vel[k] = if 2 * k == n {
                        Complex::new(0.0, 0.0)
                    } else {
                        c * Complex::new(0.0, w)
                    };
                }
                [pos, vel].map(|s| SampledSignal {
                    period,
                    values: ifft_real(s),
                })
            })
            .collect()
    }
}

/// Angular frequency of FFT bin `k` of `n` over `period`, with the upper
/// half as negative frequencies, rad/s.
pub fn harmonic(k: usize, n: usize, period: f64) -> f64 {
    let signed = if 2 * k > n {
        k as f64 - n as f64
    } else {
        k as f64
    };
    2.0 * PI * signed / period
}

/// A real system's response at negative frequency is the conjugate.
pub fn conj_if_negative(g: Complex<f64>, w: f64) -> Complex<f64> {
    if w < 0.0 {
        g.conj()
    } else {
        g
    }
}

/// Forward FFT of a real sequence.
pub fn fft(x: &[f64]) -> Vec<Complex<f64>> {
    let mut buf: Vec<Complex<f64>> = x.iter().map(|&v| Complex::new(v, 0.0)).collect();
    FftPlanner::new()
        .plan_fft_forward(buf.len())
        .process(&mut buf);
    buf
}

/// Inverse FFT (normalised) of a Hermitian spectrum; the real part.
pub fn ifft_real(mut spec: Vec<Complex<f64>>) -> Vec<f64> {
    let n = spec.len();
    FftPlanner::new().plan_fft_inverse(n).process(&mut spec);
    spec.iter().map(|c| c.re / n as f64).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn stack(f: f64) -> TipModel {
        let omega = 2.0 * PI * f;
        TipModel {
            omega,
            zeta: 0.0159,
            accel_gain: 0.0,
            force_gain: 1e3,
            voltage_gain: 0.1153e-6 * omega * omega,
        }
    }

    #[test]
    fn cross_motion_of_a_sine_is_the_response_times_the_sine() {
        // One harmonic at 3 kHz: the cross displacement must be |G₁₂| V₀
        // with G₁₂'s phase, to FFT rounding.
        let plant = ActuatorPlant {
            tips: vec![stack(4147.0), stack(6150.0)],
            coupling: Coupling::Inertial([0.05, 0.08]),
        };
        let period = 1.0 / 500.0;
        let w = 2.0 * PI * 3000.0;
        let zero = SampledSignal::sample(period, 400, |_| 0.0);
        let v2 = SampledSignal::sample(period, 400, |t| (w * t).cos());
        let c = plant.cross_motion(&[zero, v2]);
        let g = plant.cross(w, 0, 1);
        for k in [0usize, 37, 211] {
            let t = k as f64 * period / 400.0;
            let expected = (g * Complex::new(0.0, w * t).exp()).re;
            assert!((c[0][0].values[k] - expected).abs() < 1e-12 * g.norm());
            let dv = (g * Complex::new(0.0, w) * Complex::new(0.0, w * t).exp()).re;
            assert!((c[0][1].values[k] - dv).abs() < 1e-12 * g.norm() * w);
        }
        assert!(c[1][0].values.iter().all(|v| v.abs() < 1e-20));
    }
}
