//! Feedforward voltages that make the tips follow the desired waveform
//! (MODEL §3, §4), sampled at a DAC rate over one drive period:
//!
//! - [`Method::Dc`]: `V_DC = y_d/K_DC`, the static gain only;
//! - [`Method::Inverse`]: `V_piezo = (ÿ_d + 2ζω ẏ_d + ω² y_d)/K_V`;
//! - [`Method::InverseFriction`]: `V_piezo + V_friction`, `V_friction =
//!   −(K_a ÿ_b + K_f F)/K_V` from a steady-state load of a simulation;
//! - [`Method::Optimal`]: the optimal inverse with coupling of MODEL §4,
//!   `u = (R I + Gᴴ Q G)⁻¹ Gᴴ Q y_d` per frequency, computed by FFT
//!   (rustfft) over a window with pre- and post-actuation.
//!
//! The optimal weights are MODEL §4's: `Q = |K ω_c/(jw + ω_c)|²`, `K = 10⁵`,
//! `R = |(jw + ω_c)/ω_c|²`, `ω_c = 2π·3000 rad/s`, `Q = 0` above 3 kHz. They
//! were given for `G` in µm/V and `y` in µm, so the solve is done in those
//! units (in SI, `Gᴴ Q G ≈ 10⁻⁴` at the stacks' 0.1 µm/V and `R` would win).

use super::coupling::{conj_if_negative, fft, harmonic, ifft_real, ActuatorPlant};
use super::modal::simulate_prescribed;
use super::signal::SampledSignal;
use crate::waveform::Waveform;
use nalgebra::{DMatrix, DVector};
use rustfft::num_complex::Complex;
use serde::Serialize;
use std::f64::consts::PI;

/// A feedforward method.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Method {
    /// `V_DC`.
    Dc,
    /// `V_piezo`.
    Inverse,
    /// `V_piezo + V_friction`.
    #[serde(rename = "inverse+friction")]
    InverseFriction,
    /// Optimal inverse with coupling.
    Optimal,
    /// The optimal inverse prepared as in the lab (MODEL §7B): see
    /// [`LabPipeline`].
    Lab,
}

/// Settings of the optimal inverse.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct OptimalSettings {
    /// Tracking weight gain K (for µm and µm/V).
    pub q_gain: f64,
    /// Weight corner ω_c/2π and tracking cut-off, Hz.
    pub cutoff: f64,
    /// Periods of zero trajectory before the drive.
    pub pre_periods: usize,
    /// Periods of the desired trajectory in the window.
    pub periods: usize,
    /// Periods of zero trajectory after it.
    pub post_periods: usize,
    /// Design from the measured table (all four responses) rather than the
    /// modal model.
    pub from_data: bool,
    /// The lab's preparation ([`Method::Lab`]).
    pub lab: LabPipeline,
}

/// The chapter-4 preparation of the optimal inverse (MODEL §7B), step by
/// step: the desired trajectory (offset to run from 0 to `y_max` if
/// `offset`) placed in `pre + periods + post` periods of zero trajectory
/// (switched on and off abruptly, as the lab did); the sequence sampled on
/// `fft_points` points over the whole window, filtered by a zero-phase
/// Butterworth; the optimal inverse per FFT bin with the DC bin's plant
/// taken at `dc_from` Hz; periods `keep[0] … keep[1]` of the result kept
/// and resampled by nearest neighbour to the DAC rate, played in a loop.
/// The loop is `keep[1] − keep[0]` periods long and not exactly periodic in
/// one drive period (the FFT grid is not a whole number of points per
/// period).
#[derive(Clone, Debug, PartialEq, Serialize, serde::Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct LabPipeline {
    /// Zero periods before the drive (lab: 60).
    pub pre_periods: usize,
    /// Desired periods (lab: 90).
    pub periods: usize,
    /// Zero periods after (lab: 60).
    pub post_periods: usize,
    /// FFT length over the whole window (lab: 2¹⁴).
    pub fft_points: usize,
    /// Order of the zero-phase pre-filter (lab: 2).
    pub prefilter_order: usize,
    /// Its cut-off, Hz (lab: 8 kHz).
    pub prefilter_cutoff: f64,
    /// Periods of the result kept and looped, [first, end) (lab: 90–120).
    pub keep: [usize; 2],
    /// Frequency whose plant response stands in for DC, Hz (lab: 500).
    pub dc_from: f64,
    /// Desired trajectory from 0 to y_max (lab) instead of ±y_max/2.
    pub offset: bool,
}

