//! One step of the Dormand–Prince 5(4) Runge–Kutta pair, with its embedded
//! error estimate, for the smooth stretches of the voltage-driven tip model.

/// Result of one Dormand–Prince step.
pub struct Step<const N: usize> {
    /// 5th-order solution at `t + h`.
    pub x: [f64; N],
    /// Difference between the 5th- and 4th-order solutions.
    pub error: [f64; N],
}

const C: [f64; 6] = [1.0 / 5.0, 3.0 / 10.0, 4.0 / 5.0, 8.0 / 9.0, 1.0, 1.0];
const A: [[f64; 6]; 6] = [
    [1.0 / 5.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    [3.0 / 40.0, 9.0 / 40.0, 0.0, 0.0, 0.0, 0.0],
    [44.0 / 45.0, -56.0 / 15.0, 32.0 / 9.0, 0.0, 0.0, 0.0],
    [
        19372.0 / 6561.0,
        -25360.0 / 2187.0,
        64448.0 / 6561.0,
        -212.0 / 729.0,
        0.0,
        0.0,
    ],
    [
        9017.0 / 3168.0,
        -355.0 / 33.0,
        46732.0 / 5247.0,
        49.0 / 176.0,
        -5103.0 / 18656.0,
        0.0,
    ],
    [
        35.0 / 384.0,
        0.0,
        500.0 / 1113.0,
        125.0 / 192.0,
        -2187.0 / 6784.0,
        11.0 / 84.0,
    ],
];
/// 5th-order weights minus 4th-order weights.
const E: [f64; 7] = [
    71.0 / 57600.0,
    0.0,
    -71.0 / 16695.0,
    71.0 / 1920.0,
    -17253.0 / 339200.0,
    22.0 / 525.0,
    -1.0 / 40.0,
];

/// Advance `x' = f(t, x)` from `(t, x)` by `h`. The last stage is
/// evaluated at `(t + h, x(t + h))`.
pub fn dopri5_step<const N: usize>(
    f: &impl Fn(f64, &[f64; N]) -> [f64; N],
    t: f64,
    x: &[f64; N],
    h: f64,
) -> Step<N> {
    dopri5_step_from(f, t, x, h, f(t, x))
}

/// [`dopri5_step`] with the first stage `k0 = f(t, x)` already known (the
/// last stage of the previous accepted step: "first same as last").
pub fn dopri5_step_from<const N: usize>(
    f: &impl Fn(f64, &[f64; N]) -> [f64; N],
    t: f64,
    x: &[f64; N],
    h: f64,
    k0: [f64; N],
) -> Step<N> {
    let mut k = [[0.0; N]; 7];
    k[0] = k0;
    for s in 0..6 {
        let mut xs = *x;
        for (j, kj) in k.iter().enumerate().take(s + 1) {
            for i in 0..N {
                xs[i] += h * A[s][j] * kj[i];
            }
        }
        if s == 5 {
            // The 7th stage is evaluated at the new solution (FSAL).
            k[6] = f(t + h, &xs);
            let mut error = [0.0; N];
            for (j, kj) in k.iter().enumerate() {
                for i in 0..N {
                    error[i] += h * E[j] * kj[i];
                }
            }
            return Step { x: xs, error };
        }
        k[s + 1] = f(t + C[s] * h, &xs);
    }
    unreachable!("the loop returns at its last stage")
}

/// Scaled RMS error norm with per-component absolute and a common relative
/// tolerance; a step is acceptable when the norm is ≤ 1.
pub fn error_norm<const N: usize>(step: &Step<N>, x: &[f64; N], atol: &[f64; N], rtol: f64) -> f64 {
    let sum: f64 = (0..N)
        .map(|i| {
            let scale = atol[i] + rtol * x[i].abs().max(step.x[i].abs());
            (step.error[i] / scale).powi(2)
        })
        .sum();
    (sum / N as f64).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fifth_order_on_the_harmonic_oscillator() {
        // x'' = −x: one step of h = 0.1 has local error O(h⁶) ≈ 1e-6·h... ≤ 1e-8.
        let f = |_t: f64, x: &[f64; 2]| [x[1], -x[0]];
        let s = dopri5_step(&f, 0.0, &[1.0, 0.0], 0.1);
        assert!((s.x[0] - 0.1f64.cos()).abs() < 1e-9);
        assert!((s.x[1] + 0.1f64.sin()).abs() < 1e-9);
    }
}
