//! One step of RODAS3, a stiffly accurate, L-stable Rosenbrock method of
//! order 3 with an embedded order-2 error estimate, for the stiff bristle
//! friction laws ([`super::bristle`]).
//!
//! A bristle of stiffness σ₀ under a body of mass `M` rings at `√(σ₀/M)`
//! and relaxes at `σ₀|v|/g(v)`: for realistic σ₀ both are orders of
//! magnitude faster than the drive, so an explicit method would be held to
//! steps of their time scale. A Rosenbrock method is linearly implicit: one
//! LU of `I/(γh) − J` per step and no Newton iteration. L-stability (the
//! stability function vanishes at infinity) matters here: the bristle's
//! ringing is damped in one step however long, where an only A-stable set
//! (Shampine's order-4 one, tried first) let a stiff transient linger
//! (`|R(∞)| ≈ 0.9` per step).
//!
//! The tableau is Sandu et al.'s RODAS3 (Atmos. Environ. 31, 1997), in the
//! form `G K_i = f(t + α_i h, x + Σ A_ij K_j) + Σ (C_ij/h) K_j + h γ_i ∂f/∂t`,
//! `G = I/(γh) − J`, `x₁ = x + Σ M_j K_j`, error `Σ E_j K_j`: four stages,
//! three right-hand sides (stage 2 reuses the first) and one Jacobian.
//! Why not a crate: `ode_solvers` is explicit only; `diffsol` and
//! `russell_ode` bring sparse and BLAS/LAPACK stacks for what is here an
//! 8×8 dense system on the stack (`nalgebra`'s fixed-size LU solves it).

use super::ode::Step;
use nalgebra::{Const, DimMin, SMatrix, SVector};

/// The diagonal γ of the stage matrix.
const GAMMA: f64 = 0.5;
/// Stage couplings `A[i][j]`, `j < i`.
const A: [[f64; 3]; 4] = [
    [0.0, 0.0, 0.0],
    [0.0, 0.0, 0.0],
    [2.0, 0.0, 0.0],
    [2.0, 0.0, 1.0],
];
/// Stage couplings `C[i][j]` of the previous stages' increments.
const C: [[f64; 3]; 4] = [
    [0.0, 0.0, 0.0],
    [4.0, 0.0, 0.0],
    [1.0, -1.0, 0.0],
    [1.0, -1.0, -8.0 / 3.0],
];
/// Solution weights.
const M: [f64; 4] = [2.0, 0.0, 1.0, 1.0];
/// Error weights (solution minus the embedded one).
const E: [f64; 4] = [0.0, 0.0, 0.0, 1.0];
/// Stage times, fractions of the step.
const ALPHA: [f64; 4] = [0.0, 0.0, 1.0, 1.0];
/// Weights of `∂f/∂t` per stage.
const GAMMA_T: [f64; 4] = [0.5, 1.5, 0.0, 0.0];
/// Whether a stage evaluates `f` anew (stage 2 sits where stage 1 does).
const NEW_F: [bool; 4] = [true, false, true, true];

/// The local linearisation a step uses: `J = ∂f/∂x` and `∂f/∂t` at the
/// step's start.
pub struct Linearisation<const N: usize> {
    /// Jacobian.
    pub jacobian: SMatrix<f64, N, N>,
    /// Explicit time derivative of `f`.
    pub dfdt: [f64; N],
}

/// Forward-difference linearisation of `f` at `(t, x)` where `f0 = f(t, x)`;
/// `scale[i]` is the magnitude of component `i` (its perturbation is
/// `√ε · max(|x_i|, scale_i)`), `time_scale` that of `t` (s).
pub fn linearise<const N: usize>(
    f: &impl Fn(f64, &[f64; N]) -> [f64; N],
    t: f64,
    x: &[f64; N],
    f0: &[f64; N],
    scale: &[f64; N],
    time_scale: f64,
) -> Linearisation<N> {
    let eps = f64::EPSILON.sqrt();
    let mut jacobian = SMatrix::<f64, N, N>::zeros();
    for j in 0..N {
        if scale[j] == 0.0 {
            continue;
        }
        let mut xp = *x;
        let dx = eps * x[j].abs().max(scale[j]);
        xp[j] += dx;
        let fp = f(t, &xp);
        for i in 0..N {
            jacobian[(i, j)] = (fp[i] - f0[i]) / dx;
        }
    }
    let dt = eps * t.abs().max(time_scale);
    let ft = f(t + dt, x);
    let mut dfdt = [0.0; N];
    for i in 0..N {
        dfdt[i] = (ft[i] - f0[i]) / dt;
    }
    Linearisation { jacobian, dfdt }
}

