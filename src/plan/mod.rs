//! The junction between scene files and everything that runs: a [`Scene`]
//! (TOML + `--set`, validated) is resolved **once**, here, into typed plans
//! — the device plant as designed and as built, the drive, the voltage
//! inputs' recipe, the 3-D engine setup, the simulation and analysis
//! settings, the instrument — and nothing below this module sees a scene.
//!
//! Every scene key is read in one function of this module, so a reader
//! finds every effect of a key by searching for its name here:
//! [`device`] (mechanics, actuators, imperfections, tip modes),
//! [`drive`] (waveform and phase), [`inputs`] (feedforward and DAC),
//! [`engine`] (the `[engine]` section, gravity of the tilted track),
//! [`settings`] (simulation, analysis, sensitivity, scan, release),
//! [`ensemble`] (repeated runs).
//!
//! Jobs (`crate::job`) take a [`Plan`]; studies and the CLI, which edit
//! scenes (sweeps, calibration, dual/single mode, the reversed drive of a
//! scan), resolve each edited scene again.

pub mod device;
pub mod drive;
pub mod engine;
pub mod ensemble;
pub mod inputs;
pub mod settings;

pub use device::{Actuators, CouplingSource, DevicePlan, LawPlan, Mechanics, Plant, Playback};
pub use drive::DrivePlan;
pub use engine::{ActuatorPlan, EnginePlan};
pub use ensemble::{EnsembleMember, EnsemblePlan};
pub use inputs::InputPlan;
pub use settings::{AnalysisSettings, Perturbation, ReleasePlan, ScanSettings, SimulationSettings};

use crate::instrument::Instrument;
use crate::scene::{Scene, SceneError};
use crate::waveform::WaveformError;
use std::path::{Path, PathBuf};
use thiserror::Error;

/// Why a scene cannot be resolved into a plan.
#[derive(Debug, Error)]
pub enum PlanError {
    /// The scene (or a perturbed copy of it) is unusable.
    #[error(transparent)]
    Scene(#[from] SceneError),
    /// The waveform parameters are out of range.
    #[error("drive: {0}")]
    Waveform(#[from] WaveformError),
}

/// A scene resolved into what the models, the engine and the analysis
/// need, in SI units.
#[derive(Clone, Debug)]
pub struct Plan {
    /// The scene file, for messages and for files named relative to it.
    pub source: PathBuf,
    /// Name used for output files (`name`, else the file stem).
    pub name: String,
    /// The device: plant as designed and as built.
    pub device: DevicePlan,
    /// The drive waveform and the desired tip motion per signal.
    pub drive: DrivePlan,
    /// How voltage-driven tips get their voltages.
    pub inputs: InputPlan,
    /// The 3-D engine setup (`None` without an `[engine]` section).
    pub engine: Option<EnginePlan>,
    /// Integration settings of the reduced-order models.
    pub simulation: SimulationSettings,
    /// Poincaré, settling and sensitivity settings.
    pub analysis: AnalysisSettings,
    /// The measurement chain runs are seen through.
    pub instrument: Option<Instrument>,
    /// Position scanning (`[scan]`).
    pub scan: Option<ScanSettings>,
    /// The release procedure (`[release]`).
    pub release: Option<ReleasePlan>,
    /// Repeated runs with seeded starts and scatter (`[ensemble]`).
    pub ensemble: Option<EnsemblePlan>,
    /// Closed-loop control settings (`[control]`, defaults without one).
    pub control: crate::control::spec::ControlSpec,
}

impl Plan {
    /// Resolve a validated `scene` read from `path`.
    pub fn resolve(scene: &Scene, path: &Path) -> Result<Plan, PlanError> {
        Plan::resolve_with(scene, path, true)
    }

    /// Resolve for steady evaluations only (`steady_measured`, the lab
    /// predictions calibration and validation repeat): without the
    /// sensitivity study's perturbed plants, whose resolution (a scaled
    /// copy of the scene each, validated) is ~5 % of a calibration.
    pub fn resolve_steady(scene: &Scene, path: &Path) -> Result<Plan, PlanError> {
        Plan::resolve_with(scene, path, false)
    }

    fn resolve_with(scene: &Scene, path: &Path, sensitivity: bool) -> Result<Plan, PlanError> {
        let drive = drive::resolve(scene)?;
        let device = device::resolve(scene, path)?;
        Ok(Plan {
            source: path.to_path_buf(),
            name: scene.display_name(path),
            inputs: inputs::resolve(scene, path, &drive, &device),
            engine: engine::resolve(scene, path, &drive, &device),
            device,
            drive,
            simulation: settings::simulation(scene),
            analysis: settings::analysis(scene, path, sensitivity)?,
            instrument: scene.instrument.clone(),
            scan: settings::scan(scene),
            release: settings::release(scene),
            ensemble: ensemble::resolve(scene, path)?,
            control: scene.control.clone().unwrap_or_default(),
        })
    }

    /// Resolve `scene` after `edit` (e.g. dual → single mode, or the
    /// reversed drive of a scan), validating the edited scene.
    pub fn resolve_edited(
        scene: &Scene,
        path: &Path,
        edit: impl FnOnce(&mut Scene),
    ) -> Result<Plan, PlanError> {
        let mut edited = scene.clone();
        edit(&mut edited);
        edited.validate(path)?;
        Plan::resolve(&edited, path)
    }

    /// The plan of the same scene with the drive reversed (`drive.direction`
    /// negated): the return legs of a position scan.
    pub fn reversed(scene: &Scene, path: &Path) -> Result<Plan, PlanError> {
        Plan::resolve_edited(scene, path, |s| s.drive.direction = -s.drive.direction)
    }

    /// The plan of the same scene in single mode (`drive.phase = 0`: both
    /// actuators together).
    pub fn single_mode(scene: &Scene, path: &Path) -> Result<Plan, PlanError> {
        Plan::resolve_edited(scene, path, |s| s.drive.phase = 0.0)
    }

    /// The plan with model B's loads taken at a stage geometry: the centre
    /// of mass `com_height` m above the contacts, the stage moved `travel`
    /// m along y (see [`crate::rom::stage`]); `None` for the tripod and for
    /// a geometry at which model B does not hold (a stack unloaded:
    /// [`StageParams::geometry_holds`](crate::rom::stage::StageParams::geometry_holds)).
    /// The plant as built changes; the nominal one (what inputs are
    /// designed for) does not.
    pub fn at_stage_geometry(&self, com_height: f64, travel: f64) -> Option<Plan> {
        let mut plan = self.clone();
        let Mechanics::Stage(p) = &mut plan.device.built.mechanics else {
            return None;
        };
        p.com_height = com_height;
        p.travel = travel;
        p.geometry_holds().then_some(plan)
    }

    /// Drive period T, s.
    pub fn period(&self) -> f64 {
        self.drive.period()
    }

    /// Whether any tip is voltage-driven: the device's (`tripod.tip` /
    /// `stage.tip`) or one of the engine's actuators.
    pub fn voltage_driven(&self) -> bool {
        use crate::scene::TipMode;
        self.device.tip == TipMode::Voltage
            || self.engine.as_ref().is_some_and(|e| e.voltage_driven())
    }

    /// A file named in the scene, relative to the scene file.
    pub fn relative(path: &Path, file: &str) -> PathBuf {
        path.parent().unwrap_or(Path::new(".")).join(file)
    }
}