impl Default for LabPipeline {
    fn default() -> Self {
        LabPipeline {
            pre_periods: 60,
            periods: 90,
            post_periods: 60,
            fft_points: 1 << 14,
            prefilter_order: 2,
            prefilter_cutoff: 8000.0,
            keep: [90, 120],
            dc_from: 500.0,
            offset: true,
        }
    }
}

impl Default for OptimalSettings {
    fn default() -> Self {
        OptimalSettings {
            q_gain: 1e5,
            cutoff: 3000.0,
            pre_periods: 20,
            periods: 11,
            post_periods: 20,
            from_data: false,
            lab: LabPipeline::default(),
        }
    }
}

/// The steady mechanical load on one tip over a period: body acceleration
/// (m/s²) and friction force on the tip (N), sampled like the inputs.
#[derive(Clone, Debug, PartialEq)]
pub struct SteadyLoad {
    /// Acceleration of the body carrying the actuator.
    pub body_accel: SampledSignal,
    /// Friction force on the tip.
    pub force: SampledSignal,
}

/// A computed feedforward.
#[derive(Clone, Debug, PartialEq)]
pub struct Feedforward {
    /// One voltage per actuator, over one period.
    pub signals: Vec<SampledSignal>,
    /// Optimal only: max |central window period − exact periodic solution|
    /// over max |periodic solution|: how far the pre/post-actuation window
    /// is from the periodic steady state.
    pub window_error: Option<f64>,
}

/// Compute `method`'s voltages for the desired tip motions `desired` (one
/// per actuator) at `samples` points per period. `loads` (one per actuator)
/// is required by [`Method::InverseFriction`].
pub fn feedforward(
    method: Method,
    plant: &ActuatorPlant,
    desired: &[Waveform],
    samples: usize,
    loads: Option<&[SteadyLoad]>,
    optimal: &OptimalSettings,
) -> Feedforward {
    let period = desired[0].period();
    let per_tip = |f: &dyn Fn(usize, f64) -> f64| -> Vec<SampledSignal> {
        (0..desired.len())
            .map(|i| SampledSignal::sample(period, samples, |t| f(i, t)))
            .collect()
    };
    let signals = match method {
        Method::Dc => per_tip(&|i, t| desired[i].position(t) / plant.tips[i].dc_gain()),
        Method::Inverse => per_tip(&|i, t| inverse(plant, desired, i, t)),
        Method::InverseFriction => per_tip(&|i, t| {
            let load = loads.map(|l| &l[i]);
            inverse(plant, desired, i, t)
                + load.map_or(0.0, |l| {
                    plant.tips[i].load_voltage(l.body_accel.at(t), l.force.at(t))
                })
        }),
        Method::Optimal => return optimal_inverse(plant, desired, samples, optimal),
        Method::Lab => return lab_inverse(plant, desired, samples, optimal),
    };
    Feedforward {
        signals,
        window_error: None,
    }
}

fn inverse(plant: &ActuatorPlant, desired: &[Waveform], i: usize, t: f64) -> f64 {
    let w = &desired[i];
    plant.tips[i].inverse_voltage(w.position(t), w.velocity(t), w.acceleration(t))
}

/// MODEL §4's weights at `w` rad/s: `(Q, R)`.
pub fn weights(w: f64, s: &OptimalSettings) -> (f64, f64) {
    let wc = 2.0 * PI * s.cutoff;
    let r = 1.0 + (w / wc).powi(2);
    let q = if w.abs() > wc {
        0.0
    } else {
        s.q_gain * s.q_gain / r
    };
    (q, r)
}

const MICRO: f64 = 1e6;

