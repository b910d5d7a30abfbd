//! `piezostep continue SCENE --vary KEY=LO:HI`: the periodic orbits of
//! the reduced-order model followed in one key, with stability and
//! bifurcations.

use super::{Failure, RecordArgs, SceneArgs};
use crate::analysis::continuation::ContinuationOptions;
use crate::study::continuation::{continue_scene, report, write_report, ContinueOptions};

/// Most points a branch may have (`--max-points`).
pub const MAX_POINTS: usize = 10_000;
/// Most random starts per start value (`--starts`).
pub const MAX_STARTS: usize = 1000;
/// Highest period followed (`--max-period`).
pub const MAX_PERIOD: usize = 64;

/// Values of the key branches start at without `--at`: LO, HI and
/// evenly between. The lab tripod's coexisting orbits include islands
/// about 1 µm of amplitude wide (110–125 µm): three start values (LO, the
/// middle, HI) found 3 of its branches, seventeen (10 µm apart) found 10.
pub const DEFAULT_STARTS_AT: usize = 9;

/// Branches, and bifurcations, listed on stdout (all are in the JSON).
const SUMMARY_BIFURCATIONS: usize = 16;

/// `continue` options.
#[derive(Debug, clap::Args)]
pub struct ContinueArgs {
    /// Scene and output options.
    #[command(flatten)]
    pub args: SceneArgs,
    /// The key continued and its range, e.g. drive.amplitude=100e-6:260e-6.
    #[arg(long, value_name = "KEY=LO:HI")]
    pub vary: String,
    /// Largest step in the key, in its units [default: (HI − LO)/50].
    #[arg(long)]
    pub step: Option<f64>,
    /// Random starts per start value, besides the one from rest.
    #[arg(long, default_value_t = 4)]
    pub starts: usize,
    /// A value of the key to start branches at (repeatable) [default: nine
    /// values, LO to HI evenly].
    #[arg(long = "at", value_name = "VALUE")]
    pub at: Vec<f64>,
    /// Seed of the random starts.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Most points per branch.
    #[arg(long, default_value_t = 400)]
    pub max_points: usize,
    /// Highest period (in drive periods) a start settles into or a period
    /// doubling is switched to.
    #[arg(long, default_value_t = 8)]
    pub max_period: usize,
    /// Recording options.
    #[command(flatten)]
    pub record: RecordArgs,
}

fn refuse(message: String) -> Failure {
    Failure { code: 2, message }
}

/// `KEY=LO:HI` split and checked.
fn parse_vary(arg: &str) -> Result<(String, f64, f64), Failure> {
    let bad = |why: &str| {
        refuse(format!("--vary {arg}: {why}; expected KEY=LO:HI with finite LO < HI, e.g. drive.amplitude=100e-6:260e-6"))
    };
    let (key, range) = arg.split_once('=').ok_or_else(|| bad("no '='"))?;
    let (lo, hi) = range
        .split_once(':')
        .ok_or_else(|| bad("no ':' in the range"))?;
    let number = |s: &str| s.trim().parse::<f64>().ok().filter(|v| v.is_finite());
    let (Some(lo), Some(hi)) = (number(lo), number(hi)) else {
        return Err(bad("LO and HI must be finite numbers"));
    };
    if lo >= hi {
        return Err(bad("LO must be below HI"));
    }
    Ok((key.trim().to_string(), lo, hi))
}

