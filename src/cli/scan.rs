//! `piezostep scan SCENE`: the triangular position scan of the scene's
//! `[scan]` section, with overscan and settling per reversal.

use super::{output_dir, Failure, SceneArgs};
use crate::job::run_scan;
use crate::plan::Plan;
use crate::scene::load_scene;
use crate::study::plot::{write_line_figure, Line, ENGINE_COLOUR, ROM_COLOUR};
use serde::Serialize;

#[derive(Serialize)]
struct ScanSummary<'a> {
    scene: String,
    y_trans: f64,
    legs: &'a [crate::analysis::scanning::ScanLeg],
    /// Mean over the reversals (legs after the first).
    mean_overscan_fraction: Option<f64>,
    /// Mean settle cycles over the reversals that settled.
    mean_settle_cycles: Option<f64>,
}

fn mean(values: impl Iterator<Item = f64>) -> Option<f64> {
    let v: Vec<f64> = values.collect();
    (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
}

pub(super) fn run(args: &SceneArgs) -> Result<(), Failure> {
    let scene = load_scene(&args.scene, &args.sets)?;
    let forward = Plan::resolve(&scene, &args.scene)?;
    let name = forward.name.clone();
    let scan = run_scan(&forward, &Plan::reversed(&scene, &args.scene)?)?;
    let dir = output_dir(args, &name)?;
    let mut w = csv::Writer::from_path(dir.join("scan.csv")).map_err(std::io::Error::other)?;
    w.write_record(["t", "y", "v", "direction"])
        .map_err(std::io::Error::other)?;
    for s in &scan.samples {
        w.write_record(s.iter().map(|x| format!("{x:e}")))
            .map_err(std::io::Error::other)?;
    }
    w.flush()?;
    let reversals = &scan.legs[1.min(scan.legs.len())..];
    let summary = ScanSummary {
        scene: name.clone(),
        y_trans: scan.y_trans,
        legs: &scan.legs,
        mean_overscan_fraction: mean(reversals.iter().map(|l| l.overscan_fraction)),
        mean_settle_cycles: mean(
            reversals
                .iter()
                .filter_map(|l| l.settle_cycles.map(|c| c as f64)),
        ),
    };
    let json = serde_json::to_string_pretty(&summary).expect("scan serializes");
    super::write_file(&dir.join("scan.json"), &json)?;
    figure(&scan, &name, &dir)?;
    if args.output.json {
        println!("{json}");
        return Ok(());
    }
    println!(
        "piezostep scan — scene '{name}', ±{:.1} µm, {} legs",
        scan.y_trans * 1e6,
        scan.legs.len()
    );
    for (i, l) in scan.legs.iter().enumerate() {
        println!(
            "  leg {} from t = {:.4} s, direction {:+}: overscan {:.3} µm ({:.2} % of the range), settled after {} cycles",
            i + 1,
            l.start,
            l.direction,
            l.overscan * 1e6,
            l.overscan_fraction * 100.0,
            l.settle_cycles.map_or("—".into(), |c| c.to_string())
        );
    }
    println!("  results in {}", dir.display());
    Ok(())
}

fn figure(
    scan: &crate::analysis::scanning::Scan,
    name: &str,
    dir: &std::path::Path,
) -> Result<(), Failure> {
    let t_end = scan.samples.last().map_or(0.0, |s| s[0]) * 1e3;
    let turning = |sign: f64| -> Line {
        let y = sign * scan.y_trans * 1e6;
        (
            if sign > 0.0 {
                "+y_trans".into()
            } else {
                "−y_trans".into()
            },
            RGBColor(150, 150, 150),
            vec![(0.0, y), (t_end, y)],
        )
    };
    let position: Line = (
        "position".into(),
        ENGINE_COLOUR,
        scan.samples
            .iter()
            .map(|s| (s[0] * 1e3, s[1] * 1e6))
            .collect(),
    );
    let velocity: Line = (
        "velocity".into(),
        ROM_COLOUR,
        scan.samples
            .iter()
            .map(|s| (s[0] * 1e3, s[2] * 1e3))
            .collect(),
    );
    write_line_figure(
        &dir.join("scan"),
        &format!("piezostep scan — {name}: triangular scan, reversing at ±y_trans"),
        &[
            (
                "t (ms)".into(),
                "position (µm)".into(),
                vec![position, turning(1.0), turning(-1.0)],
            ),
            ("t (ms)".into(), "velocity (mm/s)".into(), vec![velocity]),
        ],
    )?;
    Ok(())
}

use plotters::style::RGBColor;
