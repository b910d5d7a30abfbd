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
//! not a state: the map is the same wherever the body stands. Otherwise
//! (position control) the body's position leads the state. Its fixed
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
use super::closed_loop::{step, Clock};
use super::{Controller, MapPlant, PlantError};
use nalgebra::{DMatrix, DVector};

/// The loop frozen at the start of one cycle, for evaluating its map.
pub struct StepMap<'a> {
    plant: &'a mut dyn MapPlant,
    controller: &'a mut dyn Controller,
    chain: &'a mut SensorChain,
    /// Where the map is evaluated (times of the chain).
    clock: Clock,
    /// Positions relative to the body's (translation-invariant law).
    translate: bool,
    /// Times of the chain's pending readings, relative to the interval
    /// start.
    pending_times: Vec<f64>,
    /// Sizes: position (0 or 1), plant, controller, chain.
    sizes: [usize; 4],
    scale: Vec<f64>,
    /// A direction the map leaves unchanged by construction (see
    /// [`StepMap::with_neutral`]), with the component it is eliminated by.
    neutral: Vec<(DVector<f64>, usize)>,
    /// Finite-difference step, a fraction of each component's scale.
    fd_step: f64,
}

impl<'a> StepMap<'a> {
    /// The map of the loop as it stands at `clock` (the plant, controller
    /// and chain are used as the evaluation's working copies).
    pub fn new(
        plant: &'a mut dyn MapPlant,
        controller: &'a mut dyn Controller,
        chain: &'a mut SensorChain,
        clock: Clock,
    ) -> Self {
        let translate = controller.translation_invariant();
        let t = clock.time;
        chain.reading(t);
        let pending_times: Vec<f64> = chain.pending().iter().map(|p| p.0 - t).collect();
        let (np, nc) = (plant.state().len(), controller.state().len());
        let position_scale = plant.state_scale()[0] * plant.period();
        let ny = usize::from(!translate);
        let mut scale = vec![position_scale; ny];
        scale.extend(plant.state_scale());
        scale.extend(
            controller
                .state_scale()
                .unwrap_or_else(|| vec![position_scale; nc]),
        );
        scale.extend(std::iter::repeat_n(position_scale, pending_times.len()));
        StepMap {
            sizes: [ny, np, nc, pending_times.len()],
            plant,
            controller,
            chain,
            clock,
            translate,
            pending_times,
            scale,
            neutral: Vec::new(),
            fd_step: 1e-6,
        }
    }

    /// The same map differentiated with steps of `fd_step` of each
    /// component's scale (1e-6 by default).
    pub fn with_fd_step(mut self, fd_step: f64) -> Self {
        self.fd_step = fd_step;
        self
    }

    /// Declare a direction `n` of exact neutrality, `F(x + s n) = F(x) + s
    /// n` near the fixed point (a body stuck to its tips sits at any
    /// deflection of them: shifting the actuators' deflection, voltages
    /// and the controller's deflection together, the body fixed, changes
    /// nothing else). Its multiplier is 1 by construction, not a
    /// stability property: the multipliers and distances are then those
    /// of the quotient map, the state taken modulo `n`. The chain must not
    /// hold readings along `n` (it reads the body).
    pub fn with_neutral(mut self, n: DVector<f64>) -> Self {
        let taken: Vec<usize> = self.neutral.iter().map(|(_, i)| *i).collect();
        let i = (0..n.len())
            .filter(|a| !taken.contains(a))
            .max_by(|&a, &b| {
                (n[a] / self.scale[a])
                    .abs()
                    .total_cmp(&(n[b] / self.scale[b]).abs())
            })
            .unwrap_or(0);
        self.neutral.push((n, i));
        self
    }

