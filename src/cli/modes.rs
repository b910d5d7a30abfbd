//! `piezostep modes SCENE`: dual against single mode in the 3-D engine.

use super::{mm_s, output_dir, progress_bar, Failure, SceneArgs};
use crate::job::modes::run_modes;
use crate::plan::Plan;
use crate::scene::load_scene;

pub(super) fn run(args: &SceneArgs) -> Result<(), Failure> {
    let scene = load_scene(&args.scene, &args.sets)?;
    let dual = Plan::resolve(&scene, &args.scene)?;
    let single = Plan::single_mode(&scene, &args.scene)?;
    let name = dual.name.clone();
    let dir = output_dir(args, &name)?;
    let bar = progress_bar(args, 1000);
    bar.set_message("dual, single");
    let report = run_modes(&dual, &single, |f| bar.set_position((f * 1000.0) as u64))?;
    bar.finish_and_clear();
    let s = &report.summary;
    let text = serde_json::to_string_pretty(s).expect("summary serializes");
    let json = dir.join("modes.json");
    super::write_file(&json, &text)?;
    if args.output.json {
        println!("{text}");
        return Ok(());
    }
    println!("piezostep modes — scene '{name}' (3-D engine)");
    for (label, m) in [("dual", &s.dual), ("single", &s.single)] {
        let rom = |v: Option<f64>| v.map_or(String::new(), |v| format!(" (model B {})", mm_s(v)));
        println!(
            "  {label:<7} φ = {:.3}  mean {}{}  p2p {}{}{}",
            m.phase,
            mm_s(m.mean_velocity),
            rom(m.rom_mean_velocity),
            mm_s(m.p2p_velocity),
            rom(m.rom_p2p_velocity),
            if m.steady {
                ""
            } else {
                "  NOT STEADY (raise engine.cycles)"
            }
        );
    }
    println!("  p2p ratio dual/single: {:.4} (3-D)", s.p2p_ratio);
    if let Some(r) = s.rom_p2p_ratio {
        println!("                         {r:.4} (model B, the same tips)");
    }
    println!("  summary {}", json.display());
    Ok(())
}
