//! The closed loop's Poincaré map, from one drive cycle's start to the
//! next: `x_{k+1} = F(x_k)`, with the state
//!
//! ```text
//! x = [ body velocity, each modal tip's deflection and velocity,
//!       the controller's state, the chain's pending readings ]
//! ```
//!
//! For a translation-invariant law (velocity control) every position in
//! `x` is taken relative to the body's, and the body's position itself is
//! not a state: the map is the same wherever the body stands. Its fixed
//! point `x*` is the closed loop's steady orbit, found by Newton's method
//! on `F(x) − x` from the end of a run; its multipliers are the
//! eigenvalues of the Jacobian `∂F/∂x` at `x*` (central differences, each
//! component stepped by 1e-6 of its scale). The loop is stable when the
//! spectral radius `ρ` is below 1, and a perturbation then decays by `ρ`
//! per cycle: [`observed_decay`] measures that decay on the nonlinear
//! loop itself.
//!
//! The map is of the noise-free loop with an ideal chain (exact samples,
//! the declared delay): noise and quantisation make it non-smooth. The
//! event-driven plant is piecewise smooth; the Jacobian holds while the
//! perturbation keeps the orbit's stick/slip sequence, which central
//! differences of 1e-6 do.

use super::chain::SensorChain;
use super::closed_loop::step;
use super::{Controller, CyclePlant, PlantError};
use nalgebra::{DMatrix, DVector};

/// The loop frozen at the start of one cycle, for evaluating its map.
pub struct StepMap<'a> {
    plant: &'a mut dyn CyclePlant,
    controller: &'a mut dyn Controller,
    chain: &'a mut SensorChain,
    /// The cycle index the map is evaluated at (times of the chain).
    cycle: usize,
    /// Positions relative to the body's (translation-invariant law).
    translate: bool,
    /// The body's position when not translating, m.
    position: f64,
    /// Times of the chain's pending readings, relative to the cycle start.
    pending_times: Vec<f64>,
    /// Sizes: plant, controller, chain.
    sizes: [usize; 3],
    scale: Vec<f64>,
}

impl<'a> StepMap<'a> {
    /// The map of the loop as it stands before cycle `cycle` (the plant,
    /// controller and chain are used as the evaluation's working copies).
    pub fn new(
        plant: &'a mut dyn CyclePlant,
        controller: &'a mut dyn Controller,
        chain: &'a mut SensorChain,
        cycle: usize,
    ) -> Self {
        let translate = controller.translation_invariant();
        let period = plant.period();
        let t = cycle as f64 * period;
        chain.reading(t);
        let pending_times: Vec<f64> = chain.pending().iter().map(|p| p.0 - t).collect();
        let (np, nc) = (plant.state().len(), controller.state().len());
        let position_scale = plant.state_scale()[0] * period;
        let mut scale = plant.state_scale();
        scale.extend(
            controller
                .state_scale()
                .unwrap_or_else(|| vec![position_scale; nc]),
        );
        scale.extend(std::iter::repeat_n(position_scale, pending_times.len()));
        let position = plant.position();
        StepMap {
            sizes: [np, nc, pending_times.len()],
            plant,
            controller,
            chain,
            cycle,
            translate,
            position,
            pending_times,
            scale,
        }
    }

    /// Dimension of the state.
    pub fn dimension(&self) -> usize {
        self.scale.len()
    }

    /// Each component's scale.
    pub fn scale(&self) -> &[f64] {
        &self.scale
    }

    /// The loop's current state as a map state.
    pub fn current(&mut self) -> DVector<f64> {
        let y = self.plant.position();
        let shift = if self.translate { y } else { 0.0 };
        let mut x = self.plant.state();
        self.controller.shift(-shift);
        x.extend(self.controller.state());
        self.controller.shift(shift);
        x.extend(self.chain.pending().iter().map(|p| p.1 - shift));
        DVector::from_vec(x)
    }

    /// One cycle of the loop from state `x`.
    pub fn apply(&mut self, x: &DVector<f64>) -> Result<DVector<f64>, PlantError> {
        let [np, nc, nq] = self.sizes;
        let period = self.plant.period();
        let t = self.cycle as f64 * period;
        let y0 = if self.translate { 0.0 } else { self.position };
        self.plant.set_state(&x.as_slice()[..np], y0);
        self.controller.set_state(&x.as_slice()[np..np + nc]);
        let pending: Vec<(f64, f64)> = self
            .pending_times
            .iter()
            .zip(&x.as_slice()[np + nc..])
            .map(|(&s, &v)| (t + s, v))
            .collect();
        self.chain.set_pending(&pending);
        step(self.plant, self.controller, self.chain, self.cycle)?;
        let y1 = self.plant.position();
        self.chain.reading(t + period);
        let shift = if self.translate { y1 } else { 0.0 };
        let mut out = self.plant.state();
        self.controller.shift(-shift);
        out.extend(self.controller.state());
        let after = self.chain.pending();
        if after.len() != nq {
            return Err(PlantError(format!(
                "the step map's chain held {} readings after a cycle, {nq} before: the delay must keep one count of pending readings",
                after.len()
            )));
        }
        out.extend(after.iter().map(|p| p.1 - shift));
        if !self.translate {
            self.position = y1;
        }
        Ok(DVector::from_vec(out))
    }

