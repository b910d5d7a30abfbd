//! `piezostep compare SCENE`: the 3-D run against the reduced-order model,
//! as a Markdown report with its figure and a JSON file.

use super::{load_plan, output_dir, run_3d_with_progress, Failure, SceneArgs};
use crate::study::write_comparison;

pub(super) fn run(args: &SceneArgs) -> Result<(), Failure> {
    let plan = load_plan(args, &[])?;
    let name = plan.name.clone();
    let dir = output_dir(args, &name)?;
    let report = run_3d_with_progress(args, &plan)?;
    let (md, c) = write_comparison(&report, &dir)?;
    if args.output.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&c).expect("comparison serializes")
        );
        return Ok(());
    }
    println!("piezostep compare — scene '{name}'");
    if !report.summary.steady {
        println!(
            "  NOT STEADY: the 3-D run's last cycle is still a transient (raise engine.cycles)"
        );
    }
    for (k, v) in &c.keys {
        if let Some(r) = v.relative {
            println!("  {k:<26} 3-D vs ROM {:+.3} %", r * 100.0);
        }
    }
    println!(
        "  3-D only: yaw {:.2e} rad, lateral drift {:.3} µm, load imbalance {:.2} %",
        c.effects.yaw,
        c.effects.lateral_drift * 1e6,
        c.load_imbalance * 100.0
    );
    println!("  report {}", md.display());
    Ok(())
}
