//! The command-line front end: argument parsing (clap), progress (indicatif)
//! and output formatting. It holds no physics: every number comes from
//! [`crate::job`].

mod calibrate;
mod compare;
mod continuation;
mod control;
mod explain;
mod feedforward;
mod inspect;
mod modes;
mod poincare;
mod rom;
mod run;
mod scan;
mod select;
mod sweep;
mod validate;
mod view;

use crate::record::rerun_log::{Destination, RecordError};
use clap::{Parser, Subcommand};
use std::path::PathBuf;

/// Simulator for piezoelectric stick-slip steppers.
#[derive(Debug, Parser)]
#[command(name = "piezostep", version, about)]
pub struct Cli {
    /// What to run.
    #[command(subcommand)]
    pub command: Command,
}

/// Options shared by the commands that read a scene.
#[derive(Debug, clap::Args)]
pub struct SceneArgs {
    /// Scene file (TOML), e.g. scenes/tripod.toml.
    pub scene: PathBuf,
    /// Override a scene value, e.g. --set drive.frequency=250 (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub sets: Vec<String>,
    /// Output and progress options.
    #[command(flatten)]
    pub output: OutputArgs,
}

/// Where results go and what is printed, for every command that reads a
/// scene or an experiment.
#[derive(Debug, clap::Args)]
pub struct OutputArgs {
    /// Output directory [default: out/SCENE_NAME, or out/COMMAND/EXPERIMENT_NAME].
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Print only the JSON summary on stdout.
    #[arg(long)]
    pub json: bool,
    /// No progress bar or spinner.
    #[arg(long, short)]
    pub quiet: bool,
}

/// Where the Rerun recording of a run goes (`rom`, `run`).
#[derive(Debug, clap::Args)]
pub struct RecordArgs {
    /// Also stream the recording to a new local Rerun viewer (`rerun` on PATH).
    #[arg(long)]
    pub spawn: bool,
    /// Also stream the recording to a running viewer or server, e.g.
    /// rerun+http://127.0.0.1:9876/proxy.
    #[arg(long, value_name = "URL")]
    pub connect: Option<String>,
    /// Do not write OUT/SCENE_NAME.rrd.
    #[arg(long)]
    pub no_rrd: bool,
}

impl RecordArgs {
    /// The destinations: `dir/<name>.rrd` unless `--no-rrd`, plus the live ones.
    pub fn destination(&self, dir: &std::path::Path, name: &str) -> Destination {
        Destination {
            file: (!self.no_rrd).then(|| dir.join(format!("{name}.rrd"))),
            spawn: self.spawn,
            connect: self.connect.clone(),
        }
    }
}

/// `sweep` options.
#[derive(Debug, clap::Args)]
pub struct SweepArgs {
    /// Scene file, e.g. scenes/stage.toml.
    pub scene: PathBuf,
    /// A varied key: KEY=start:stop:count, KEY=a,b,c or KEY=±5% (repeatable;
    /// the grid is their product) [default: the scene's study.vary].
    #[arg(long = "vary", value_name = "KEY=SPEC")]
    pub varies: Vec<String>,
    /// Override a scene value at every point (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub sets: Vec<String>,
    /// rom, 3d or both [default: the scene's study.engine, else both].
    #[arg(long)]
    pub engine: Option<String>,
    /// Run only the I-th of N slices of the grid (1 ≤ I ≤ N).
    #[arg(long, value_name = "I/N")]
    pub shard: Option<String>,
    /// Worker threads [default: one per core].
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Output directory [default: out/SCENE_NAME/sweep].
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// No progress bar.
    #[arg(long, short)]
    pub quiet: bool,
}

/// Subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Run the reduced-order model of a scene: steady state, oscillation,
    /// Poincaré contraction, settling, sticking sets, sensitivity.
    Rom {
        /// Scene and output options.
        #[command(flatten)]
        args: SceneArgs,
        /// Recording options.
        #[command(flatten)]
        record: RecordArgs,
    },
    /// Sample the Poincaré maps of a scene and report X*, γ and γ*.
    Poincare {
        /// Scene and output options.
        #[command(flatten)]
        args: SceneArgs,
        /// Initial velocities per map [default: the scene's analysis.poincare_points].
        #[arg(long)]
        points: Option<usize>,
    },
    /// Run the 3-D engine (Rapier) on a scene and compare with its
    /// reduced-order model.
    Run {
        /// Scene and output options.
        #[command(flatten)]
        args: SceneArgs,
        /// Recording options.
        #[command(flatten)]
        record: RecordArgs,
        /// Log (CSV and recording) every N-th engine step [default: the
        /// scene's engine.log_every]; same as --set engine.log_every=N.
        #[arg(long, value_name = "N")]
        log_every: Option<usize>,
    },
    /// Sweep scene keys over a grid, in parallel, with ROM and/or 3-D
    /// results per point in OUT/sweep.csv (resumable; shardable).
    Sweep(SweepArgs),
    /// Run the 3-D engine and write a report against the reduced-order model
    /// (OUT/compare.md with its figure, OUT/compare.json).
    Compare(SceneArgs),
    /// Run the triangular position scan of a scene's `[scan]` section (drive
    /// reversed at ±scan.y_trans): overscan and settle cycles per reversal.
    Scan(SceneArgs),
    /// Compute a feedforward input (dc, inverse, inverse+friction, optimal)
    /// at the scene's DAC rate: a CSV that `input = "file"` plays, and a
    /// JSON summary with limits and predicted tracking.
    Feedforward(feedforward::FeedforwardArgs),
    /// Run the 3-D engine in dual mode (the scene's phase) and in single
    /// mode (φ = 0) and report the ratio of the stage-velocity oscillations.
    Modes(SceneArgs),
    /// Fit scene keys to an experiment's data (weighted least squares of the
    /// model's measured outputs): values with intervals, residuals in σ,
    /// correlations, identifiability; a calibrated scene and a report.
    Calibrate(calibrate::CalibrateArgs),
    /// Run every shipped experiment (experiments/*.toml) against the model
    /// variants, through the instrument chains: one report with residuals in σ.
    Validate(validate::ValidateArgs),
    /// Size and rank the candidate explanations of an experiment's measured
    /// number (its `[explain]` section): the size each needs, forward motion,
    /// the measured velocity's spectrum, what a lab would measure.
    Explain(explain::ExplainArgs),
    /// Choose among an experiment's model variants (its `[select]`) by
    /// leave-one-out prediction through the instrument chain, with AIC and
    /// BIC; each variant's prediction over a range with its band.
    Select(select::SelectArgs),
    /// Continue the periodic orbits of the reduced-order model in one scene
    /// key (pseudo-arclength on the period map): branches from rest and
    /// random starts, Floquet multipliers, stability, folds, period
    /// doublings, tori and the non-smooth (stick/event) bifurcations; CSV,
    /// JSON, a bifurcation diagram and a `.rrd`.
    Continue(continuation::ContinueArgs),
    /// Close the loop: hold a mean velocity by the drive amplitude (the
    /// nominal plant's inverse v̄ map plus PI on the measured velocity),
    /// the scene's sensor chain in the loop; the loop's step-map stability
    /// and the open-loop comparison (OUT/control/control.{json,csv,png}).
    Control(control::ControlArgs),
    /// Join the output directories of sweep shards into one sweep.
    Merge {
        /// Shard output directories (each with sweep.json and sweep.csv).
        #[arg(required = true)]
        shards: Vec<PathBuf>,
        /// Output directory for the merged sweep.
        #[arg(long)]
        out: PathBuf,
    },
    /// Open a recording (.rrd) in the Rerun viewer (`rerun` on PATH, from
    /// pip install rerun-sdk==0.36.3).
    View {
        /// Recording file, e.g. out/tripod/tripod.rrd.
        file: PathBuf,
    },
    /// Print the scene-key reference (Markdown, generated from the scene
    /// schema: every key, its type, default and meaning; docs/scene-keys.md).
    Keys,
    /// Print a URDF model's link/joint tree, masses and drivable joints.
    Inspect {
        /// URDF file, e.g. models/tripod_stepper.urdf.
        model: PathBuf,
    },
}

