//! An experiment's conditions as scenes: each point's `--set`s (and the
//! fitted values) applied to the experiment's scene, the model variant's
//! edit, validation, and resolution into a plan that
//! [`crate::job::lab::predict_point`] runs. Calibration and validation both
//! call [`predict`].

use crate::experiment::{EngineKind, Experiment};
use crate::job::lab::{predict_point, PointPrediction, Readings};
use crate::job::JobError;
use crate::plan::Plan;
use crate::scene::{load_scene, load_scene_rom, Scene};
use std::path::Path;

/// How a scene is changed before it runs (a model variant).
pub type SceneEdit<'a> = &'a (dyn Fn(&mut Scene) + Sync);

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
            // A ROM prediction never steps the 3-D engine: its step bounds
            // are not checked there.
            let mut scene = match engine {
                EngineKind::Rom => load_scene_rom(scene_path, &all)?,
                EngineKind::ThreeD => load_scene(scene_path, &all)?,
            };
            edit(&mut scene);
            match engine {
                EngineKind::Rom => scene.validate_rom(scene_path)?,
                EngineKind::ThreeD => scene.validate(scene_path)?,
            }
            let plan = Plan::resolve_steady(&scene, scene_path)?;
            predict_point(exp, i, &plan, engine, readings)
        })
        .collect()
}
