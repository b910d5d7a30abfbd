//! `piezostep validate`: every experiment against every model variant.

use super::Failure;
use crate::experiment::Experiment;
use crate::study::validate::{validate, write_validation};
use std::path::PathBuf;

/// `validate` options.
#[derive(Debug, clap::Args)]
pub struct ValidateArgs {
    /// Experiment files [default: every experiments/*.toml].
    pub experiments: Vec<PathBuf>,
    /// Output directory.
    #[arg(long, default_value = "out/validate")]
    pub out: PathBuf,
    /// Leave the 3-D engine variant out (minutes → seconds).
    #[arg(long)]
    pub skip_3d: bool,
    /// Print only the JSON report.
    #[arg(long)]
    pub json: bool,
    /// No progress spinner.
    #[arg(long, short)]
    pub quiet: bool,
}

pub(super) fn run(args: &ValidateArgs) -> Result<(), Failure> {
    let files = if args.experiments.is_empty() {
        let mut found: Vec<PathBuf> = std::fs::read_dir("experiments")
            .map_err(|e| Failure {
                code: 2,
                message: format!(
                    "experiments/: {e} (run from the repository root or name the experiment files)"
                ),
            })?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x == "toml"))
            .collect();
        found.sort();
        found
    } else {
        args.experiments.clone()
    };
    let experiments = files
        .iter()
        .map(|f| Experiment::load(f))
        .collect::<Result<Vec<_>, _>>()?;
    let spinner = super::spinner(args.quiet || args.json, "validating");
    let reports = validate(&experiments, args.skip_3d);
    spinner.finish_and_clear();
    let written = write_validation(&reports, &args.out)?;
    if args.json {
        println!("{}", std::fs::read_to_string(&written[0])?);
        return Ok(());
    }
    println!("piezostep validate — {} experiments", reports.len());
    for r in &reports {
        println!("  {} ({} data)", r.name, r.data.len());
        for v in &r.variants {
            match &v.error {
                Some(e) => println!("    {:<26} failed: {e}", v.label),
                None => println!(
                    "    {:<26} χ² {:>10.2}  worst {:+.1} σ",
                    v.label,
                    v.chi2,
                    v.residual_sigma
                        .iter()
                        .cloned()
                        .fold(0.0f64, |a, b| if b.abs() > a.abs() { b } else { a })
                ),
            }
        }
    }
    for p in &written {
        println!("  wrote {}", p.display());
    }
    Ok(())
}
