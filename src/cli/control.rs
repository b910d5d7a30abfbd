//! `piezostep control SCENE (--velocity V | --position Y)`: a closed-loop
//! velocity hold or move on the reduced-order model, with the scene's
//! instrument chain in the loop.

use super::{load_plan, mm_s, output_dir, Failure, RecordArgs, SceneArgs};
use crate::control::closed_loop::LoopRecord;
use crate::control::Mode;
use crate::job::control::{
    position_job, robustness_job, velocity_job, LoopEngine, PositionReport, VelocityReport,
    ROBUSTNESS_ROWS,
};
use crate::record::rerun_log::{self, control::Target, layout};
use crate::study::plot::{series_colour, write_line_figure};
use std::path::{Path, PathBuf};

/// `control` options.
#[derive(Debug, clap::Args)]
pub struct ControlArgs {
    /// Scene and output options.
    #[command(flatten)]
    pub scene: SceneArgs,
    /// Recording options (OUT/control/control.rrd).
    #[command(flatten)]
    pub record: RecordArgs,
    /// Hold this mean velocity, m/s [default: the scene's control.velocity].
    #[arg(
        long,
        value_name = "M_PER_S",
        allow_negative_numbers = true,
        conflicts_with = "position"
    )]
    pub velocity: Option<f64>,
    /// Move to this position, m from the start [default: the scene's
    /// control.position].
    #[arg(long, value_name = "M", allow_negative_numbers = true)]
    pub position: Option<f64>,
    /// Target window for --position, ± m [default: the scene's
    /// control.window].
    #[arg(long, value_name = "M")]
    pub window: Option<f64>,
    /// Closed-loop runs with sensor-noise seeds control.seed + 0 … N−1, in
    /// parallel.
    #[arg(long, value_name = "N", default_value_t = 1)]
    pub seeds: usize,
    /// The model the loop drives: rom or 3d (the 3-D engine; the maps,
    /// the feedforward and the step map stay the ROM's).
    #[arg(long, default_value = "rom")]
    pub engine: String,
    /// Also find the integral gain at which the loop loses stability, from
    /// the step map and from simulation (a few hundred extra cycles per
    /// bisection step).
    #[arg(long)]
    pub critical_gain: bool,
    /// Run the command again on every plant error of the robustness table
    /// (actuator frequency ±5 %, gain ±10 %, μ_k ±20 %, mass ±20 %, tilt
    /// ±2°, the command reversed) and write OUT/control/robustness.{json,csv}.
    #[arg(long)]
    pub robustness: bool,
}

pub(super) fn run(args: &ControlArgs) -> Result<(), Failure> {
    let plan = load_plan(&args.scene, &[])?;
    let bad = |message: String| Failure { code: 2, message };
    if !(1..=1024).contains(&args.seeds) {
        return Err(bad(format!(
            "--seeds {}: an integer 1 … 1024 is allowed",
            args.seeds
        )));
    }
    let engine = match args.engine.as_str() {
        "rom" => LoopEngine::Rom,
        "3d" => LoopEngine::ThreeD,
        other => return Err(bad(format!("--engine {other}: allowed are rom and 3d"))),
    };
    let dir = output_dir(&args.scene, &plan.name)?.join("control");
    let spinner = super::spinner(
        args.scene.output.quiet || args.scene.output.json,
        "closed loop",
    );
    let stage = |s: &str| spinner.set_message(s.to_string());
    let failure = super::job_failure(&args.scene.scene, &plan);
    let position = args.position.or(if args.velocity.is_some() {
        None
    } else {
        plan.control.position
    });
    if let Some(target) = position {
        let window = args.window.unwrap_or(plan.control.window);
        if !target.is_finite() {
            return Err(bad(format!(
                "--position {target}: a finite position in m is allowed"
            )));
        }
        if !(window.is_finite() && window > 0.0) {
            return Err(bad(format!(
                "--window {window}: a finite window > 0 m is allowed"
            )));
        }
        if args.robustness {
            spinner.finish_and_clear();
            return robustness(args, &dir, target, window, true, engine);
        }
        let job =
            position_job(&plan, target, window, args.seeds, engine, &stage).map_err(failure)?;
        spinner.finish_and_clear();
        return finish(
            args,
            &dir,
            job,
            Target::Position(target),
            position_figure,
            print_position,
        );
    }
    let Some(target) = args.velocity.or(plan.control.velocity) else {
        return Err(bad(format!(
            "{}: no target: give --velocity M_PER_S or --position M (or control.velocity / control.position in the scene)",
            args.scene.scene.display()
        )));
    };
    if !(target.is_finite() && target != 0.0) {
        return Err(bad(format!(
            "--velocity {target}: a finite, non-zero velocity in m/s is allowed"
        )));
    }
    if args.robustness {
        spinner.finish_and_clear();
        return robustness(args, &dir, target, 0.0, false, engine);
    }
    let job = velocity_job(
        &plan,
        target,
        args.seeds,
        args.critical_gain,
        engine,
        &stage,
    )
    .map_err(failure)?;
    spinner.finish_and_clear();
    finish(
        args,
        &dir,
        job,
        Target::Velocity(target),
        velocity_figure,
        print_summary,
    )
}