/// A failure with its exit code: 2 for unusable input, 1 for anything else.
#[derive(Debug)]
pub struct Failure {
    /// Process exit code.
    pub code: i32,
    /// Message for stderr.
    pub message: String,
}

impl From<crate::job::JobError> for Failure {
    fn from(e: crate::job::JobError) -> Self {
        use crate::job::JobError;
        let code = match e {
            JobError::InvalidScene(_)
            | JobError::Plan(_)
            | JobError::Waveform(_)
            | JobError::Urdf(_)
            | JobError::Build(_)
            | JobError::Engine(_) => 2,
            JobError::Integration(ref i) if i.is_input() => 2,
            _ => 1,
        };
        Failure {
            code,
            message: e.to_string(),
        }
    }
}

impl From<crate::scene::SceneError> for Failure {
    fn from(e: crate::scene::SceneError) -> Self {
        crate::job::JobError::from(e).into()
    }
}

impl From<crate::plan::PlanError> for Failure {
    fn from(e: crate::plan::PlanError) -> Self {
        crate::job::JobError::from(e).into()
    }
}

/// The scene of `args` (with its `--set`s, and `extra` after them) loaded,
/// validated and resolved into a plan.
fn load_plan(args: &SceneArgs, extra: &[String]) -> Result<crate::plan::Plan, Failure> {
    let mut sets = args.sets.clone();
    sets.extend(extra.iter().cloned());
    let scene = crate::scene::load_scene(&args.scene, &sets)?;
    Ok(crate::plan::Plan::resolve(&scene, &args.scene)?)
}

impl From<RecordError> for Failure {
    fn from(e: RecordError) -> Self {
        Failure {
            code: if e.is_input() { 2 } else { 1 },
            message: e.to_string(),
        }
    }
}

impl From<crate::study::StudyError> for Failure {
    fn from(e: crate::study::StudyError) -> Self {
        Failure {
            code: if e.is_input() { 2 } else { 1 },
            message: e.to_string(),
        }
    }
}

/// A failed write, naming the path (exit 1: not the input's fault).
fn write_failure(path: &std::path::Path, e: std::io::Error) -> Failure {
    Failure {
        code: 1,
        message: format!("cannot write {}: {e}", path.display()),
    }
}

/// Write `contents` to `path`, a failure naming the path.
fn write_file(path: &std::path::Path, contents: impl AsRef<[u8]>) -> Result<(), Failure> {
    std::fs::write(path, contents).map_err(|e| write_failure(path, e))
}

/// Create the directory `path` (and its parents), a failure naming it.
fn create_dir(path: &std::path::Path) -> Result<(), Failure> {
    std::fs::create_dir_all(path).map_err(|e| write_failure(path, e))
}

impl From<std::io::Error> for Failure {
    fn from(e: std::io::Error) -> Self {
        Failure {
            code: 1,
            message: format!("cannot write results: {e}"),
        }
    }
}

/// Run a parsed command line.
pub fn run(cli: Cli) -> Result<(), Failure> {
    match cli.command {
        Command::Rom { args, record } => rom::run(&args, &record),
        Command::Poincare { args, points } => poincare::run(&args, points),
        Command::Inspect { model } => inspect::run(&model),
        Command::Keys => {
            print!("{}", crate::scene::key_reference());
            Ok(())
        }
        Command::Run {
            args,
            record,
            log_every,
        } => run::run(&args, &record, log_every),
        Command::View { file } => view::run(&file),
        Command::Sweep(args) => sweep::run(args),
        Command::Merge { shards, out } => sweep::merge(&shards, &out),
        Command::Compare(args) => compare::run(&args),
        Command::Scan(args) => scan::run(&args),
        Command::Feedforward(args) => feedforward::run(&args),
        Command::Modes(args) => modes::run(&args),
        Command::Calibrate(args) => calibrate::run(&args),
        Command::Validate(args) => validate::run(&args),
        Command::Explain(args) => explain::run(&args),
        Command::Select(args) => select::run(&args),
        Command::Continue(args) => continuation::run(&args),
        Command::Control(args) => control::run(&args),
    }
}

