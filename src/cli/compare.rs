//! `piezostep compare SCENE`: the 3-D run against the reduced-order model,
//! as a Markdown report with its figure and a JSON file.

use super::{output_dir, progress_bar, Failure, SceneArgs};
use crate::job::engine::run_3d;
use crate::scene::load_scene;
use crate::study::write_comparison;

pub(super) fn run(args: &SceneArgs) -> Result<(), Failure> {
    let scene = load_scene(&args.scene, &args.sets)?;
    let name = scene.display_name(&args.scene);
    let dir = output_dir(args, &name)?;
    let bar = progress_bar(args, 1000);
    bar.set_message("3-D engine");
    let report = run_3d(&scene, &args.scene, |f| {
        bar.set_position((f * 1000.0) as u64)
    })?;
    bar.finish_and_clear();
    let (md, c) = write_comparison(&report, &dir)?;
    if args.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&c).expect("comparison serializes")
        );
        return Ok(());
    }
    println!("piezostep compare — scene '{name}'");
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
