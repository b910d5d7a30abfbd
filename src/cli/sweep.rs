//! `piezostep sweep` and `piezostep merge`.

use super::{Failure, SweepArgs};
use crate::scene::load_scene;
use crate::study::{merge_sweeps, run_sweep, EngineChoice, Shard, SweepOptions};
use std::path::{Path, PathBuf};

pub(super) fn run(a: SweepArgs) -> Result<(), Failure> {
    let scene = load_scene(&a.scene, &a.sets)?;
    let name = scene.display_name(&a.scene);
    // A study scene carries its sweep; --vary and --engine replace it.
    let study = scene.study.as_ref();
    let varies = if a.varies.is_empty() {
        study.map_or_else(Vec::new, |s| s.vary.clone())
    } else {
        a.varies
    };
    let engine = a
        .engine
        .or_else(|| study.map(|s| s.engine.clone()))
        .unwrap_or_else(|| "both".into());
    let opts = SweepOptions {
        engine: EngineChoice::parse(&engine)?,
        shard: a.shard.as_deref().map_or(Ok(Shard::ALL), Shard::parse)?,
        out: a
            .out
            .unwrap_or_else(|| PathBuf::from("out").join(&name).join("sweep")),
        threads: a.jobs.filter(|&n| n > 0),
        scene: a.scene,
        sets: a.sets,
        varies,
    };
    let bar = if a.quiet {
        indicatif::ProgressBar::hidden()
    } else {
        let bar = indicatif::ProgressBar::new(0);
        bar.set_style(
            indicatif::ProgressStyle::with_template(
                "{spinner} sweep [{bar:30}] {pos}/{len} points {elapsed} (eta {eta})",
            )
            .expect("valid template")
            .progress_chars("=> "),
        );
        bar
    };
    let outcome = run_sweep(&opts, |done, total| {
        bar.set_length(total as u64);
        bar.set_position(done as u64);
    })?;
    bar.finish_and_clear();
    let axes: Vec<String> = outcome
        .grid
        .axes
        .iter()
        .map(|a| format!("{} ({} values)", a.key, a.values.len()))
        .collect();
    println!(
        "piezostep sweep — scene '{name}', {} points over {}",
        outcome.grid.len(),
        axes.join(" × ")
    );
    if opts.shard != Shard::ALL {
        println!(
            "  shard {}/{}: {} points",
            opts.shard.index, opts.shard.count, outcome.shard_points
        );
    }
    println!(
        "  computed {}, resumed {}, failed {} (see the error column)",
        outcome.computed, outcome.resumed, outcome.failed
    );
    println!("  results in {}", outcome.csv.display());
    for p in &outcome.plots {
        println!("  plot {}", p.display());
    }
    Ok(())
}

pub(super) fn merge(shards: &[PathBuf], out: &Path) -> Result<(), Failure> {
    let m = merge_sweeps(shards, out)?;
    println!(
        "piezostep merge — {} shards, {} points in {}",
        shards.len(),
        m.points,
        m.csv.display()
    );
    for p in &m.plots {
        println!("  plot {}", p.display());
    }
    Ok(())
}
