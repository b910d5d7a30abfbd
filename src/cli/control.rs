//! `piezostep control SCENE --velocity V`: a closed-loop velocity hold on
//! the reduced-order model, with the scene's instrument chain in the loop.

use super::{load_plan, mm_s, output_dir, Failure, SceneArgs};
use crate::control::closed_loop::LoopRecord;
use crate::job::control::{velocity_job, VelocityReport};
use crate::study::plot::{series_colour, write_line_figure};
use std::path::{Path, PathBuf};

/// `control` options.
#[derive(Debug, clap::Args)]
pub struct ControlArgs {
    /// Scene and output options.
    #[command(flatten)]
    pub scene: SceneArgs,
    /// Hold this mean velocity, m/s [default: the scene's control.velocity].
    #[arg(long, value_name = "M_PER_S", allow_negative_numbers = true)]
    pub velocity: Option<f64>,
    /// Closed-loop runs with sensor-noise seeds control.seed + 0 … N−1, in
    /// parallel.
    #[arg(long, value_name = "N", default_value_t = 1)]
    pub seeds: usize,
    /// Also find the integral gain at which the loop loses stability, from
    /// the step map and from simulation (a few hundred extra cycles per
    /// bisection step).
    #[arg(long)]
    pub critical_gain: bool,
}

pub(super) fn run(args: &ControlArgs) -> Result<(), Failure> {
    let plan = load_plan(&args.scene, &[])?;
    let Some(target) = args.velocity.or(plan.control.velocity) else {
        return Err(Failure {
            code: 2,
            message: format!(
                "{}: no target: give --velocity M_PER_S (or control.velocity in the scene)",
                args.scene.scene.display()
            ),
        });
    };
    if !(target.is_finite() && target != 0.0) {
        return Err(Failure {
            code: 2,
            message: format!("--velocity {target}: a finite, non-zero velocity in m/s is allowed"),
        });
    }
    if !(1..=1024).contains(&args.seeds) {
        return Err(Failure {
            code: 2,
            message: format!("--seeds {}: an integer 1 … 1024 is allowed", args.seeds),
        });
    }
    let dir = output_dir(&args.scene, &plan.name)?.join("control");
    super::create_dir(&dir)?;
    let spinner = super::spinner(args.scene.quiet || args.scene.json, "closed loop");
    let (report, record) = velocity_job(&plan, target, args.seeds, args.critical_gain, &|stage| {
        spinner.set_message(stage.to_string())
    })
    .map_err(super::job_failure(&args.scene.scene, &plan))?;
    spinner.finish_and_clear();
    let written = write_outputs(&dir, &report, &record)?;
    let json = serde_json::to_string_pretty(&report).expect("report serializes");
    if args.scene.json {
        println!("{json}");
        return Ok(());
    }
    print_summary(&report, &written);
    Ok(())
}

fn write_outputs(
    dir: &Path,
    report: &VelocityReport,
    record: &LoopRecord,
) -> Result<Vec<PathBuf>, Failure> {
    let json_path = dir.join("control.json");
    super::write_file(
        &json_path,
        serde_json::to_string_pretty(report).expect("report serializes"),
    )?;
    let csv_path = dir.join("control.csv");
    let mut w = csv::Writer::from_path(&csv_path).map_err(|e| Failure {
        code: 1,
        message: format!("cannot write {}: {e}", csv_path.display()),
    })?;
    let fail = |e: csv::Error| Failure {
        code: 1,
        message: format!("cannot write {}: {e}", csv_path.display()),
    };
    w.write_record([
        "cycle",
        "time_s",
        "true_position_m",
        "measured_position_m",
        "amplitude",
        "mode",
        "cycle_velocity_m_s",
    ])
    .map_err(fail)?;
    for c in &record.cycles {
        w.write_record([
            c.cycle.to_string(),
            c.time.to_string(),
            c.true_position.to_string(),
            c.measured_position.to_string(),
            c.amplitude.to_string(),
            serde_json::to_value(c.mode)
                .ok()
                .and_then(|v| v.as_str().map(String::from))
                .unwrap_or_default(),
            c.mean_velocity.to_string(),
        ])
        .map_err(fail)?;
    }
    w.flush()?;
    let t = |f: &dyn Fn(&crate::control::closed_loop::CycleRecord) -> f64| -> Vec<(f64, f64)> {
        record.cycles.iter().map(|c| (c.time, f(c))).collect()
    };
    let target = report.target_velocity;
    let end = record.cycles.last().map_or(0.0, |c| c.time);
    let panels = vec![
        (
            "time (s)".to_string(),
            "cycle mean velocity (mm/s)".to_string(),
            vec![
                (
                    "closed loop (true)".to_string(),
                    series_colour(0),
                    t(&|c| c.mean_velocity * 1e3),
                ),
                (
                    "command".to_string(),
                    series_colour(1),
                    vec![(0.0, target * 1e3), (end, target * 1e3)],
                ),
                (
                    "open loop (feedforward only)".to_string(),
                    series_colour(2),
                    vec![
                        (0.0, report.open_loop_velocity * 1e3),
                        (end, report.open_loop_velocity * 1e3),
                    ],
                ),
            ],
        ),
        (
            "time (s)".to_string(),
            "amplitude scale".to_string(),
            vec![("command".to_string(), series_colour(3), t(&|c| c.amplitude))],
        ),
    ];
    let mut written = vec![json_path, csv_path];
    written.extend(
        write_line_figure(
            &dir.join("control"),
            &format!(
                "{}: velocity control at {:.3} mm/s",
                report.scene,
                target * 1e3
            ),
            &panels,
        )
        .map_err(Failure::from)?,
    );
    Ok(written)
}

fn print_summary(r: &VelocityReport, written: &[PathBuf]) {
    println!(
        "piezostep control — {} (velocity, {} engine, {} chain, {} cycles)",
        r.scene, r.engine, r.chain, r.cycles
    );
    println!(
        "  command {}   closed loop {} ({:+.3} %)   open loop {} ({:+.2} %)",
        mm_s(r.target_velocity),
        mm_s(r.mean_velocity),
        100.0 * r.velocity_error,
        mm_s(r.open_loop_velocity),
        100.0 * r.open_loop_error
    );
    println!(
        "  feedforward amplitude {:.4}, final {:.4}; gains kp {} ki {}",
        r.feedforward_amplitude, r.final_amplitude, r.gains.kp, r.gains.ki
    );
    println!(
        "  step map: spectral radius {:.4}, observed decay {:.4} per cycle",
        r.stability.spectral_radius, r.stability.observed_decay
    );
    if let Some(g) = &r.critical_gain {
        println!(
            "  critical ki: step map {:.4} ({}, multiplier {:.3}{:+.3}i), simulation {:.4}{}",
            g.predicted_ki,
            g.crossing,
            g.multiplier[0],
            g.multiplier[1],
            g.simulated_ki,
            if g.simulated_period_two { " (period 2 above it)" } else { "" }
        );
    }
    if let Some(m) = r.velocity_error_max {
        println!("  {} seeds: largest |error| {:.3} %", r.seeds.len(), 100.0 * m);
    }
    for p in written {
        println!("  wrote {}", p.display());
    }
}
