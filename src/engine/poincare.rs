//! True 3-D Poincaré maps (MODEL §5) from the engine itself, not from the
//! observed cycle-to-cycle decay of a run from rest.
//!
//! For a section at offset τ in the period: the engine is driven to its
//! steady cycle (the run's `cycles`), the whole world is kept at
//! `t_s = (cycles − 1) T + τ`, and for each sampled velocity X a copy of it
//! gets the body's velocity along y set to X — every other state (position,
//! attitude, the other velocities, tip states, contact loads) as in the
//! steady cycle, the contacts' stick/slip states following the new sliding
//! speeds — is driven one period on the run's own base grid and step
//! control, and `P[X] = ẏ(t_s + T)` is read back. The fixed point and γ
//! come from [`crate::analysis::poincare::sample_map`], as the ROM's do.
//!
//! Each image is an independent copy: the samples run in parallel (rayon)
//! and, like everything in the engine, are deterministic.

use super::run::EngineError;
use super::run::Stepper;
use super::EngineSetup;
use crate::analysis::poincare::{sample_map, PoincareError, PoincareMap};
use rayon::prelude::*;

/// The fixed point is refined to this fraction of the bracketing samples'
/// spacing (0.5 µm/s on the tripod, 0.04 µm/s on the stage: ≤ 2e-5 of
/// their X*). Each refinement costs a simulated period, and the engine's
/// map is not smooth below that level: on the dual-mode stage `P[X]`
/// jumps by ~0.5 µm/s between neighbouring X as a contact's brief stick
/// comes and goes, where a tighter root only chases the jumps.
const FIXED_POINT_TOLERANCE: f64 = 1e-4;

/// The sections and samples of the maps to build.
#[derive(Clone, Debug, PartialEq)]
pub struct MapRequest {
    /// Section offsets τ within the period, s (0 = the period start).
    pub offsets: Vec<f64>,
    /// Velocity region `[X_min, X_max]` sampled, m/s.
    pub region: (f64, f64),
    /// Samples per map.
    pub points: usize,
}

impl MapRequest {
    /// `shifts` sections evenly spread over the period (τ = kT/shifts, as
    /// the ROM's [`crate::analysis::shifted_maps`]), `points` samples over
    /// `region`.
    pub fn evenly(period: f64, shifts: usize, region: (f64, f64), points: usize) -> Self {
        MapRequest {
            offsets: (0..shifts)
                .map(|k| period * k as f64 / shifts as f64)
                .collect(),
            region,
            points,
        }
    }
}

/// Why the 3-D maps could not be built.
#[derive(Debug, thiserror::Error)]
pub enum EngineMapError {
    /// The world could not be built.
    #[error(transparent)]
    Build(#[from] EngineError),
    /// A map has no fixed point on the region.
    #[error(transparent)]
    Map(#[from] PoincareError),
}

/// The engine's Poincaré maps at every offset of `request`, in its order.
/// `progress` is called once per finished map.
pub fn engine_maps(
    setup: &EngineSetup,
    request: &MapRequest,
    mut progress: impl FnMut(),
) -> Result<Vec<PoincareMap>, EngineMapError> {
    let period = setup.actuators[0].drive.period();
    let sections = steady_sections(setup, &request.offsets, period)?;
    // Sections in parallel as well as the samples within each (the fixed
    // point's refinement is sequential within a map), a thread's worth of
    // sections at a time so that progress can be reported in between from
    // this thread. (Reporting from a second thread while this one waited
    // would block a pool worker when the caller is itself a parallel task,
    // as in sweeps, and can deadlock the pool.)
    let chunk = rayon::current_num_threads().max(1);
    let mut maps = Vec::with_capacity(sections.len());
    for (group, offsets) in sections.chunks(chunk).zip(request.offsets.chunks(chunk)) {
        let done: Vec<PoincareMap> = group
            .par_iter()
            .zip(offsets)
            .map(|((t_s, section), &tau)| {
                let image = |x: f64| Ok(image(section, *t_s, period, x));
                sample_map(
                    image,
                    tau,
                    request.region,
                    request.points,
                    FIXED_POINT_TOLERANCE,
                )
            })
            .collect::<Result<_, PoincareError>>()?;
        for _ in &done {
            progress();
        }
        maps.extend(done);
    }
    Ok(maps)
}

/// `P[X]`: a copy of the steady world at `t_s` with the body's velocity
/// along y set to `x`, driven one period.
fn image(section: &Stepper, t_s: f64, period: f64, x: f64) -> f64 {
    let mut s = section.clone();
    s.set_velocity_y(x);
    s.drive_between(t_s, t_s + period);
    s.velocity_y()
}

/// The steady world at each section time `(cycles − 1) T + τ` (one run,
/// forked at each section), with that time.
fn steady_sections<'a>(
    setup: &'a EngineSetup,
    offsets: &[f64],
    period: f64,
) -> Result<Vec<(f64, Stepper<'a>)>, EngineError> {
    let mut stepper = Stepper::new(setup)?;
    stepper.settle();
    let last_cycle = (setup.world.duration / period).round().max(1.0) - 1.0;
    let mut times: Vec<(usize, f64)> = offsets
        .iter()
        .enumerate()
        .map(|(k, tau)| (k, last_cycle * period + tau.rem_euclid(period)))
        .collect();
    times.sort_by(|a, b| a.1.total_cmp(&b.1));
    let mut sections = vec![None; offsets.len()];
    let mut t = 0.0;
    for (k, t_s) in times {
        stepper.drive_between(t, t_s);
        t = t_s;
        sections[k] = Some((t_s, stepper.clone()));
    }
    Ok(sections
        .into_iter()
        .map(|s| s.expect("every offset has a section"))
        .collect())
}