    /// The projector `P = I − N (Eᵀ N)⁻¹ Eᵀ` onto the quotient (each
    /// neutral direction `n_k` a column of `N`, eliminated by its
    /// component `i_k`, the rows of `Eᵀ`), in the coordinates `n` is given
    /// in (`unscale`: divided by the scales first); `None` without any.
    fn projector(&self, unscale: bool) -> Option<DMatrix<f64>> {
        if self.neutral.is_empty() {
            return None;
        }
        let dim = self.scale.len();
        let m = self.neutral.len();
        let n = DMatrix::from_fn(dim, m, |r, k| {
            let v = self.neutral[k].0[r];
            if unscale {
                v / self.scale[r]
            } else {
                v
            }
        });
        let et_n = DMatrix::from_fn(m, m, |a, k| n[(self.neutral[a].1, k)]);
        let inv = et_n.try_inverse()?;
        let mut et = DMatrix::zeros(m, dim);
        for (a, (_, i)) in self.neutral.iter().enumerate() {
            et[(a, *i)] = 1.0;
        }
        Some(DMatrix::identity(dim, dim) - n * inv * et)
    }

    /// [`StepMap::with_neutral`] with the direction given as its plant part
    /// ([`MapPlant::state`]'s layout) and its controller part; the body's
    /// position and the chain's readings do not move along it.
    pub fn with_neutral_parts(self, plant: &[f64], controller: &[f64]) -> Self {
        let [ny, _, _, nq] = self.sizes;
        let n: Vec<f64> = std::iter::repeat_n(0.0, ny)
            .chain(plant.iter().copied())
            .chain(controller.iter().copied())
            .chain(std::iter::repeat_n(0.0, nq))
            .collect();
        self.with_neutral(DVector::from_vec(n))
    }

    /// The neutral direction's size, the state's other components then
    /// taken modulo it.
    fn project(&self, dx: &DVector<f64>) -> DVector<f64> {
        match self.projector(false) {
            Some(p) => p * dx,
            None => dx.clone(),
        }
    }

    /// The multipliers at `x` (of the quotient map, with a neutral
    /// direction).
    pub fn multipliers(&mut self, x: &DVector<f64>) -> Result<Multipliers, PlantError> {
        let j = self.jacobian(x)?;
        Ok(match self.projector(true) {
            None => Multipliers::of(&j),
            Some(p) => {
                // Coordinates z = P x, the eliminated components (always
                // 0 in z) dropped; the directions in scaled coordinates.
                let mut idx: Vec<usize> = self.neutral.iter().map(|(_, i)| *i).collect();
                idx.sort_unstable();
                let mut q: DMatrix<f64> = p * &j;
                for &i in idx.iter().rev() {
                    q = q.remove_row(i).remove_column(i);
                }
                Multipliers::of(&q)
            }
        })
    }

    /// Each component's scale.
    pub fn scale(&self) -> &[f64] {
        &self.scale
    }

    /// The loop's current state as a map state.
    pub fn current(&mut self) -> DVector<f64> {
        let y = self.plant.position();
        let shift = if self.translate { y } else { 0.0 };
        let mut x = if self.translate { vec![] } else { vec![y] };
        x.extend(self.plant.state());
        self.controller.shift(-shift);
        x.extend(self.controller.state());
        self.controller.shift(shift);
        x.extend(self.chain.pending().iter().map(|p| p.1 - shift));
        DVector::from_vec(x)
    }

    /// One interval of the loop from state `x`.
    pub fn apply(&mut self, x: &DVector<f64>) -> Result<DVector<f64>, PlantError> {
        let [ny, np, nc, nq] = self.sizes;
        let x = x.as_slice();
        let t = self.clock.time;
        let y0 = if self.translate { 0.0 } else { x[0] };
        self.plant.set_state(&x[ny..ny + np], y0);
        self.controller.set_state(&x[ny + np..ny + np + nc]);
        let pending: Vec<(f64, f64)> = self
            .pending_times
            .iter()
            .zip(&x[ny + np + nc..])
            .map(|(&s, &v)| (t + s, v))
            .collect();
        self.chain.set_pending(&pending);
        let mut clock = self.clock;
        step(self.plant, self.controller, self.chain, &mut clock)?;
        let y1 = self.plant.position();
        let after = self.chain.pending_at(clock.time);
        let shift = if self.translate { y1 } else { 0.0 };
        let mut out = if self.translate { vec![] } else { vec![y1] };
        out.extend(self.plant.state());
        self.controller.shift(-shift);
        out.extend(self.controller.state());
        if after.len() != nq {
            return Err(PlantError(format!(
                "the step map's chain held {} readings after an interval, {nq} before: the delay must keep one count of pending readings",
                after.len()
            )));
        }
        out.extend(after.iter().map(|p| p.1 - shift));
        Ok(DVector::from_vec(out))
    }

