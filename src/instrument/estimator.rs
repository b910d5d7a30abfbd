//! Velocity from sampled positions.
//!
//! - [`low_pass_velocity`]: the lab's estimator of MODEL §7B, two
//!   first-order low-pass stages `ẏ₂ = ω_c(y₁ − y₂)`, `ẏ₃ = ω_c(y₂ − y₃)`
//!   simulated on the samples, `v = ω_c (y₂ − y₃)`;
//! - [`difference_velocity`]: backward or central finite differences.
//!
//! "Simulated on the samples" needs an assumption about the input between
//! samples. With ω_c = 2π·100 kHz on 50 kHz samples, `ω_c h = 12.6`:
//! explicit Euler diverges, and a zero-order hold makes `v ≈ ω_c h ×` the
//! difference velocity — a 12.6× gain the lab's 1.3 mm/s plainly does not
//! have. The estimator here is exact for a *linearly interpolated* input
//! (first-order hold): unit gain at low frequency, the two stages' lag
//! `2/ω_c` plus the half-sample lag of the interpolated slope.

/// Velocity by the two-stage low-pass estimator with corner `cutoff_hz`
/// on positions `y` sampled every `h` s, exact for linear interpolation
/// between samples. Starts in its steady state for the first slope.
pub fn low_pass_velocity(y: &[f64], h: f64, cutoff_hz: f64) -> Vec<f64> {
    let n = y.len();
    if n < 2 {
        return vec![0.0; n];
    }
    let w = 2.0 * std::f64::consts::PI * cutoff_hz;
    let p = (-w * h).exp();
    let s0 = (y[1] - y[0]) / h;
    let (mut y2, mut y3) = (y[0] - s0 / w, y[0] - 2.0 * s0 / w);
    let mut v = Vec::with_capacity(n);
    v.push(w * (y2 - y3));
    for k in 0..n - 1 {
        // Over [t_k, t_k+1] the input is u = y_k + s τ; the stages follow
        // the particular solution (u − s/ω, u − 2s/ω) plus a decaying
        // homogeneous part (e₂ e^{−ωτ}, (e₃ + ωτ e₂) e^{−ωτ}).
        let s = (y[k + 1] - y[k]) / h;
        let e2 = y2 - (y[k] - s / w);
        let e3 = y3 - (y[k] - 2.0 * s / w);
        y2 = y[k + 1] - s / w + e2 * p;
        y3 = y[k + 1] - 2.0 * s / w + (e3 + w * h * e2) * p;
        v.push(w * (y2 - y3));
    }
    v
}

/// Finite-difference velocity: backward `(y_k − y_{k−1})/h` (what a
/// real-time estimator can do) or central `(y_{k+1} − y_{k−1})/2h`; the
/// ends use the one-sided difference.
pub fn difference_velocity(y: &[f64], h: f64, central: bool) -> Vec<f64> {
    let n = y.len();
    if n < 2 {
        return vec![0.0; n];
    }
    (0..n)
        .map(|k| {
            let (a, b) = if central {
                (k.saturating_sub(1), (k + 1).min(n - 1))
            } else {
                (k.saturating_sub(1), k.max(1))
            };
            (y[b] - y[a]) / ((b - a) as f64 * h)
        })
        .collect()
}
