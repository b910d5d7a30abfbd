//! The virtual instruments on known signals: the ADC's quantisation step,
//! Butterworth responses against the analytic magnitude, the lab's velocity
//! estimator on a sine against its exact response, video readings, and
//! determinism of the noise for a seed.

use piezostep::instrument::estimator::{difference_velocity, low_pass_velocity};
use piezostep::instrument::sensor::{Adc, Sensor};
use piezostep::instrument::video::Video;
use piezostep::instrument::{Butterworth, Instrument, VelocitySpec};
use std::f64::consts::PI;

fn lab_adc() -> Adc {
    Adc {
        bits: 16,
        range: [-10.0, 10.0],
        rate: 50e3,
    }
}

#[test]
fn adc_rounds_to_its_step_and_clips_outside_its_range() {
    let adc = lab_adc();
    let step = 20.0 / 65536.0;
    assert_eq!(adc.step(), step);
    // Any voltage in range is read within half a step; levels are exact.
    for k in 0..2000 {
        let v = -9.99 + 19.98 * k as f64 / 1999.0 + 1e-7 * k as f64;
        let (q, clipped) = adc.quantise(v);
        assert!(!clipped);
        assert!((q - v).abs() <= 0.5 * step * (1.0 + 1e-12), "{v} -> {q}");
        let levels = (q + 10.0) / step;
        assert!((levels - levels.round()).abs() < 1e-6);
    }
    assert_eq!(adc.quantise(12.0), (10.0 - step, true));
    assert_eq!(adc.quantise(-11.0), (-10.0, true));
}

#[test]
fn butterworth_matches_the_analytic_magnitude_of_every_order() {
    for order in 1..=7 {
        let b = Butterworth::low_pass(order, 5e3, 50e3);
        // −3 dB exactly at the cut-off (pre-warped bilinear design).
        assert!(
            (b.magnitude(5e3) - 0.5f64.sqrt()).abs() < 1e-12,
            "order {order}"
        );
        for k in 1..100 {
            let f = 24.9e3 * k as f64 / 100.0;
            let (m, a) = (b.magnitude(f), b.analytic_magnitude(f));
            assert!(
                (m - a).abs() < 1e-10 * a.max(1e-6),
                "order {order}, {f} Hz: {m} vs {a}"
            );
        }
    }
}

/// Amplitude and phase of the best-fitting sine at `w` rad/s to `x` on `t`.
fn sine_fit(t: &[f64], x: &[f64], w: f64) -> (f64, f64) {
    let (mut c, mut s) = (0.0, 0.0);
    for (tk, xk) in t.iter().zip(x) {
        c += xk * (w * tk).cos();
        s += xk * (w * tk).sin();
    }
    let n = t.len() as f64 / 2.0;
    // x ≈ a cos(wt + φ) = a cos φ cos wt − a sin φ sin wt
    ((c * c + s * s).sqrt() / n, (-s).atan2(c))
}

#[test]
fn filtering_a_sine_gives_the_designed_gain_causally_and_squared_with_zero_phase() {
    let rate = 50e3;
    let b = Butterworth::low_pass(2, 5e3, rate);
    let f = 3e3;
    let w = 2.0 * PI * f;
    // Whole number of periods (3 kHz at 50 kHz: 50 samples = 3 periods).
    let n = 50 * 200;
    let t: Vec<f64> = (0..n).map(|k| k as f64 / rate).collect();
    let x: Vec<f64> = t.iter().map(|&tk| (w * tk).cos()).collect();
    let causal = b.causal(&x);
    let zero = b.zero_phase(&x);
    // Leave the start (and for zero phase the end) transients out.
    let mid = 50 * 50..50 * 150;
    let (a, _) = sine_fit(&t[mid.clone()], &causal[mid.clone()], w);
    assert!((a - b.magnitude(f)).abs() < 1e-6, "causal gain {a}");
    let (a2, phase) = sine_fit(&t[mid.clone()], &zero[mid], w);
    assert!(
        (a2 - b.magnitude(f).powi(2)).abs() < 1e-6,
        "zero-phase gain {a2}"
    );
    assert!(phase.abs() < 1e-6, "zero-phase filter phase {phase}");
}

