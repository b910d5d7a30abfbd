//! `piezostep poincare SCENE`: sample the Poincaré maps, report X*, γ, γ*.

use super::{load_plan, mm_s, output_dir, progress_bar, Failure, SceneArgs};
use crate::job::{device, maps, steady_metrics};
use crate::record::{write_poincare, MapSummary};
use serde::Serialize;

#[derive(Serialize)]
struct PoincareSummary {
    fixed_point: f64,
    contraction: f64,
    contraction_worst: f64,
    region: [f64; 2],
    points: usize,
    maps: Vec<MapSummary>,
}

pub(super) fn run(args: &SceneArgs, points: Option<usize>) -> Result<(), Failure> {
    let plan = load_plan(args, &[])?;
    let points = points.unwrap_or(plan.analysis.poincare_points);
    if points < 3 {
        return Err(Failure {
            code: 2,
            message: format!("--points {points}: at least 3 points are needed"),
        });
    }
    let name = plan.name.clone();
    let bar = progress_bar(args, plan.analysis.poincare_shifts as u64);
    bar.set_message("poincare");
    let failed = super::job_failure(&args.scene, &plan);
    let (device, _) = device(&plan).map_err(&failed)?;
    // Only the steady cycle is needed (no settling): shooting reaches it
    // for voltage-driven tips; prescribed tips run from rest either way.
    let (steady, _) = steady_metrics(
        &device,
        &plan.simulation,
        crate::analysis::Approach::Shooting,
    )
    .map_err(&failed)?;
    let (maps, region) = maps(&device, &plan, &steady, points, || bar.inc(1)).map_err(&failed)?;
    bar.finish_and_clear();
    let dir = output_dir(args, &name)?;
    write_poincare(&dir.join("poincare.csv"), &maps)?;
    let summary = PoincareSummary {
        fixed_point: maps[0].fixed_point,
        contraction: maps[0].contraction,
        contraction_worst: maps.iter().map(|m| m.contraction).fold(0.0, f64::max),
        region: [region.0, region.1],
        points,
        maps: maps
            .iter()
            .map(|m| MapSummary {
                offset: m.offset,
                fixed_point: m.fixed_point,
                contraction: m.contraction,
            })
            .collect(),
    };
    let json = serde_json::to_string_pretty(&summary).expect("summary serializes");
    super::write_file(&dir.join("poincare.json"), &json)?;
    if args.output.json {
        println!("{json}");
    } else {
        println!(
            "piezostep poincare — scene '{name}', {points} points on [{}, {}]",
            mm_s(region.0),
            mm_s(region.1)
        );
        println!("  fixed point X*  {}", mm_s(summary.fixed_point));
        println!("  contraction γ   {:.4}", summary.contraction);
        println!(
            "  worst γ*        {:.4} over {} offsets",
            summary.contraction_worst,
            maps.len()
        );
        println!("  map samples in  {}", dir.join("poincare.csv").display());
    }
    Ok(())
}
