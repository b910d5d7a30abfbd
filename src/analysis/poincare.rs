//! Poincaré maps over one drive period (MODEL §5):
//! `X = ẏ(τ) ↦ P[X] = ẏ(τ + T)`, their fixed point `X*` and the contraction
//! factor `γ`, the smallest number with `|P[X] − X*| ≤ γ |X − X*|` on the
//! sampled region. Shifted maps (several offsets `τ` in the period) give the
//! slowest rate `γ*` over the whole period.

use crate::poly::{illinois, Bracket};
use crate::rom::{Device, IntegrationError, Trajectory};
use rayon::prelude::*;
use thiserror::Error;

/// Why a map could not be analysed.
#[derive(Debug, Error)]
pub enum PoincareError {
    /// The integrator failed.
    #[error(transparent)]
    Integration(#[from] IntegrationError),
    /// `P[X] − X` does not change sign on the region.
    #[error(
        "no fixed point of the Poincaré map at offset {offset} s in the region [{lo}, {hi}] m/s"
    )]
    NoFixedPoint {
        /// Offset τ, s.
        offset: f64,
        /// Region start, m/s.
        lo: f64,
        /// Region end, m/s.
        hi: f64,
    },
}

/// One sampled Poincaré map.
#[derive(Clone, Debug)]
pub struct PoincareMap {
    /// Offset τ of the map's section within the period, s.
    pub offset: f64,
    /// Sampled `(X, P[X])`, m/s.
    pub points: Vec<(f64, f64)>,
    /// Fixed point `X*`, m/s.
    pub fixed_point: f64,
    /// Contraction factor γ on the sampled region.
    pub contraction: f64,
}

/// `P[X]` at offset `tau`: one period from body velocity `x`. For
/// voltage-driven tips the tip starts in the state `reference` has at `tau`.
pub fn image(
    device: &Device,
    reference: Option<&Trajectory>,
    tau: f64,
    x: f64,
) -> Result<f64, IntegrationError> {
    let period = device.period();
    device.end_velocity(tau, tau + period, x, reference)
}

/// Sample the map at offset `tau` on `points` velocities spread evenly over
/// `region`, locate its fixed point and its contraction factor.
pub fn poincare_map(
    device: &Device,
    reference: Option<&Trajectory>,
    tau: f64,
    region: (f64, f64),
    points: usize,
) -> Result<PoincareMap, PoincareError> {
    sample_map(
        |x| image(device, reference, tau, x),
        tau,
        region,
        points,
        1e-14,
    )
}

/// Sample any period map `image` (the ROM's or the 3-D engine's) at offset
/// `tau` on `points` velocities spread evenly over `region`; locate its
/// fixed point (to `tolerance` of the bracketing samples' spacing) and its
/// contraction factor.
pub fn sample_map(
    image: impl Fn(f64) -> Result<f64, IntegrationError> + Sync,
    tau: f64,
    region: (f64, f64),
    points: usize,
    tolerance: f64,
) -> Result<PoincareMap, PoincareError> {
    let (lo, hi) = region;
    let xs: Vec<f64> = (0..points)
        .map(|k| lo + (hi - lo) * k as f64 / (points - 1) as f64)
        .collect();
    // The samples are independent periods: in parallel (same results).
    let samples: Vec<(f64, f64)> = xs
        .par_iter()
        .map(|&x| Ok((x, image(x)?)))
        .collect::<Result<_, IntegrationError>>()?;
    let fixed_point = fixed_point(&image, tau, &samples, tolerance)?;
    let min_distance = 1e-9 * (hi - lo);
    let contraction = samples
        .iter()
        .filter(|(x, _)| (x - fixed_point).abs() > min_distance)
        .map(|(x, p)| (p - fixed_point).abs() / (x - fixed_point).abs())
        .fold(0.0, f64::max);
    Ok(PoincareMap {
        offset: tau,
        points: samples,
        fixed_point,
        contraction,
    })
}

/// Root of `P[X] − X`, bracketed on the samples and refined by the Illinois
/// method to `tolerance` of the bracket.
fn fixed_point(
    image: &impl Fn(f64) -> Result<f64, IntegrationError>,
    tau: f64,
    samples: &[(f64, f64)],
    tolerance: f64,
) -> Result<f64, PoincareError> {
    let g = |&(x, p): &(f64, f64)| p - x;
    let bracket = samples
        .windows(2)
        .find(|w| g(&w[0]) >= 0.0 && g(&w[1]) <= 0.0);
    let Some(w) = bracket else {
        return Err(PoincareError::NoFixedPoint {
            offset: tau,
            lo: samples[0].0,
            hi: samples[samples.len() - 1].0,
        });
    };
    let (a, b) = (w[0].0, w[1].0);
    let tol = tolerance * (b - a).abs().max(a.abs().max(b.abs()) * 1e-2);
    let mut failure = None;
    let g_of = |x: f64| match image(x) {
        Ok(p) => p - x,
        Err(e) => {
            failure.get_or_insert(e);
            0.0
        }
    };
    let br = illinois(
        g_of,
        Bracket {
            a,
            fa: g(&w[0]),
            b,
            fb: g(&w[1]),
        },
        tol,
    );
    match failure {
        Some(e) => Err(e.into()),
        None => Ok(br.root()),
    }
}

/// Maps at `shifts` offsets evenly spread over the period (τ = kT/shifts).
pub fn shifted_maps(
    device: &Device,
    reference: Option<&Trajectory>,
    shifts: usize,
    region: (f64, f64),
    points: usize,
    mut progress: impl FnMut(),
) -> Result<Vec<PoincareMap>, PoincareError> {
    let period = device.period();
    (0..shifts)
        .map(|k| {
            let map = poincare_map(
                device,
                reference,
                period * k as f64 / shifts as f64,
                region,
                points,
            );
            progress();
            map
        })
        .collect()
}