#[test]
fn the_lab_velocity_estimator_on_a_sine_has_its_exact_gain_and_lag() {
    // MODEL §7B: ω_c = 2π·100 kHz on 50 kHz samples. For a sampled sine
    // A e^{iωt} the estimator (exact for a linearly interpolated input, so
    // v = L² u̇ with L = ω_c/(s + ω_c) and u̇ the staircase of differences)
    // reads v_k = R · iωA e^{iωt_k} with
    // R = (1 − e^{−iωh})/(iωh) · Σ_j w_j e^{−iωjh}, w_j the weight of the
    // j-th sample interval in L²'s impulse response ω_c² τ e^{−ω_c τ}.
    let (h, wc) = (1.0 / 50e3, 2.0 * PI * 100e3);
    let w = 2.0 * PI * 500.0;
    let cum = |x: f64| 1.0 - (1.0 + wc * x) * (-wc * x).exp();
    let mut sum = rustfft::num_complex::Complex::new(0.0, 0.0);
    for j in 0..200 {
        let wj = cum((j + 1) as f64 * h) - cum(j as f64 * h);
        sum += rustfft::num_complex::Complex::from_polar(wj, -w * j as f64 * h);
    }
    let i = rustfft::num_complex::Complex::new(0.0, 1.0);
    let r = (1.0 - (-i * w * h).exp()) / (i * w * h) * sum;
    let n = 2000;
    let y: Vec<f64> = (0..n).map(|k| (w * k as f64 * h).sin()).collect();
    let v = low_pass_velocity(&y, h, 100e3);
    for (k, vk) in v.iter().enumerate().skip(10) {
        // sin(ωt) = Re(−i e^{iωt}): v_k = Re(R · iω · (−i) e^{iωt_k}).
        let exact = (r * w * rustfft::num_complex::Complex::from_polar(1.0, w * k as f64 * h)).re;
        assert!((vk - exact).abs() < 1e-9 * w, "sample {k}: {vk} vs {exact}");
    }
    // What that means: unit gain to 2e-4, and a lag of half a sample. The
    // stages settle within one sample (e^{−ω_c h} = 3.5e-6), so their own
    // lag 2/ω_c does not show at the sample instants: the estimator reads
    // the last interval's difference quotient, centred h/2 back.
    assert!((r.norm() - 1.0).abs() < 2e-4, "gain {}", r.norm());
    let lag = -r.arg() / w;
    assert!(
        (lag - h / 2.0).abs() < 0.01 * h / 2.0,
        "lag {lag} vs {}",
        h / 2.0
    );
}

#[test]
fn differences_are_exact_on_a_ramp() {
    let h = 1e-3;
    let y: Vec<f64> = (0..50).map(|k| 0.2 + 3.0 * k as f64 * h).collect();
    for central in [false, true] {
        for v in difference_velocity(&y, h, central) {
            assert!((v - 3.0).abs() < 1e-9);
        }
    }
}

fn stage_chain(noise: f64, seed: u64) -> Instrument {
    Instrument {
        seed,
        record_periods: 30,
        warmup_periods: 2,
        sensor: Some(Sensor {
            gain: 2.012e5,
            range: Some([0.0, 50e-6]),
            start: None,
            noise,
            amplifier: 1.0,
        }),
        adc: Some(lab_adc()),
        filters: Vec::new(),
        velocity: Some(VelocitySpec::Lowpass { cutoff: 100e3 }),
        video: None,
    }
}

#[test]
fn measured_outputs_are_deterministic_for_a_seed() {
    let period = 1.0 / 500.0;
    let motion = |t: f64| 3e-4 * t + 1e-7 * (2.0 * PI * 500.0 * t).sin();
    let a = stage_chain(2e-9, 7).measure(&motion, 0.0, period);
    let b = stage_chain(2e-9, 7).measure(&motion, 0.0, period);
    assert_eq!(a, b);
    let c = stage_chain(2e-9, 8).measure(&motion, 0.0, period);
    assert_ne!(a.1.y, c.1.y);
    // Noise of 2 nm RMS: the measured position scatters by that around the
    // truth (ADC step 1.5 nm adds 0.44 nm RMS): 2.05 nm within 10 %.
    let rms =
        (a.1.y
            .iter()
            .zip(&a.1.true_y)
            .map(|(m, t)| (m - t).powi(2))
            .sum::<f64>()
            / a.1.y.len() as f64)
            .sqrt();
    let expected = (4e-18f64 + (20.0 / 65536.0 / 2.012e5f64).powi(2) / 12.0).sqrt();
    assert!(
        (rms - expected).abs() < 0.1 * expected,
        "rms {rms} vs {expected}"
    );
}

#[test]
fn the_sensor_saturates_outside_its_range() {
    let period = 1.0 / 500.0;
    // 0.5 mm/s for 64 ms from the middle of the 50 µm range: 32 µm, past
    // the top at 25 µm + 25 µm.
    let motion = |t: f64| 0.5e-3 * t;
    let (m, s) = stage_chain(0.0, 1).measure(&motion, 0.0, period);
    assert!(m.saturated > 0);
    let top = s.y.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
    let start = s.true_y[0];
    // The sensor's top (50 µm) reads 10.06 V, past the ADC's +10 V: the
    // chain stops at the ADC's last level, 49.70 µm, not at 50 µm.
    let adc_top: f64 = (10.0 - 20.0 / 65536.0) / 2.012e5;
    let expected = start + adc_top.min(50e-6) - 25e-6;
    assert!(
        (top - expected).abs() < 2e-9,
        "reading stops at {top}, expected {expected}"
    );
}

#[test]
fn video_reads_to_its_resolution_and_averages_over_the_distance() {
    let video = Video {
        frame_rate: 60.0,
        resolution: 1e-3,
        distance: 0.05,
        max_time: 10.0,
    };
    let v = 0.0237;
    let (m, s) = video.measure(&|t| 0.1004 + v * t, 0.0, 1);
    for (r, t) in s.y.iter().zip(&s.true_y) {
        assert!((r - t).abs() <= 0.5e-3 + 1e-12);
    }
    // The first frame past 50 mm: the reading error is ≤ 1 mm over ≥ 50 mm.
    assert!((m.mean_velocity - v).abs() <= 1e-3 / m.record_time + 1e-12);
    assert!(m.record_time >= 0.05 / v - 2.0 / 60.0);
}