    /// The Jacobian `∂F/∂x` at `x` by central differences.
    pub fn jacobian(&mut self, x: &DVector<f64>) -> Result<DMatrix<f64>, PlantError> {
        let n = x.len();
        let mut j = DMatrix::zeros(n, n);
        let position = self.position;
        for i in 0..n {
            let h = 1e-6 * self.scale[i];
            let mut xp = x.clone();
            xp[i] += h;
            self.position = position;
            let fp = self.apply(&xp)?;
            let mut xm = x.clone();
            xm[i] -= h;
            self.position = position;
            let fm = self.apply(&xm)?;
            j.set_column(i, &((fp - fm) / (2.0 * h)));
        }
        self.position = position;
        Ok(j)
    }

    /// Scaled distance `‖(a − b)/scale‖₂`.
    pub fn distance(&self, a: &DVector<f64>, b: &DVector<f64>) -> f64 {
        a.iter()
            .zip(b.iter())
            .zip(&self.scale)
            .map(|((p, q), s)| ((p - q) / s).powi(2))
            .sum::<f64>()
            .sqrt()
    }

    /// The fixed point near `x`: Newton's method on `F(x) − x` with the
    /// difference Jacobian, until the scaled step is below `tol`. Returns
    /// the point and its residual `‖F(x*) − x*‖` (scaled).
    pub fn fixed_point(
        &mut self,
        x: &DVector<f64>,
        tol: f64,
    ) -> Result<(DVector<f64>, f64), PlantError> {
        let mut x = x.clone();
        let n = x.len();
        for _ in 0..12 {
            let fx = self.apply(&x)?;
            let j = self.jacobian(&x)?;
            let a = j - DMatrix::identity(n, n);
            let Some(dx) = a.lu().solve(&(&x - &fx)) else {
                break;
            };
            let step = self.distance(&dx, &DVector::zeros(n));
            x += dx;
            if step < tol {
                break;
            }
        }
        let fx = self.apply(&x)?;
        let residual = self.distance(&fx, &x);
        Ok((x, residual))
    }
}

/// The multipliers of a Jacobian and the largest modulus.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Multipliers {
    /// Every eigenvalue, `[re, im]`, largest modulus first.
    pub eigenvalues: Vec<[f64; 2]>,
    /// The spectral radius ρ.
    pub spectral_radius: f64,
}

impl Multipliers {
    /// The eigenvalues of `j`.
    pub fn of(j: &DMatrix<f64>) -> Self {
        let mut e: Vec<[f64; 2]> = j
            .complex_eigenvalues()
            .iter()
            .map(|c| [c.re, c.im])
            .collect();
        e.sort_by(|a, b| b[0].hypot(b[1]).total_cmp(&a[0].hypot(a[1])));
        let spectral_radius = e.first().map_or(0.0, |c| c[0].hypot(c[1]));
        Multipliers {
            eigenvalues: e,
            spectral_radius,
        }
    }

    /// How the dominant multiplier leaves the unit circle: `"flip"`
    /// (through −1: period doubling), `"fold"` (through +1) or `"torus"`
    /// (a complex pair: Neimark–Sacker).
    pub fn crossing(&self) -> &'static str {
        match self.eigenvalues.first() {
            Some([re, im]) if im.abs() > 1e-6 * re.hypot(*im) => "torus",
            Some([re, _]) if *re < 0.0 => "flip",
            _ => "fold",
        }
    }
}

/// The decay per cycle of a perturbation of the fixed point on the
/// nonlinear loop: from `x* + ε·scale` (every component perturbed by
/// `epsilon` of its scale), `cycles` cycles are run and the scaled distance
/// `d_k` from `x*` is fitted by `d_k ∝ r^k` (least squares on `ln d_k`)
/// over the cycles after the first `skip` while `d_k` stays above 1e-6 of
/// `d_0` (the Newton residual's floor). Returns `r` and the distances.
pub fn observed_decay(
    map: &mut StepMap<'_>,
    fixed: &DVector<f64>,
    epsilon: f64,
    cycles: usize,
    skip: usize,
) -> Result<(f64, Vec<f64>), PlantError> {
    let position = map.position;
    let scale = DVector::from_column_slice(map.scale());
    let mut x = fixed + scale * epsilon;
    let mut d = Vec::with_capacity(cycles + 1);
    d.push(map.distance(&x, fixed));
    for _ in 0..cycles {
        x = map.apply(&x)?;
        d.push(map.distance(&x, fixed));
    }
    map.position = position;
    let floor = 1e-6 * d[0];
    let points: Vec<(f64, f64)> = d
        .iter()
        .enumerate()
        .skip(skip)
        .take_while(|(_, &v)| v > floor)
        .map(|(k, &v)| (k as f64, v.ln()))
        .collect();
    Ok((slope(&points).exp(), d))
}

/// Least-squares slope of `points`; 0 with fewer than two.
fn slope(points: &[(f64, f64)]) -> f64 {
    let n = points.len() as f64;
    if points.len() < 2 {
        return 0.0;
    }
    let (mx, my) = points
        .iter()
        .fold((0.0, 0.0), |(a, b), (x, y)| (a + x / n, b + y / n));
    let (sxy, sxx) = points.iter().fold((0.0, 0.0), |(a, b), (x, y)| {
        (a + (x - mx) * (y - my), b + (x - mx).powi(2))
    });
    sxy / sxx
}
