//! `piezostep run SCENE`: the 3-D engine with CSV/JSON output and the
//! reduced-order comparison.

use super::{mm_s, output_dir, run_3d_with_progress, Failure, RecordArgs, SceneArgs};
use crate::analysis::PoincareMap;
use crate::job::engine::EngineSummary;
use crate::record::rerun_log::{self, layout};
use crate::record::write_poincare;
use crate::record::CoreSummary;
use crate::record::{write_engine_body, write_engine_contacts};
use crate::study::plot::{write_line_figure, Line, ENGINE_COLOUR, ROM_COLOUR};
use plotters::style::RGBColor;

pub(super) fn run(
    args: &SceneArgs,
    record: &RecordArgs,
    log_every: Option<usize>,
) -> Result<(), Failure> {
    // --log-every is `--set engine.log_every=N`, validated with the scene.
    let extra: Vec<String> = log_every
        .map(|n| format!("engine.log_every={n}"))
        .into_iter()
        .collect();
    let plan = super::load_plan(args, &extra)?;
    let name = plan.name.clone();
    let dir = output_dir(args, &name)?;
    // Open the recording first: a viewer that cannot be reached fails the
    // command before the run, not after it.
    let rec = rerun_log::open(
        &record.destination(&dir, &name),
        &name,
        layout::engine_layout(plan.voltage_driven()),
    )?;
    let report = run_3d_with_progress(args, &plan)?;
    write_engine_body(
        &dir.join("engine_body.csv"),
        &report.run,
        report.rom_velocity.as_deref(),
    )?;
    write_engine_contacts(&dir.join("engine_contacts.csv"), &report.run)?;
    write_maps(&dir, &report)?;
    let json = serde_json::to_string_pretty(&report.summary).expect("summary serializes");
    super::write_file(&dir.join("engine_summary.json"), &json)?;
    if let Some(rec) = rec {
        rerun_log::log_engine_report(&rec, &report)?;
        rerun_log::close(rec)?;
    }
    if args.output.json {
        println!("{json}");
    } else {
        print_human(&report.summary, &dir);
    }
    Ok(())
}

fn print_human(s: &EngineSummary, dir: &std::path::Path) {
    println!(
        "piezostep run — scene '{}', model {} ({} steps of {:e} s in {:.1} s)",
        s.scene, s.model, s.steps, s.dt, s.wall_time
    );
    let n = &s.step_counts;
    if n.taken != s.steps {
        println!(
            "  event location: {} steps taken, {} rejected, {} refined",
            n.taken, n.rejected, n.refined
        );
    }
    let rel = |k: &str| {
        s.relative_error
            .get(k)
            .map_or(String::from("—"), |e| format!("{:+.2} %", e * 100.0))
    };
    let rom = |f: &dyn Fn(&CoreSummary) -> String| s.rom.as_ref().map_or("—".to_string(), f);
    println!("                    3-D                ROM                difference");
    let c = &s.core;
    println!(
        "  mean velocity     {:<18} {:<18} {}",
        mm_s(c.mean_velocity),
        rom(&|r| mm_s(r.mean_velocity)),
        rel("mean_velocity")
    );
    println!(
        "  p2p velocity      {:<18} {:<18} {}",
        mm_s(c.p2p_velocity),
        rom(&|r| mm_s(r.p2p_velocity)),
        rel("p2p_velocity")
    );
    let um = |x: f64| format!("{:.4} µm", x * 1e6);
    println!(
        "  p2p position      {:<18} {:<18} {}",
        um(c.p2p_position),
        rom(&|r| um(r.p2p_position)),
        rel("p2p_position")
    );
    println!(
        "  stick fraction    {:<18.4} {:<18}",
        c.stick_fraction,
        rom(&|r| format!("{:.4}", r.stick_fraction))
    );
    println!(
        "  fixed point X*    {:<18} {:<18} {}",
        mm_s(c.fixed_point),
        rom(&|r| mm_s(r.fixed_point)),
        rel("fixed_point")
    );
    let gamma = |g: Option<f64>| g.map_or("—".to_string(), |g| format!("{g:.4}"));
    println!(
        "  contraction γ, γ* {:<18} {:<18} {}, {}",
        format!("{}, {}", gamma(c.contraction), gamma(c.contraction_worst)),
        rom(&|r| format!("{}, {}", gamma(r.contraction), gamma(r.contraction_worst))),
        rel("contraction"),
        rel("contraction_worst")
    );
    if let Some(e) = &s.poincare_error {
        println!("  (no 3-D Poincaré map: {e})");
    }
    if let Some(e) = &s.rom_error {
        println!("  (no ROM comparison: {e})");
    }
    if !s.steady {
        println!("  NOT STEADY: the last two cycles still differ; the figures describe a transient (raise engine.cycles)");
    }
    if let Some(input) = s.tips.input {
        let n = s
            .tips
            .modes
            .iter()
            .filter(|m| **m == crate::scene::TipMode::Voltage)
            .count();
        println!(
            "  tips: {n} of {} voltage-driven, input {}",
            s.tips.modes.len(),
            serde_json::to_value(input)
                .ok()
                .and_then(|v| v.as_str().map(String::from))
                .unwrap_or_default()
        );
    }
    for w in s.tips.limits.iter().filter_map(|l| l.warning()) {
        println!("  {w}");
    }
    if let Some(note) = &s.rom_note {
        println!("  ROM note: {note}");
    }
    if let Some(g) = &s.rom_stage {
        println!(
            "  ROM: model B at the stage's geometry, travel {:.2} µm, centre of mass {:.3} mm above the contacts",
            g.travel * 1e6,
            g.com_height * 1e3
        );
    }
    println!(
        "  sinking {:.3} µm, yaw {:.2e} rad, lateral drift {:.3} µm, pitch {:.2e} rad",
        s.effects.sinking * 1e6,
        s.effects.yaw,
        s.effects.lateral_drift * 1e6,
        s.effects.pitch
    );
    for c in &s.contacts {
        println!(
            "  contact {:<22} N {:.5} N ({:.1} %), stick {:.3}",
            c.name,
            c.mean_normal_force,
            c.load_share * 100.0,
            c.stick_fraction
        );
    }
    println!("  results in {}", dir.display());
}