/// A progress bar on stderr (hidden with `--quiet`, `--json` or no terminal).
fn progress_bar(args: &SceneArgs, len: u64) -> indicatif::ProgressBar {
    if args.output.quiet || args.output.json {
        return indicatif::ProgressBar::hidden();
    }
    let bar = indicatif::ProgressBar::new(len);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{spinner} {msg:<14} [{bar:30}] {pos}/{len} {elapsed}",
        )
        .expect("valid template")
        .progress_chars("=> "),
    );
    bar
}

/// A spinner with a message and the elapsed time on stderr (hidden when
/// `hidden` or without a terminal), for commands of unknown length.
fn spinner(hidden: bool, message: &str) -> indicatif::ProgressBar {
    if hidden {
        return indicatif::ProgressBar::hidden();
    }
    let bar = indicatif::ProgressBar::new_spinner();
    bar.set_style(
        indicatif::ProgressStyle::with_template("{spinner} {msg} {elapsed}")
            .expect("valid template"),
    );
    bar.set_message(message.to_string());
    bar.enable_steady_tick(std::time::Duration::from_millis(200));
    bar
}

/// The 3-D job of `plan`, with a progress bar.
fn run_3d_with_progress(
    args: &SceneArgs,
    plan: &crate::plan::Plan,
) -> Result<crate::job::engine::EngineReport, Failure> {
    let bar = progress_bar(args, 1000);
    bar.set_message("3-D engine");
    let report = crate::job::engine::run_3d(plan, |f| bar.set_position((f * 1000.0) as u64))
        .map_err(job_failure(&args.scene, plan))?;
    bar.finish_and_clear();
    Ok(report)
}

/// A job's failure on the file `file` (an experiment): the message names it.
fn in_file(file: &std::path::Path) -> impl Fn(crate::job::JobError) -> Failure + '_ {
    move |e| naming(file, Failure::from(e))
}

/// `f` with its message prefixed by `file` unless it names it already.
fn naming(file: &std::path::Path, mut f: Failure) -> Failure {
    let name = file.display().to_string();
    if !f.message.contains(&name) {
        f.message = format!("{name}: {}", f.message);
    }
    f
}

/// A job's failure on the scene at `scene`: the message names the file,
/// and a simulation or Poincaré failure of a release scene (one whose
/// experiment releases the device undriven on its track) says so.
fn job_failure<'a>(
    scene: &'a std::path::Path,
    plan: &'a crate::plan::Plan,
) -> impl Fn(crate::job::JobError) -> Failure + 'a {
    use crate::job::JobError;
    move |e| {
        let release =
            plan.release.is_some() && matches!(e, JobError::Poincare(_) | JobError::Integration(_));
        let mut f = naming(scene, Failure::from(e));
        if release {
            f.message += " — this is a release scene ([release]: its experiment releases the device \
                          undriven on its tilted track); `rom`, `poincare` and `run` analyse the driven steady state, \
                          which it may not have: run its experiment instead (`piezostep validate EXPERIMENT`, \
                          e.g. experiments/ramp.toml)";
        }
        f
    }
}

/// Output directory of a run, created.
fn output_dir(args: &SceneArgs, name: &str) -> Result<PathBuf, Failure> {
    let dir = args
        .output
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("out").join(name));
    create_dir(&dir)?;
    Ok(dir)
}

/// Format a velocity in mm/s.
fn mm_s(v: f64) -> String {
    format!("{:.6} mm/s", v * 1e3)
}
