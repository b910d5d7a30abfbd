//! `piezostep explain EXPERIMENT`: size every candidate explanation of an
//! experiment's measured number and rank them.

use super::Failure;
use crate::experiment::Experiment;
use crate::study::explain::{explain, write_explanation, ExplainOptions};
use std::path::PathBuf;

/// Most points of `explain`'s first scan over a candidate.
pub const MAX_SCAN_POINTS: usize = 1000;
/// Most bisections of a bracket (2⁻⁶⁰ of the range is below f64's
/// resolution of any scanned key).
pub const MAX_REFINE: usize = 60;

/// `explain` options.
#[derive(Debug, clap::Args)]
pub struct ExplainArgs {
    /// Experiment file with an [explain] section, e.g. experiments/stage_modes.toml.
    pub experiment: PathBuf,
    /// Points of the first scan over each candidate's range.
    #[arg(long, default_value_t = 9)]
    pub scan_points: usize,
    /// Bisections of the bracket the scan finds.
    #[arg(long, default_value_t = 6)]
    pub refine: usize,
    /// Output and progress options.
    #[command(flatten)]
    pub output: super::OutputArgs,
}

pub(super) fn run(args: &ExplainArgs) -> Result<(), Failure> {
    let exp = Experiment::load(&args.experiment)?;
    // Ceilings checked before anything is allocated: each point is a
    // model evaluation per candidate (the shipped scan takes 9, 6).
    let counts = [
        ("--scan-points", args.scan_points, 2, MAX_SCAN_POINTS),
        ("--refine", args.refine, 0, MAX_REFINE),
    ];
    for (flag, n, lo, hi) in counts {
        if !(lo..=hi).contains(&n) {
            return Err(Failure {
                code: 2,
                message: format!("{flag} {n}: an integer from {lo} to {hi}"),
            });
        }
    }
    let opts = ExplainOptions {
        scan_points: args.scan_points,
        refine: args.refine,
    };
    let spinner = super::spinner(
        args.output.quiet || args.output.json,
        "sizing the candidates",
    );
    let x = explain(&exp, &opts).map_err(super::in_file(&args.experiment))?;
    spinner.finish_and_clear();
    let dir = args
        .output
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("out/explain").join(&exp.file.name));
    let written = write_explanation(&x, &dir)?;
    if args.output.json {
        println!("{}", std::fs::read_to_string(&written[0])?);
        return Ok(());
    }
    println!(
        "piezostep explain — {}: {} of \"{}\", measured {:.3} mm/s; no candidate: {:.3} (ideal chain), {:.3} (lab chain)",
        x.experiment,
        x.quantity,
        x.point,
        x.measured[0] * 1e3,
        x.baseline_ideal.value * 1e3,
        x.baseline_lab.value * 1e3
    );
    for (k, c) in x.candidates.iter().enumerate() {
        let size = c
            .size
            .map_or("not reached in range".to_string(), |s| format!("{s:.4e}"));
        let ratio = c.ratio.map_or("—".into(), |r| format!("{r:.2}"));
        let s = &c.point.spectrum;
        println!(
            "  {:>2}. {:<34} size {:<22} ×plausible {:<6} forward {:<3} odd/even/broad {:.0}/{:.0}/{:.0} %",
            k + 1,
            c.name,
            size,
            ratio,
            if c.forward_in_both { "yes" } else { "no" },
            100.0 * s.odd_harmonics,
            100.0 * s.even_harmonics,
            100.0 * s.broadband
        );
    }
    for p in &written {
        println!("  wrote {}", p.display());
    }
    Ok(())
}