/// Write a job's report, table, figure and recording into `dir`, then
/// print the JSON (`--json`) or the summary.
fn finish<R: serde::Serialize>(
    args: &ControlArgs,
    dir: &Path,
    (report, record): (R, LoopRecord),
    target: Target,
    figure: impl FnOnce(&Path, &R, &LoopRecord) -> Result<Vec<PathBuf>, Failure>,
    print: impl FnOnce(&R, &[PathBuf]),
) -> Result<(), Failure> {
    super::create_dir(dir)?;
    let json = serde_json::to_string_pretty(&report).expect("report serializes");
    let mut written = write_common(dir, &json, &record)?;
    written.extend(figure(dir, &report, &record)?);
    let destination = args.record.destination(dir, "control");
    let layout = layout::control_layout(matches!(target, Target::Position(_)));
    if let Some(rec) = rerun_log::open(&destination, "control", layout)? {
        let summary = format!("# piezostep control\n\n```json\n{json}\n```\n");
        rerun_log::log_control(&rec, &record, target, &summary)?;
        rerun_log::close(rec)?;
        written.extend(destination.file);
    }
    if args.scene.output.json {
        println!("{json}");
    } else {
        print(&report, &written);
    }
    Ok(())
}

/// control.json and control.csv (one row per interval).
fn write_common(dir: &Path, json: &str, record: &LoopRecord) -> Result<Vec<PathBuf>, Failure> {
    let json_path = dir.join("control.json");
    super::write_file(&json_path, json)?;
    let csv_path = dir.join("control.csv");
    let fail = |e: csv::Error| Failure {
        code: 1,
        message: format!("cannot write {}: {e}", csv_path.display()),
    };
    let mut w = csv::Writer::from_path(&csv_path).map_err(fail)?;
    w.write_record([
        "interval",
        "t",
        "duration_s",
        "true_position_m",
        "measured_position_m",
        "amplitude",
        "offset_m",
        "mode",
        "interval_velocity_m_s",
    ])
    .map_err(fail)?;
    for c in &record.cycles {
        w.write_record([
            c.cycle.to_string(),
            c.time.to_string(),
            c.duration.to_string(),
            c.true_position.to_string(),
            c.measured_position.to_string(),
            c.amplitude.to_string(),
            c.offset.to_string(),
            mode_name(c.mode).to_string(),
            c.mean_velocity.to_string(),
        ])
        .map_err(fail)?;
    }
    w.flush().map_err(|e| super::write_failure(&csv_path, e))?;
    Ok(vec![json_path, csv_path])
}

fn mode_name(m: Mode) -> &'static str {
    match m {
        Mode::Step => "step",
        Mode::Scan => "scan",
        Mode::Hold => "hold",
        Mode::Slip => "slip",
    }
}

fn velocity_figure(
    dir: &Path,
    report: &VelocityReport,
    record: &LoopRecord,
) -> Result<Vec<PathBuf>, Failure> {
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
    write_line_figure(
        &dir.join("control"),
        &format!(
            "{}: velocity control at {:.3} mm/s",
            report.run.scene,
            target * 1e3
        ),
        &panels,
    )
    .map_err(Failure::from)
}

/// Lines of `f(record)` against time, one per contiguous stretch of a
/// mode, coloured by mode (each mode named once).
fn mode_lines(
    record: &LoopRecord,
    from: f64,
    f: &dyn Fn(&crate::control::closed_loop::CycleRecord) -> f64,
) -> Vec<crate::study::plot::Line> {
    let mut lines: Vec<crate::study::plot::Line> = Vec::new();
    let mut named = [false; 4];
    let mut last: Option<Mode> = None;
    for c in record.cycles.iter().filter(|c| c.time >= from) {
        if last != Some(c.mode) {
            let k = c.mode as usize;
            let name = if named[k] {
                String::new()
            } else {
                mode_name(c.mode).to_string()
            };
            named[k] = true;
            // Start at the previous point, so that the stretches join.
            let start: Vec<(f64, f64)> = lines
                .last()
                .and_then(|l| l.2.last().copied())
                .into_iter()
                .collect();
            lines.push((name, series_colour(k), start));
            last = Some(c.mode);
        }
        if let Some(l) = lines.last_mut() {
            l.2.push((c.time, f(c)));
        }
    }
    lines
}