pub(super) fn run(c: &ContinueArgs) -> Result<(), Failure> {
    let args = &c.args;
    let (key, lo, hi) = parse_vary(&c.vary)?;
    let counts = [
        ("--starts", c.starts, 0, MAX_STARTS),
        ("--max-points", c.max_points, 2, MAX_POINTS),
        ("--max-period", c.max_period, 1, MAX_PERIOD),
    ];
    for (flag, n, min, max) in counts {
        if !(min..=max).contains(&n) {
            return Err(refuse(format!(
                "{flag} {n}: an integer from {min} to {max}"
            )));
        }
    }
    let step = c.step.unwrap_or((hi - lo) / 50.0);
    if !(step.is_finite() && step >= (hi - lo) * 1e-6 && step <= hi - lo) {
        return Err(refuse(format!(
            "--step {step}: a step from (HI − LO)·1e-6 = {} to HI − LO = {} in the key's units",
            (hi - lo) * 1e-6,
            hi - lo
        )));
    }
    let at = if c.at.is_empty() {
        (0..DEFAULT_STARTS_AT)
            .map(|k| (lo + (hi - lo) * k as f64 / (DEFAULT_STARTS_AT - 1) as f64).min(hi))
            .collect()
    } else {
        c.at.clone()
    };
    if let Some(v) = at.iter().find(|v| !(lo..=hi).contains(*v)) {
        return Err(refuse(format!(
            "--at {v}: a value within the range {lo} … {hi}"
        )));
    }
    let scene = crate::scene::load_scene_rom(&args.scene, &args.sets)?;
    let in_scene = |f: Failure| super::naming(&args.scene, f);
    match scene.numeric_value(&key) {
        Err(why) => {
            return Err(in_scene(refuse(format!(
                "--vary {key}: {why}; a numeric scene key is needed (see `piezostep keys`)"
            ))))
        }
        Ok(_) if scene.is_integer_key(&key) => {
            return Err(in_scene(refuse(format!(
                "--vary {key}: an integer key (a count, a seed) cannot be continued; a real-valued key is needed"
            ))))
        }
        Ok(_) => {}
    }
    let plan = crate::plan::Plan::resolve_steady(&scene, &args.scene)?;
    let opts = ContinueOptions {
        key: key.clone(),
        continuation: ContinuationOptions {
            range: (lo, hi),
            step,
            max_points: c.max_points,
            tolerance: 0.1 * plan.simulation.steady_tolerance,
            max_period: c.max_period,
            max_cycles: plan.simulation.max_cycles,
        },
        at,
        random_starts: c.starts,
        seed: c.seed,
    };
    // Both ends must be scenes the model accepts (exit 2 naming the key).
    let family_check =
        crate::study::continuation::SceneFamily::new(scene.clone(), &args.scene, &key, lo)
            .and_then(|f| f.scene_at(hi).map(|_| ()));
    family_check.map_err(|e| super::naming(&args.scene, e.into()))?;
    let spinner = super::spinner(args.output.quiet || args.output.json, "continuing");
    let points = std::sync::atomic::AtomicUsize::new(0);
    let tick = || {
        let n = points.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
        spinner.set_message(format!("continuing: {n} points"));
    };
    let (diagram, unsettled) = continue_scene(scene, &args.scene, &opts, &tick)
        .map_err(super::job_failure(&args.scene, &plan))?;
    spinner.finish_and_clear();
    let r = report(&diagram, &opts, unsettled);
    let dir = args.output.out.clone().unwrap_or_else(|| {
        std::path::PathBuf::from("out")
            .join(&plan.name)
            .join("continue")
    });
    super::create_dir(&dir)?;
    let title = format!("{}: periodic orbits in {key}", plan.name);
    let mut files = write_report(&r, &title, &dir)?;
    let dest = c.record.destination(&dir, "continuation");
    if let Some(rec) = crate::record::rerun_log::open(
        &dest,
        &plan.name,
        crate::record::rerun_log::layout::diagram_layout(),
    )? {
        crate::record::rerun_log::log_diagram(&rec, &diagram, &key, &title)?;
        crate::record::rerun_log::close(rec)?;
        files.extend(dest.file);
    }
    if args.output.json {
        println!(
            "{}",
            std::fs::read_to_string(dir.join("continuation.json"))?
        );
        return Ok(());
    }
    println!(
        "piezostep continue — scene '{}', {key} from {lo} to {hi} (step ≤ {step})",
        plan.name
    );
    for (k, b) in r.branches.iter().enumerate().take(SUMMARY_BIFURCATIONS) {
        let stable = b.points.iter().filter(|p| p.stable).count();
        let (vmin, vmax) = b
            .points
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, z), p| {
                (a.min(p.mean_velocity), z.max(p.mean_velocity))
            });
        let (xmin, xmax) = b
            .points
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, z), p| {
                (a.min(p.value), z.max(p.value))
            });
        println!(
            "  branch {k}: period {}, {} points ({stable} stable), {key} {xmin:.6e} … {xmax:.6e}, v̄ {:.3} … {:.3} mm/s — {}",
            b.period,
            b.points.len(),
            vmin * 1e3,
            vmax * 1e3,
            b.origin
        );
    }
    if r.branches.len() > SUMMARY_BIFURCATIONS {
        println!(
            "  … and {} more branches in continuation.json",
            r.branches.len() - SUMMARY_BIFURCATIONS
        );
    }
    // One screen: the first SUMMARY_BIFURCATIONS, the rest in the JSON.
    for b in r.bifurcations.iter().take(SUMMARY_BIFURCATIONS) {
        println!(
            "  {:<16} at {key} = {:.6e} on branch {}{}",
            format!("{:?}", b.kind),
            b.value,
            b.branch,
            if b.nonsmooth { " (non-smooth)" } else { "" }
        );
    }
    if r.bifurcations.len() > SUMMARY_BIFURCATIONS {
        println!(
            "  … and {} more bifurcations in continuation.json",
            r.bifurcations.len() - SUMMARY_BIFURCATIONS
        );
    }
    if !r.unsettled_starts.is_empty() {
        println!(
            "  {} starts did not settle within {} cycles: {}",
            r.unsettled_starts.len(),
            opts.continuation.max_cycles,
            r.unsettled_starts.join("; ")
        );
    }
    for f in files {
        println!("  wrote {}", f.display());
    }
    Ok(())
}