/// The engine's Poincaré maps beside the ROM's: `poincare_3d.csv`,
/// `poincare_rom.csv` (offset τ, X, P\[X\]) and the figure `poincare.png` /
/// `.svg` (the maps at τ = 0 over the diagonal; γ at every offset).
fn write_maps(
    dir: &std::path::Path,
    report: &crate::job::engine::EngineReport,
) -> Result<(), Failure> {
    if report.maps.is_empty() {
        return Ok(());
    }
    write_poincare(&dir.join("poincare_3d.csv"), &report.maps)?;
    let rom = report.rom.as_ref().map_or(&[][..], |r| r.maps.as_slice());
    if !rom.is_empty() {
        write_poincare(&dir.join("poincare_rom.csv"), rom)?;
    }
    let mm = |p: &[(f64, f64)]| p.iter().map(|(x, y)| (x * 1e3, y * 1e3)).collect();
    let gammas = |maps: &[PoincareMap]| {
        maps.iter()
            .map(|m| (m.offset * 1e3, m.contraction))
            .collect()
    };
    let families = [
        ("ROM", ROM_COLOUR, rom),
        ("3-D", ENGINE_COLOUR, &report.maps[..]),
    ];
    let present = families.iter().filter(|f| !f.2.is_empty());
    let (lo, hi) = report.maps[0]
        .points
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| {
            (a.min(p.0), b.max(p.0))
        });
    let mut at_zero: Vec<Line> = present
        .clone()
        .map(|(name, colour, maps)| (name.to_string(), *colour, mm(&maps[0].points)))
        .collect();
    at_zero.push((
        "X = P[X]".into(),
        RGBColor(128, 128, 128),
        mm(&[(lo, lo), (hi, hi)]),
    ));
    let by_offset: Vec<Line> = present
        .map(|(name, colour, maps)| (name.to_string(), *colour, gammas(maps)))
        .collect();
    write_line_figure(
        &dir.join("poincare"),
        &format!(
            "piezostep run — {}: Poincaré maps, 3-D engine and ROM",
            report.summary.scene
        ),
        &[
            ("X (mm/s)".into(), "P[X] at τ = 0 (mm/s)".into(), at_zero),
            ("offset τ (ms)".into(), "contraction γ".into(), by_offset),
        ],
    )?;
    Ok(())
}