fn position_figure(
    dir: &Path,
    report: &PositionReport,
    record: &LoopRecord,
) -> Result<Vec<PathBuf>, Failure> {
    let target = report.target;
    let w = report.settings.window;
    let end = record.end_time();
    // The error panel zooms on the approach: from 1 ms before the error
    // first stays within 20 windows after the last step.
    let last_step = record
        .cycles
        .iter()
        .rev()
        .find(|c| c.mode == Mode::Step)
        .map_or(0.0, |c| c.time);
    let near = record
        .cycles
        .iter()
        .find(|c| c.time >= last_step && (c.true_position - target).abs() <= 20.0 * w)
        .map_or(last_step, |c| c.time);
    let fine_from = (near - 1e-3).max(last_step);
    // Reference lines first, so that the modes are drawn over them.
    let mut error_lines: Vec<crate::study::plot::Line> = [("window", 1.0), ("", -1.0)]
        .iter()
        .map(|&(name, sign)| {
            (
                name.to_string(),
                plotters::style::RGBColor(120, 120, 120),
                vec![(fine_from, sign * w * 1e9), (end, sign * w * 1e9)],
            )
        })
        .collect();
    error_lines.extend(mode_lines(record, fine_from, &|c| {
        (c.true_position - target) * 1e9
    }));
    let mut position_lines = vec![(
        "target".to_string(),
        plotters::style::RGBColor(120, 120, 120),
        vec![(0.0, target * 1e6), (end, target * 1e6)],
    )];
    position_lines.extend(mode_lines(record, 0.0, &|c| c.true_position * 1e6));
    let panels = vec![
        (
            "time (s)".to_string(),
            "true position (µm)".to_string(),
            position_lines,
        ),
        (
            "time (s)".to_string(),
            "true position − target (nm)".to_string(),
            error_lines,
        ),
        (
            "time (s)".to_string(),
            "deflection command (µm)".to_string(),
            mode_lines(record, 0.0, &|c| c.offset * 1e6),
        ),
    ];
    write_line_figure(
        &dir.join("control"),
        &format!(
            "{}: a {:.3} µm move into ±{:.1} nm",
            report.run.scene,
            target * 1e6,
            w * 1e9
        ),
        &panels,
    )
    .map_err(Failure::from)
}

fn print_position(r: &PositionReport, written: &[PathBuf]) {
    println!(
        "piezostep control — {} (position, {} engine, {} chain)",
        r.run.scene, r.run.engine, r.run.chain
    );
    let settle = r
        .settle_time
        .map_or("never".to_string(), |t| format!("{:.2} ms", t * 1e3));
    println!(
        "  target {:.4} µm ± {:.1} nm: settled {settle}, held {:.1} ms, final error {:+.3} nm{}",
        r.target * 1e6,
        r.settings.window * 1e9,
        r.held_for * 1e3,
        r.final_error * 1e9,
        if r.in_window {
            " (in window)"
        } else {
            " (NOT in window)"
        }
    );
    println!(
        "  open-loop travel {:.2} ms; stepping at {} ; modes: step {:.1} ms, scan {:.1} ms, hold {:.1} ms, slip {:.2} ms",
        r.open_loop_travel_time * 1e3,
        mm_s(r.mean_velocity),
        r.run.mode_time.step * 1e3,
        r.run.mode_time.scan * 1e3,
        r.run.mode_time.hold * 1e3,
        r.run.mode_time.slip * 1e3
    );
    match (&r.run.stability, &r.run.stability_error) {
        (Some(s), _) => println!(
            "  scan loop step map: spectral radius {:.4}, observed decay {:.4} per sample",
            s.spectral_radius, s.observed_decay
        ),
        (None, Some(e)) => println!("  scan loop step map: not found ({e})"),
        _ => {}
    }
    if let Some(f) = r.fault {
        println!("  FAULT: following error exceeded at {:.4} µm", f * 1e6);
    }
    if !r.seeds.is_empty() {
        let inside = r.seeds.iter().filter(|s| s.in_window).count();
        println!(
            "  {} seeds: {inside} in window; settle p95 {}; largest |final error| {:.3} nm",
            r.seeds.len(),
            r.settle_time_p95
                .map_or("never".into(), |t| format!("{:.2} ms", t * 1e3)),
            r.final_error_max.unwrap_or(0.0) * 1e9
        );
    }
    for p in written {
        println!("  wrote {}", p.display());
    }
}

