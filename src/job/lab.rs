//! An experiment's conditions run through a model and its instrument
//! chain: one predicted number per measured number, in the experiment's
//! order ([`crate::experiment::Experiment::data`]). Calibration and
//! validation both call [`predict`].

use super::{steady_measured, JobError};
use crate::experiment::{EngineKind, Experiment, Procedure, Quantity};
use crate::instrument::Measured;
use crate::rom::release::Release;
use crate::scene::{load_scene, Scene};
use std::path::Path;

/// How a scene is changed before it runs (a model variant).
pub type SceneEdit<'a> = &'a (dyn Fn(&mut Scene) + Sync);

/// What a model predicts for one condition.
#[derive(Clone, Debug, PartialEq)]
pub struct PointPrediction {
    /// Predicted measured numbers of this point, in the experiment's order.
    pub values: Vec<f64>,
    /// The instrument's summary (steady procedures).
    pub measured: Option<Measured>,
    /// True mean velocity, m/s (steady procedures).
    pub true_mean_velocity: Option<f64>,
    /// True peak-to-peak velocity, m/s (steady procedures).
    pub true_p2p_velocity: Option<f64>,
}

/// How readings are predicted.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Readings {
    /// Exactly as the instrument reads them (rounded to its resolution).
    Instrument,
    /// The expected reading: a video reading's rounding error is uniform and
    /// averages out, so fits use the unrounded position (a rounded one
    /// makes the cost a staircase in the parameters).
    Expected,
}

/// Run every point of `exp` with `engine`, the extra `sets` (e.g. fitted
/// values) and `edit` applied, and predict its measured numbers.
pub fn predict(
    exp: &Experiment,
    engine: EngineKind,
    scene_path: &Path,
    sets: &[String],
    edit: SceneEdit,
    readings: Readings,
) -> Result<Vec<PointPrediction>, JobError> {
    use rayon::prelude::*;
    (0..exp.file.points.len())
        .into_par_iter()
        .map(|i| {
            let mut all = exp.sets(i);
            all.extend(sets.iter().cloned());
            let mut scene = load_scene(scene_path, &all)?;
            edit(&mut scene);
            scene.validate(scene_path)?;
            predict_point(exp, i, &scene, scene_path, engine, readings)
        })
        .collect()
}

/// Predict the scene's measured numbers for one condition without data
/// (`predict` entries): the instrument's summary and the true figures.
pub fn predict_condition(
    scene: &Scene,
    path: &Path,
    engine: EngineKind,
) -> Result<PointPrediction, JobError> {
    steady_prediction(scene, path, engine, &[])
}

fn predict_point(
    exp: &Experiment,
    i: usize,
    scene: &Scene,
    path: &Path,
    engine: EngineKind,
    readings: Readings,
) -> Result<PointPrediction, JobError> {
    let point = &exp.file.points[i];
    let quantities: Vec<Quantity> = point.measured.iter().map(|d| d.quantity).collect();
    match exp.file.procedure {
        Procedure::Steady => steady_prediction(scene, path, engine, &quantities),
        Procedure::Release => {
            let times = exp.series[i].as_ref().map_or(&[][..], |(t, _)| &t[..]);
            release_prediction(scene, path, engine, times, readings)
        }
    }
}

fn no_instrument(path: &Path) -> JobError {
    JobError::Engine(format!(
        "{}: no [instrument] section: an experiment's numbers are predicted through the scene's instrument chain",
        path.display()
    ))
}

fn steady_prediction(
    scene: &Scene,
    path: &Path,
    engine: EngineKind,
    quantities: &[Quantity],
) -> Result<PointPrediction, JobError> {
    let (measured, mean, p2p) = match engine {
        EngineKind::Rom => {
            let (metrics, m) = steady_measured(scene, path)?;
            (m, metrics.mean_velocity, metrics.p2p_velocity)
        }
        EngineKind::ThreeD => {
            let r = super::engine::run_3d_only(scene, path, |_| {})?;
            (r.1, r.0.mean_velocity, r.0.p2p_velocity)
        }
    };
    let measured = measured.ok_or_else(|| no_instrument(path))?.summary;
    let values = quantities
        .iter()
        .map(|q| match q {
            Quantity::MeanVelocity => measured.mean_velocity,
            Quantity::P2pVelocity => measured.p2p_velocity,
        })
        .collect();
    Ok(PointPrediction {
        values,
        measured: Some(measured),
        true_mean_velocity: Some(mean),
        true_p2p_velocity: Some(p2p),
    })
}

/// The release (ramp): positions read along the slope at `times`.
fn release_prediction(
    scene: &Scene,
    path: &Path,
    engine: EngineKind,
    times: &[f64],
    readings: Readings,
) -> Result<PointPrediction, JobError> {
    let spec = scene.release.as_ref().ok_or_else(|| {
        JobError::Engine(format!(
            "{}: no [release] section: procedure = \"release\" needs release.time and release.start",
            path.display()
        ))
    })?;
    let video = scene
        .instrument
        .as_ref()
        .and_then(|i| i.video.clone())
        .ok_or_else(|| no_instrument(path))?;
    let distance: Box<dyn Fn(f64) -> f64> = match engine {
        EngineKind::Rom => {
            let r = Release {
                tilt: scene.track.tilt,
                mu_k: scene.friction.mu_k,
                mu_s: scene.friction.mu_s,
                time: spec.time,
            };
            Box::new(move |t| r.distance(t))
        }
        EngineKind::ThreeD => super::engine::release_3d(scene, path)?,
    };
    let values = times
        .iter()
        .map(|&t| {
            let y = spec.start + distance(t);
            match readings {
                Readings::Instrument => video.read(y),
                Readings::Expected => y,
            }
        })
        .collect();
    Ok(PointPrediction {
        values,
        measured: None,
        true_mean_velocity: None,
        true_p2p_velocity: None,
    })
}
