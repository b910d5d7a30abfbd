//! `piezostep calibrate EXPERIMENT --fit KEY=LO:HI …`: weighted least
//! squares of the model's measured outputs against an experiment's data.

use super::Failure;
use crate::experiment::{EngineKind, Experiment};
use crate::job::lab::Readings;
use crate::study::calibrate::{
    calibrate, calibrated_scene, write_calibration, CalibrationOptions, FitKey, Global,
};
use crate::study::predict::predict;
use std::path::PathBuf;

/// `calibrate` options.
#[derive(Debug, clap::Args)]
pub struct CalibrateArgs {
    /// Experiment file, e.g. experiments/tripod_velocity.toml.
    pub experiment: PathBuf,
    /// A fitted scene key with its bounds, KEY=LO:HI (repeatable).
    #[arg(long = "fit", value_name = "KEY=LO:HI", required = true)]
    pub fits: Vec<String>,
    /// Engine the model runs in [default: the experiment's engine].
    #[arg(long, value_enum)]
    pub engine: Option<EngineKind>,
    /// Optimiser starts (run in parallel).
    #[arg(long, default_value_t = 4)]
    pub starts: usize,
    /// Nelder–Mead iterations per start.
    #[arg(long, default_value_t = 60)]
    pub iterations: u64,
    /// Global stage before the Nelder–Mead starts: `screen` (4 points per
    /// start: the box centre and Halton points) or `particle-swarm`
    /// (argmin's, seeded, then the screen).
    #[arg(long, value_enum, default_value = "screen")]
    pub global: GlobalArg,
    /// Particle swarm: particles.
    #[arg(long, default_value_t = 12)]
    pub particles: usize,
    /// Particle swarm: generations.
    #[arg(long, default_value_t = 15)]
    pub generations: u64,
    /// Particle swarm: seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Also compute each key's profile-likelihood interval (χ² minimised
    /// over the other keys); the report says which interval to use.
    #[arg(long)]
    pub profile: bool,
    /// Central-difference step of the Jacobian, as a fraction of each key's
    /// box (take ~0.02 for quantised outputs such as a measured p2p).
    #[arg(long, default_value_t = 1e-3)]
    pub jacobian_step: f64,
    /// Override a scene value at every point (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub sets: Vec<String>,
    /// With --engine rom: do not re-run the fitted point in 3-D.
    #[arg(long)]
    pub no_3d: bool,
    /// Also write the calibrated scene to this file (its `extends` made
    /// relative to it), e.g. scenes/lab/tripod.toml.
    #[arg(long, value_name = "FILE")]
    pub write_scene: Option<PathBuf>,
    /// Output and progress options.
    #[command(flatten)]
    pub output: super::OutputArgs,
}

/// `--global`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum GlobalArg {
    /// The screen of Halton points.
    Screen,
    /// Argmin's particle swarm, then the screen.
    ParticleSwarm,
}

impl From<crate::experiment::ExperimentError> for Failure {
    fn from(e: crate::experiment::ExperimentError) -> Self {
        Failure {
            code: 2,
            message: e.to_string(),
        }
    }
}