/// `u = (R I + Gᴴ Q G)⁻¹ Gᴴ Q y` for every bin of the spectra `y` (µm), V.
fn solve_spectra(
    plant: &ActuatorPlant,
    y: &[Vec<Complex<f64>>],
    period: f64,
    s: &OptimalSettings,
    dc_from: Option<f64>,
) -> Vec<Vec<Complex<f64>>> {
    let n = y[0].len();
    let m = plant.size();
    let mut u = vec![vec![Complex::new(0.0, 0.0); n]; m];
    for k in 0..n {
        let w = harmonic(k, n, period);
        let (q, r) = weights(w, s);
        if q == 0.0 {
            continue;
        }
        // The lab took the DC bin's plant from its 500 Hz value.
        let w_plant = match (k, dc_from) {
            (0, Some(f)) => 2.0 * PI * f,
            _ => w.abs(),
        };
        let g = plant
            .response(w_plant, s.from_data)
            .map(|c| conj_if_negative(c, w) * MICRO);
        let gh = g.adjoint();
        let a = DMatrix::<Complex<f64>>::identity(m, m) * Complex::new(r, 0.0)
            + &gh * &g * Complex::new(q, 0.0);
        let b = &gh * DVector::from_fn(m, |i, _| y[i][k]) * Complex::new(q, 0.0);
        let x = a.lu().solve(&b).unwrap_or_else(|| DVector::zeros(m));
        for i in 0..m {
            // A real input's DC bin is real.
            u[i][k] = if k == 0 {
                Complex::new(x[i].re, 0.0)
            } else {
                x[i]
            };
        }
    }
    u
}

/// Envelope of the desired motion in the window, `x` in periods from the
/// start of the drive, `span` periods long: 0 outside, 1 inside, with a C³
/// smoothstep over the first and last period. An abrupt start (the
/// waveform begins at +y_max/2) has a broadband spectrum that the 3 kHz
/// cut-off turns into slowly decaying ringing: it put 12 % of the input's
/// peak into the played period of the tripod legs (tracking 3e-4 of the
/// stroke instead of 2e-6).
fn envelope(x: f64, span: f64) -> f64 {
    let up = x.clamp(0.0, 1.0);
    let down = (span - x).clamp(0.0, 1.0);
    let smooth = |u: f64| u.powi(4) * (35.0 - 84.0 * u + 70.0 * u * u - 20.0 * u * u * u);
    smooth(up) * smooth(down)
}

/// The optimal inverse with pre/post-actuation: the desired motion is
/// placed in a window of zero trajectory (faded in and out over one period
/// each), inverted there, and the central period is played back
/// periodically.
fn optimal_inverse(
    plant: &ActuatorPlant,
    desired: &[Waveform],
    samples: usize,
    s: &OptimalSettings,
) -> Feedforward {
    let period = desired[0].period();
    let total = s.pre_periods + s.periods + s.post_periods;
    let h = period / samples as f64;
    let windowed: Vec<Vec<Complex<f64>>> = desired
        .iter()
        .map(|w| {
            let y: Vec<f64> = (0..total * samples)
                .map(|k| {
                    let x = k as f64 / samples as f64 - s.pre_periods as f64;
                    w.position(k as f64 * h) * MICRO * envelope(x, s.periods as f64)
                })
                .collect();
            fft(&y)
        })
        .collect();
    let u = solve_spectra(plant, &windowed, total as f64 * period, s, None);
    let centre = (s.pre_periods + s.periods / 2) * samples;
    let signals: Vec<SampledSignal> = u
        .into_iter()
        .map(|spec| {
            let x = ifft_real(spec);
            SampledSignal {
                period,
                values: x[centre..centre + samples].to_vec(),
            }
        })
        .collect();
    let periodic = periodic_optimal(plant, desired, samples, s);
    let scale = periodic
        .iter()
        .flat_map(|p| p.values.iter())
        .fold(0.0f64, |m, v| m.max(v.abs()));
    let diff = signals
        .iter()
        .zip(&periodic)
        .flat_map(|(a, b)| a.values.iter().zip(&b.values).map(|(x, y)| (x - y).abs()))
        .fold(0.0f64, f64::max);
    Feedforward {
        signals,
        window_error: Some(diff / scale.max(f64::MIN_POSITIVE)),
    }
}

