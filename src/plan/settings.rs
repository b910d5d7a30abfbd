//! `[simulation]`, `[analysis]` (with the sensitivity study's perturbed
//! plants), `[scan]` and `[release]`.

use super::{device, PlanError, Plant};
use crate::scene::Scene;
use std::path::Path;

/// Integration of the reduced-order models.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SimulationSettings {
    /// Longest run from rest to the steady state, periods.
    pub max_cycles: usize,
    /// Steady when successive period starts agree to this (relative).
    pub steady_tolerance: f64,
    /// Samples per period of the series written and analysed.
    pub samples_per_cycle: usize,
}

/// One plant of the sensitivity study: the scene with `key` scaled by
/// `1 + change`, played the nominal plant's inputs.
#[derive(Clone, Debug)]
pub struct Perturbation {
    /// Scene key perturbed.
    pub key: String,
    /// Relative change (± `analysis.sensitivity_step`).
    pub change: f64,
    /// The perturbed plant as built.
    pub plant: Plant,
    /// Its integration settings (a perturbed key may be one of them).
    pub simulation: SimulationSettings,
}

/// Poincaré maps, settling and sensitivity.
#[derive(Clone, Debug)]
pub struct AnalysisSettings {
    /// Map samples per map.
    pub poincare_points: usize,
    /// Maps at evenly shifted offsets τ.
    pub poincare_shifts: usize,
    /// Map velocity region `[X_min, X_max]`, m/s (`None` = the default rule).
    pub poincare_region: Option<(f64, f64)>,
    /// Settled when the distance from the fixed point is below this share
    /// of the first cycle's.
    pub settling_threshold: f64,
    /// The sensitivity study's plants, in key order, − then +; `None` when
    /// the plan was resolved for steady evaluations only
    /// ([`super::Plan::resolve_steady`]).
    pub sensitivity: Option<Vec<Perturbation>>,
}

/// The smallest cycle-to-cycle distance (fraction of the tip-velocity
/// range) a run under a law other than Coulomb is asked to reach. Its
/// adaptive steps (Rosenbrock for the bristle laws, Dormand–Prince for
/// Stribeck's) fall on a different grid each cycle, and the cubic Hermite
/// interpolation the distance is sampled on then differs by ~1e-8 of the
/// range from cycle to cycle however tight the steps (the lab stage under
/// LuGre: 1e-7 and 1e-6 converge with the same v̄ and p2p to 6 digits, 1e-8
/// never does). Coulomb's models are exact, or step on the DAC's grid.
pub const ADAPTIVE_STEADY_FLOOR: f64 = 1e-7;

/// Read `simulation.*`.
pub fn simulation(scene: &Scene) -> SimulationSettings {
    let s = &scene.simulation;
    let adaptive = scene.friction.law != crate::scene::LawName::Coulomb;
    SimulationSettings {
        max_cycles: s.max_cycles,
        steady_tolerance: if adaptive {
            s.steady_tolerance.max(ADAPTIVE_STEADY_FLOOR)
        } else {
            s.steady_tolerance
        },
        samples_per_cycle: s.samples_per_cycle,
    }
}

/// Read `analysis.*` and, with `sensitivity`, resolve the sensitivity
/// study's plants.
pub fn analysis(
    scene: &Scene,
    path: &Path,
    sensitivity: bool,
) -> Result<AnalysisSettings, PlanError> {
    let a = &scene.analysis;
    Ok(AnalysisSettings {
        poincare_points: a.poincare_points,
        poincare_shifts: a.poincare_shifts,
        poincare_region: a.poincare_region.map(|[lo, hi]| (lo, hi)),
        settling_threshold: a.settling_threshold,
        sensitivity: if sensitivity {
            Some(perturbations(scene, path)?)
        } else {
            None
        },
    })
}

/// ± `analysis.sensitivity_step` on each sensitivity key: each perturbed
/// scene validated and resolved into its built plant. A plant whose μ_k is
/// off upward keeps μ_s ≥ μ_k.
fn perturbations(scene: &Scene, path: &Path) -> Result<Vec<Perturbation>, PlanError> {
    let step = scene.analysis.sensitivity_step;
    scene
        .sensitivity_keys()
        .into_iter()
        .flat_map(|key| [(key.clone(), -step), (key, step)])
        .map(|(key, change)| {
            let mut plant = scene.with_scaled(&key, 1.0 + change);
            plant.friction.mu_s = plant.friction.mu_s.max(plant.friction.mu_k);
            plant.validate(path)?;
            Ok(Perturbation {
                plant: device::built_plant(&plant, path)?,
                simulation: simulation(&plant),
                key,
                change,
            })
        })
        .collect()
}

/// The position scan (`[scan]`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ScanSettings {
    /// Turning positions ±y_trans, m.
    pub y_trans: f64,
    /// Legs of the scan.
    pub legs: usize,
}

/// Read `scan.*`.
pub fn scan(scene: &Scene) -> Option<ScanSettings> {
    scene.scan.as_ref().map(|s| ScanSettings {
        y_trans: s.y_trans,
        legs: s.legs,
    })
}

/// The release procedure (MODEL §7A's ramp).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ReleasePlan {
    /// Release time on the instrument's clock, s.
    pub time: f64,
    /// The instrument's position reading at the release, m.
    pub start: f64,
    /// Simulated time after the release (3-D), s.
    pub duration: f64,
}

/// Read `release.*`.
pub fn release(scene: &Scene) -> Option<ReleasePlan> {
    scene.release.as_ref().map(|r| ReleasePlan {
        time: r.time,
        start: r.start,
        duration: r.duration,
    })
}