pub(super) fn run(args: &CalibrateArgs) -> Result<(), Failure> {
    let exp = Experiment::load(&args.experiment)?;
    let fits = args
        .fits
        .iter()
        .map(|f| FitKey::parse(f))
        .collect::<Result<Vec<_>, _>>()
        .map_err(|message| Failure { code: 2, message })?;
    let engine = args.engine.unwrap_or(exp.file.engine);
    // 1e-9 of the box still moves every fitted value (f64 resolves 2e-16
    // of it), so the finite differences exist.
    if !(args.jacobian_step >= 1e-9 && args.jacobian_step <= 0.25) {
        return Err(Failure {
            code: 2,
            message: format!(
                "--jacobian-step {:e}: a fraction of the box in [1e-9, 0.25]",
                args.jacobian_step
            ),
        });
    }
    // Ceilings before anything is allocated: 4 × starts points are
    // screened, each a model run per experiment point.
    for (flag, n, lo, hi) in [
        ("--starts", args.starts as u64, 1, 1000),
        ("--iterations", args.iterations, 1, 100_000),
        ("--particles", args.particles as u64, 2, 1000),
        ("--generations", args.generations, 1, 10_000),
    ] {
        if !(lo..=hi).contains(&n) {
            return Err(Failure {
                code: 2,
                message: format!("{flag} {n}: an integer from {lo} to {hi}"),
            });
        }
    }
    let opts = CalibrationOptions {
        fits,
        engine,
        starts: args.starts,
        iterations: args.iterations,
        sets: args.sets.clone(),
        jacobian_step: args.jacobian_step,
        global: match args.global {
            GlobalArg::Screen => Global::Screen,
            GlobalArg::ParticleSwarm => Global::ParticleSwarm {
                particles: args.particles,
                generations: args.generations,
                seed: args.seed,
            },
        },
        profile: args.profile,
    };
    let spinner = super::spinner(args.output.quiet || args.output.json, "calibrating");
    let cal = calibrate(&exp, &opts).map_err(super::in_file(&args.experiment))?;
    let dir = args
        .output
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("out/calibrate").join(&exp.file.name));
    // Written before the 3-D re-run, so a failure there keeps the fit.
    let mut written = write_calibration(&exp, &cal, &dir, None)?;
    let rerun = if engine == EngineKind::Rom && !args.no_3d {
        spinner.set_message("fitted point in 3-D");
        let r = rerun_in_3d(&exp, &opts, &cal)?;
        written = write_calibration(&exp, &cal, &dir, Some(&r))?;
        Some(r)
    } else {
        None
    };
    spinner.finish_and_clear();
    if let Some(file) = &args.write_scene {
        let parent = file
            .parent()
            .filter(|p| !p.as_os_str().is_empty())
            .unwrap_or(std::path::Path::new("."));
        super::write_file(file, calibrated_scene(&exp, &cal, parent)?)?;
        written.push(file.clone());
    }
    if args.output.json {
        let text = std::fs::read_to_string(&written[0])?;
        println!("{text}");
        return Ok(());
    }
    println!(
        "piezostep calibrate — {} ({} data, {} keys, {} evaluations, {:.1} s)",
        exp.file.name,
        cal.residuals.len(),
        cal.fitted.len(),
        cal.evaluations,
        cal.wall_time
    );
    for f in &cal.fitted {
        let ci = f.interval.map_or("not identifiable".into(), |[a, b]| {
            format!("95 % [{a:.5e}, {b:.5e}]")
        });
        println!(
            "  {:<34} {:.6e}  {ci}{}",
            f.key,
            f.value,
            if f.at_bound { "  AT A BOUND" } else { "" }
        );
    }
    println!("  χ² = {:.3} for {} dof", cal.chi2, cal.dof);
    let worst = cal
        .residuals
        .iter()
        .map(|r| r.residual_sigma.abs())
        .fold(0.0, f64::max);
    println!("  largest |residual| {worst:.2} σ");
    for d in cal.directions.iter().filter(|d| !d.identifiable) {
        println!(
            "  not identifiable: singular value {:.3e} along {:?}",
            d.singular_value, d.combination
        );
    }
    if let Some(r) = &rerun {
        let worst = r
            .iter()
            .map(|(_, a, b)| ((b - a) / a.abs().max(f64::MIN_POSITIVE)).abs())
            .fold(0.0, f64::max);
        println!(
            "  fitted point in 3-D: largest relative difference from the ROM {:.2} %",
            100.0 * worst
        );
    }
    for p in &written {
        println!("  wrote {}", p.display());
    }
    Ok(())
}

/// The fitted point's predictions in the ROM and in 3-D, per datum.
fn rerun_in_3d(
    exp: &Experiment,
    opts: &CalibrationOptions,
    cal: &crate::study::calibrate::Calibration,
) -> Result<Vec<(String, f64, f64)>, Failure> {
    let values: Vec<f64> = cal.fitted.iter().map(|f| f.value).collect();
    let sets = crate::study::calibrate::fitted_sets(exp, opts, &values)?;
    let d3 = predict(
        exp,
        EngineKind::ThreeD,
        &exp.scene_path,
        &sets,
        &|_| {},
        Readings::Instrument,
    )?;
    let values: Vec<f64> = d3.into_iter().flat_map(|p| p.values).collect();
    Ok(cal
        .residuals
        .iter()
        .zip(values)
        .map(|(r, v)| (r.label.clone(), r.model, v))
        .collect())
}