fn print_summary(r: &VelocityReport, written: &[PathBuf]) {
    println!(
        "piezostep control — {} (velocity, {} engine, {} chain, {} cycles)",
        r.run.scene, r.run.engine, r.run.chain, r.cycles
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
    match (&r.run.stability, &r.run.stability_error) {
        (Some(s), _) => println!(
            "  step map: spectral radius {:.4}, observed decay {:.4} per cycle",
            s.spectral_radius, s.observed_decay
        ),
        (None, Some(e)) => println!("  step map: not found ({e})"),
        _ => {}
    }
    if let Some(g) = &r.critical_gain {
        println!(
            "  critical ki: step map {:.4} ({}, multiplier {:.3}{:+.3}i), simulation {:.4}{}",
            g.predicted_ki,
            g.crossing,
            g.multiplier[0],
            g.multiplier[1],
            g.simulated_ki,
            if g.simulated_period_two {
                " (period 2 above it)"
            } else {
                ""
            }
        );
    }
    if r.run.saturated > 0 {
        println!(
            "  WARNING: {} sensor samples saturated or clipped: the loop was blind there",
            r.run.saturated
        );
    }
    if let Some(m) = r.velocity_error_max {
        println!(
            "  {} seeds: largest |error| {:.3} %",
            r.seeds.len(),
            100.0 * m
        );
    }
    for p in written {
        println!("  wrote {}", p.display());
    }
}

/// `--robustness`: the command on every row of the table, one after the
/// other (each row's seeds and maps run in parallel inside it).
fn robustness(
    args: &ControlArgs,
    dir: &Path,
    command: f64,
    window: f64,
    position: bool,
    engine: LoopEngine,
) -> Result<(), Failure> {
    let bar = super::progress_bar(&args.scene, ROBUSTNESS_ROWS.len() as u64);
    let plan_for = |sets: &[String]| load_plan(&args.scene, sets).map_err(|f| f.message);
    let rows = robustness_job(&plan_for, command, window, position, engine, &|label| {
        bar.set_message(label.to_string());
        bar.inc(1);
    });
    bar.finish_and_clear();
    super::create_dir(dir)?;
    let json = serde_json::to_string_pretty(&rows).expect("rows serialize");
    let mut written = Vec::new();
    let path = dir.join("robustness.json");
    super::write_file(&path, &json)?;
    written.push(path);
    let mut csv = String::from(
        "label,command,stable,spectral_radius,velocity_error,settle_time_s,in_window,final_error_m,error\n",
    );
    let opt = |x: Option<f64>| x.map_or(String::new(), |v| format!("{v:e}"));
    for r in &rows {
        csv += &format!(
            "{},{:e},{},{},{:e},{},{},{},{}\n",
            r.label,
            r.command,
            r.stable.map_or(String::new(), |b| b.to_string()),
            opt(r.spectral_radius),
            r.velocity_error,
            opt(r.settle_time),
            r.in_window.map_or(String::new(), |b| b.to_string()),
            opt(r.final_error),
            r.error.as_deref().unwrap_or("").replace(',', ";"),
        );
    }
    let path = dir.join("robustness.csv");
    super::write_file(&path, &csv)?;
    written.push(path);
    if args.scene.output.json {
        println!("{json}");
        return Ok(());
    }
    println!(
        "piezostep control --robustness — {} ({})",
        args.scene.scene.display(),
        if position { "position" } else { "velocity" }
    );
    println!(
        "  {:<17} {:>7} {:>8} {:>11} {:>10} {:>10}",
        "plant error", "stable", "ρ", "v̄ error", "settle ms", "final nm"
    );
    for r in &rows {
        if let Some(e) = &r.error {
            println!("  {:<17} not run: {e}", r.label);
            continue;
        }
        println!(
            "  {:<17} {:>7} {:>8} {:>10.3}% {:>10} {:>10}",
            r.label,
            r.stable
                .map_or("?".to_string(), |b| if b { "yes" } else { "no" }
                    .to_string()),
            r.spectral_radius
                .map_or("—".to_string(), |x| format!("{x:.4}")),
            100.0 * r.velocity_error,
            r.settle_time
                .map_or("never".to_string(), |t| format!("{:.1}", 1e3 * t)),
            r.final_error
                .map_or("—".to_string(), |e| format!("{:+.2}", 1e9 * e)),
        );
    }
    for w in &written {
        println!("  wrote {}", w.display());
    }
    Ok(())
}
