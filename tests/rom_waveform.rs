//! The drive waveform (MODEL §2): C³ continuity, amplitude, periodicity,
//! direction, phase.

use piezostep::waveform::Waveform;

/// Skews and frequencies spanning the shipped scenes and the MODEL example.
const CASES: [(f64, f64, f64); 4] = [
    (100.0, 0.35, 200e-6),
    (500.0, 0.52, 3e-6),
    (750.0, 0.65, 3e-6),
    (10.0, 0.27, 1e-3),
];

/// Value of derivative `order` just left and right of `t`, evaluated on
/// the two polynomial pieces themselves (no finite differences).
fn one_sided(w: &Waveform, t: f64, order: usize) -> (f64, f64) {
    let right = w.piece(t);
    let left = w.piece(t - 1e-9 * w.period());
    let d = |p: piezostep::poly::Poly| (0..order).fold(p, |p, _| p.derivative());
    (
        d(left.position).eval(t - left.start),
        d(right.position).eval(t - right.start),
    )
}

#[test]
fn c3_continuous_at_both_joins() {
    for (f, s, a) in CASES {
        let w = Waveform::poly5(f, s, a).unwrap();
        let t_n = w.rise_time();
        let period = w.period();
        for join in [t_n, period] {
            for order in 0..=3 {
                // Scale of derivative `order`: A (2π f)^order. Rounding in a
                // degree-5 polynomial evaluated on [0, T] is ~1e-14 of it;
                // 1e-9 leaves room while catching any wrong coefficient.
                let scale = a * (2.0 * std::f64::consts::PI * f).powi(order as i32);
                let (l, r) = one_sided(&w, join, order);
                assert!(
                    (l - r).abs() <= 1e-9 * scale,
                    "f={f} s={s} order {order} at {join}: {l} vs {r}"
                );
            }
        }
    }
}

#[test]
fn amplitude_extremes_and_zero_velocity_at_joins_are_exact() {
    for (f, s, a) in CASES {
        let w = Waveform::poly5(f, s, a).unwrap();
        let rel = 1e-12;
        assert!((w.position(0.0) + a / 2.0).abs() <= rel * a);
        assert!((w.position(w.rise_time()) - a / 2.0).abs() <= rel * a);
        let (lo, hi) = w.range_of_derivative(0);
        assert!(
            (hi - lo - a).abs() <= rel * a,
            "peak-to-peak {} vs {a}",
            hi - lo
        );
        let v_scale = a * f;
        assert!(w.velocity(0.0).abs() <= rel * v_scale);
        assert!(w.velocity(w.rise_time()).abs() <= rel * v_scale);
        // Monotone strokes: rising on [0, t_n], falling on [t_n, T].
        for k in 1..100 {
            let t = w.rise_time() * k as f64 / 100.0;
            assert!(w.velocity(t) > 0.0);
            let t = w.rise_time() + (w.period() - w.rise_time()) * k as f64 / 100.0;
            assert!(w.velocity(t) < 0.0);
        }
    }
}

#[test]
fn periodic_linear_in_amplitude_reversible_and_phase_shifted() {
    let w = Waveform::poly5(100.0, 0.35, 200e-6).unwrap();
    let w2 = Waveform::poly5(100.0, 0.35, 400e-6).unwrap();
    let rev = w.reversed();
    let shifted = w.with_phase(0.3);
    let period = w.period();
    for k in 0..200 {
        let t = 0.0123 + period * k as f64 / 37.0;
        for order in 0..=3 {
            let x = w.derivative_at(t, order);
            let scale = 200e-6 * (2.0 * std::f64::consts::PI * 100.0f64).powi(order as i32);
            assert!((w.derivative_at(t + 3.0 * period, order) - x).abs() <= 1e-9 * scale);
            assert!((w2.derivative_at(t, order) - 2.0 * x).abs() <= 1e-9 * scale);
            assert!((rev.derivative_at(t, order) + x).abs() <= 1e-12 * scale);
            assert!(
                (shifted.derivative_at(t, order) - w.derivative_at(t + 0.3 * period, order)).abs()
                    <= 1e-9 * scale
            );
        }
    }
}

#[test]
fn mean_tip_velocity_over_strokes_matches_the_stroke_times() {
    // The rising stroke covers A in t_n, the falling one −A in t_p: the
    // exact integrals of the velocity polynomial.
    let w = Waveform::poly5(100.0, 0.35, 200e-6).unwrap();
    let rise = w.position(w.rise_time()) - w.position(0.0);
    let fall = w.position(w.period() - 1e-15) - w.position(w.rise_time());
    assert!((rise - 200e-6).abs() < 1e-15 && (fall + 200e-6).abs() < 1e-15);
}

#[test]
fn rejects_bad_parameters_with_their_names() {
    let cases = [
        (0.0, 0.5, 1e-6, "frequency"),
        (100.0, 1.0, 1e-6, "skew"),
        (100.0, 0.1, 1e-6, "skew"),
        (100.0, 0.25, 1e-6, "skew"),
        (100.0, 0.75, 1e-6, "skew"),
        (100.0, 0.5, f64::NAN, "amplitude"),
    ];
    for (f, s, a, name) in cases {
        let err = Waveform::poly5(f, s, a).unwrap_err().to_string();
        assert!(err.starts_with(name), "{err}");
    }
}

#[test]
fn accepted_skews_give_monotone_strokes() {
    // Dense check, independent of the root finder used by the constructor.
    for k in 27..=73 {
        let s = k as f64 / 100.0;
        let w = Waveform::poly5(1.0, s, 1.0).unwrap();
        for j in 1..2000 {
            let t = j as f64 / 2000.0;
            if (t - s).abs() > 1e-3 {
                let expect = if t < s { 1.0 } else { -1.0 };
                assert_eq!(w.velocity(t).signum(), expect, "skew {s} t {t}");
            }
        }
    }
}