/// The lab's optimal inverse ([`LabPipeline`]): one loop of
/// `keep[1] − keep[0]` periods at `samples` DAC samples per period.
fn lab_inverse(
    plant: &ActuatorPlant,
    desired: &[Waveform],
    samples: usize,
    s: &OptimalSettings,
) -> Feedforward {
    let lab = &s.lab;
    let period = desired[0].period();
    let total = (lab.pre_periods + lab.periods + lab.post_periods) as f64;
    let n = lab.fft_points;
    let h = total * period / n as f64;
    let filter = crate::instrument::Butterworth::low_pass(
        lab.prefilter_order,
        lab.prefilter_cutoff.min(0.45 / h),
        1.0 / h,
    );
    let windowed: Vec<Vec<Complex<f64>>> = desired
        .iter()
        .map(|w| {
            let offset = if lab.offset { 0.5 * w.amplitude() } else { 0.0 };
            let y: Vec<f64> = (0..n)
                .map(|k| {
                    let t = k as f64 * h;
                    let p = t / period - lab.pre_periods as f64;
                    if (0.0..lab.periods as f64).contains(&p) {
                        (w.position(t) + offset) * MICRO
                    } else {
                        0.0
                    }
                })
                .collect();
            fft(&filter.zero_phase(&y))
        })
        .collect();
    let u = solve_spectra(plant, &windowed, total * period, s, Some(lab.dc_from));
    let kept = lab.keep[1] - lab.keep[0];
    let dac = samples * kept;
    let signals = u
        .into_iter()
        .map(|spec| {
            let x = ifft_real(spec);
            let values = (0..dac)
                .map(|j| {
                    let t = lab.keep[0] as f64 * period + j as f64 * period / samples as f64;
                    x[((t / h).round() as usize).min(n - 1)]
                })
                .collect();
            SampledSignal {
                period: kept as f64 * period,
                values,
            }
        })
        .collect();
    Feedforward {
        signals,
        window_error: None,
    }
}

/// The exact periodic optimal input (one period's harmonics only).
pub fn periodic_optimal(
    plant: &ActuatorPlant,
    desired: &[Waveform],
    samples: usize,
    s: &OptimalSettings,
) -> Vec<SampledSignal> {
    let period = desired[0].period();
    let y: Vec<Vec<Complex<f64>>> = desired
        .iter()
        .map(|w| {
            let x = SampledSignal::sample(period, samples, |t| w.position(t) * MICRO);
            fft(&x.values)
        })
        .collect();
    solve_spectra(plant, &y, period, s, None)
        .into_iter()
        .map(|spec| SampledSignal {
            period,
            values: ifft_real(spec),
        })
        .collect()
}

/// Steady tracking of the tips: each modal tip driven by its voltage plus
/// the coupling's cross displacement, under a prescribed load (`loads`: the
/// body acceleration and friction force of a steady cycle, repeated every
/// period; `None` = unloaded, body at rest), run until the free response has
/// decayed to `e⁻¹²`. Returns, per tip, the largest `|y − y_d|` over the
/// last period as a fraction of the peak-to-peak amplitude.
pub fn tracking_error(
    plant: &ActuatorPlant,
    volts: &[SampledSignal],
    desired: &[Waveform],
    loads: Option<&[SteadyLoad]>,
) -> Vec<f64> {
    let cross = plant.cross_motion(volts);
    let period = desired[0].period();
    (0..plant.size())
        .map(|i| {
            let tip = plant.tips[i];
            let decay = 12.0 / (tip.zeta * tip.omega).max(1e-9);
            let cycles = (decay / period).ceil().clamp(2.0, 2000.0) as usize + 1;
            let per = 4000usize;
            let dt = period / per as f64;
            let v = &volts[i];
            let load = loads.map(|l| &l[i]);
            let accel = |t: f64| load.map_or(0.0, |l| l.body_accel.at(t));
            let force = |t: f64| load.map_or(0.0, |l| l.force.at(t));
            let states = simulate_prescribed(tip, |t| v.at(t), accel, force, 0.0, dt, cycles * per);
            let last = &states[(cycles - 1) * per..];
            let amp = desired[i].amplitude();
            last.iter()
                .enumerate()
                .map(|(k, s)| {
                    let t = ((cycles - 1) * per + k) as f64 * dt;
                    (s.y + cross[i][0].at(t) - desired[i].position(t)).abs()
                })
                .fold(0.0, f64::max)
                / amp
        })
        .collect()
}