/// Advance `x' = f(t, x)` from `(t, x)`, where `f0 = f(t, x)`, by `h`
/// using the linearisation `lin`. `None` if `I/(γh) − J` is singular.
pub fn rosenbrock_step<const N: usize>(
    f: &impl Fn(f64, &[f64; N]) -> [f64; N],
    t: f64,
    x: &[f64; N],
    f0: &[f64; N],
    lin: &Linearisation<N>,
    h: f64,
) -> Option<Step<N>>
where
    Const<N>: DimMin<Const<N>, Output = Const<N>>,
{
    let mut w = -lin.jacobian;
    for i in 0..N {
        w[(i, i)] += 1.0 / (GAMMA * h);
    }
    let lu = w.lu();
    let dfdt = SVector::<f64, N>::from_column_slice(&lin.dfdt);
    let mut k = [SVector::<f64, N>::zeros(); 4];
    let mut fs = SVector::<f64, N>::from_column_slice(f0);
    for i in 0..4 {
        if NEW_F[i] && i > 0 {
            let mut xs = *x;
            for (j, kj) in k.iter().enumerate().take(i) {
                for c in 0..N {
                    xs[c] += A[i][j] * kj[c];
                }
            }
            fs = SVector::<f64, N>::from_column_slice(&f(t + ALPHA[i] * h, &xs));
        }
        let mut rhs = fs + dfdt * (h * GAMMA_T[i]);
        for (j, kj) in k.iter().enumerate().take(i) {
            rhs += kj * (C[i][j] / h);
        }
        k[i] = lu.solve(&rhs)?;
    }
    let mut out = Step {
        x: *x,
        error: [0.0; N],
    };
    for (j, kj) in k.iter().enumerate() {
        for c in 0..N {
            out.x[c] += M[j] * kj[c];
            out.error[c] += E[j] * kj[c];
        }
    }
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Integrate with `n` equal steps, returning the end state.
    fn run<const N: usize>(
        f: &impl Fn(f64, &[f64; N]) -> [f64; N],
        x0: [f64; N],
        t1: f64,
        n: usize,
    ) -> [f64; N]
    where
        Const<N>: DimMin<Const<N>, Output = Const<N>>,
    {
        let h = t1 / n as f64;
        let mut x = x0;
        for k in 0..n {
            let t = k as f64 * h;
            let f0 = f(t, &x);
            let lin = linearise(f, t, &x, &f0, &[1.0; N], 1.0);
            x = rosenbrock_step(f, t, &x, &f0, &lin, h).unwrap().x;
        }
        x
    }

    #[test]
    fn third_order_on_a_forced_oscillator() {
        // x'' = −x + cos(2t): exact solution from x(0) = 1, x'(0) = 0 is
        // x = (4/3) cos t − (1/3) cos 2t. Halving h divides the error by ~8.
        let f = |t: f64, x: &[f64; 2]| [x[1], -x[0] + (2.0 * t).cos()];
        let exact = |t: f64| 4.0 / 3.0 * t.cos() - (2.0 * t).cos() / 3.0;
        let err = |n| (run(&f, [1.0, 0.0], 2.0, n)[0] - exact(2.0)).abs();
        let (e1, e2) = (err(40), err(80));
        let order = (e1 / e2).log2();
        assert!(
            (2.7..3.5).contains(&order),
            "observed order {order} ({e1:e}, {e2:e})"
        );
    }

    #[test]
    fn stable_and_accurate_on_a_stiff_relaxation() {
        // x' = −k (x − cos t) − sin t with k = 1e8 has x = cos t once the
        // 1e-8 s transient is gone. Steps of 0.01 s (10⁶ times the stiff
        // time scale) stay on it; an explicit method would blow up. The
        // transient (1 at t = 0) is gone after one step (L-stability): what
        // is left is the method's O(h³) error on the smooth solution.
        let k = 1e8;
        let f = |t: f64, x: &[f64; 1]| [-k * (x[0] - t.cos()) - t.sin()];
        let x = run(&f, [2.0], 1.0, 100);
        assert!((x[0] - 1f64.cos()).abs() < 1e-6, "{}", x[0]);
    }
}