    /// The Jacobian `∂F/∂x` at `x` by central differences, in scaled
    /// coordinates `x_i / scale_i` (`D⁻¹ J D`: the same multipliers; the
    /// state mixes volts, metres and m/s, and unscaled the eigenvalue
    /// solver loses the small ones to the large entries).
    pub fn jacobian(&mut self, x: &DVector<f64>) -> Result<DMatrix<f64>, PlantError> {
        let n = x.len();
        let mut j = DMatrix::zeros(n, n);
        for i in 0..n {
            let h = self.fd_step * self.scale[i];
            let mut xp = x.clone();
            xp[i] += h;
            let fp = self.apply(&xp)?;
            let mut xm = x.clone();
            xm[i] -= h;
            let fm = self.apply(&xm)?;
            let column = (fp - fm).component_div(&DVector::from_column_slice(&self.scale))
                / (2.0 * self.fd_step);
            j.set_column(i, &column);
        }
        Ok(j)
    }

    /// Scaled distance `‖(a − b)/scale‖₂` (modulo a neutral direction).
    pub fn distance(&self, a: &DVector<f64>, b: &DVector<f64>) -> f64 {
        self.project(&(a - b))
            .iter()
            .zip(&self.scale)
            .map(|(d, s)| (d / s).powi(2))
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
        // Newton's steps, each kept only if it lowers the residual (a
        // neutral direction makes J − I singular; the start, the end of a
        // converged run, is then already the answer). With a neutral
        // direction the step is solved by least squares (SVD).
        let mut x = x.clone();
        let n = x.len();
        let mut residual = {
            let fx = self.apply(&x)?;
            self.distance(&fx, &x)
        };
        for _ in 0..12 {
            if residual < tol {
                break;
            }
            let fx = self.apply(&x)?;
            let j = self.jacobian(&x)?;
            let a = j - DMatrix::identity(n, n);
            let d = DVector::from_column_slice(&self.scale);
            let Ok(dz) = a
                .svd(true, true)
                .solve(&(&x - &fx).component_div(&d), 1e-12)
            else {
                break;
            };
            let trial = &x + dz.component_mul(&d);
            let ft = self.apply(&trial)?;
            let r = self.distance(&ft, &trial);
            // (A NaN residual also stops.)
            if r.is_nan() || r >= residual {
                break;
            }
            (x, residual) = (trial, r);
        }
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
    let scale = DVector::from_column_slice(map.scale());
    let mut x = fixed + map.project(&(scale * epsilon));
    let mut d = Vec::with_capacity(cycles + 1);
    d.push(map.distance(&x, fixed));
    for _ in 0..cycles {
        x = map.apply(&x)?;
        d.push(map.distance(&x, fixed));
    }
    let floor = 1e-6 * d[0];
    // The last cycle above the floor; the fit takes the last three
    // quarters of the run down to it (at least from `skip`): the slowest
    // mode leads there, and a complex pair turns several times.
    let last = d
        .iter()
        .skip(1)
        .position(|&v| v <= floor)
        .map_or(d.len() - 1, |k| k);
    let from = skip.max(last / 4);
    let points: Vec<(f64, f64)> = d
        .iter()
        .enumerate()
        .take(last + 1)
        .skip(from)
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
