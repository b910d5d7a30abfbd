//! `piezostep rom SCENE`: the reduced-order job with CSV/JSON output.

use super::{load_plan, mm_s, output_dir, progress_bar, Failure, RecordArgs, SceneArgs};
use crate::job::run_rom;
use crate::record::rerun_log::{self, layout};
use crate::record::{
    write_poincare, write_switches, write_table, write_timeseries, Summary, TimeSeriesSpec,
    TimeSeriesTable,
};
use crate::scene::DeviceKind;

pub(super) fn run(args: &SceneArgs, record: &RecordArgs) -> Result<(), Failure> {
    let plan = load_plan(args, &[])?;
    let name = plan.name.clone();
    let dir = output_dir(args, &name)?;
    let rec = rerun_log::open(
        &record.destination(&dir, &name),
        &name,
        layout::rom_layout(),
    )?;
    let steps =
        1 + plan.analysis.poincare_shifts + plan.analysis.sensitivity.as_ref().map_or(0, Vec::len);
    let bar = progress_bar(args, steps as u64);
    let report = run_rom(&plan, |stage| {
        bar.set_message(stage.to_string());
        bar.inc(1);
    })
    .map_err(super::job_failure(&args.scene, &plan))?;
    bar.finish_and_clear();
    let model = match plan.device.kind() {
        DeviceKind::Tripod => "A",
        DeviceKind::Stage => "B",
    };
    let summary = Summary::new(&report, &name, model);
    let s = &report.steady;
    let samples = plan.simulation.samples_per_cycle;
    let run_end = s.cycle_start + s.period;
    let table = TimeSeriesTable::sample(
        &s.trajectory,
        TimeSeriesSpec {
            start: 0.0,
            end: run_end,
            samples_per_cycle: samples,
            relative: false,
        },
    );
    write_table(&dir.join("run.csv"), &table)?;
    write_timeseries(
        &dir.join("steady_cycle.csv"),
        &s.trajectory,
        TimeSeriesSpec {
            start: s.cycle_start,
            end: run_end,
            samples_per_cycle: samples,
            relative: true,
        },
    )?;
    write_switches(&dir.join("switches.csv"), &s.trajectory, 0.0, run_end)?;
    write_poincare(&dir.join("poincare.csv"), &report.maps)?;
    let json = serde_json::to_string_pretty(&summary).expect("summary serializes");
    super::write_file(&dir.join("summary.json"), &json)?;
    if !report.sensitivity.is_empty() {
        let title = format!("piezostep rom — {name}: steady-state velocity error e_ss (MODEL §5)");
        crate::study::write_sensitivity_figure(&report.sensitivity, &title, &dir)?;
    }
    if let Some(rec) = rec {
        rerun_log::log_rom_report(&rec, &report, &table, &summary)?;
        rerun_log::close(rec)?;
    }
    if args.output.json {
        println!("{json}");
    } else {
        print_human(&summary, &dir);
    }
    Ok(())
}

fn print_human(s: &Summary, dir: &std::path::Path) {
    println!(
        "piezostep rom — scene '{}' (model {}, {} tips, {} friction, {} Hz)",
        s.scene, s.model, s.tip, s.friction_law, s.frequency
    );
    let o = &s.steady_orbit;
    let steady = if s.steady_converged {
        String::new()
    } else if o.repeats {
        format!(
            " (NOT converged: an orbit of period {} cycles, figures over it; per-cycle v̄ spread {})",
            o.cycles,
            mm_s(o.mean_velocity_spread)
        )
    } else {
        format!(
            " (NOT converged, no repeat found: figures over the last {} cycles, per-cycle v̄ spread {}; raise simulation.max_cycles)",
            o.cycles,
            mm_s(o.mean_velocity_spread)
        )
    };
    println!("  steady state from cycle {}{}", s.steady_cycle, steady);
    println!("  mean velocity        {}", mm_s(s.core.mean_velocity));
    let bound = s.bounds.p2p_velocity_max.map_or(String::new(), |b| {
        format!("   (bound μ_k g/2f = {})", mm_s(b))
    });
    println!(
        "  p2p velocity         {}{}",
        mm_s(s.core.p2p_velocity),
        bound
    );
    println!("  p2p position         {:.4} µm", s.core.p2p_position * 1e6);
    if let Some(v) = s.bounds.half_period_velocity {
        println!(
            "  half-period velocity {}   (constant velocity at φ = 1/2)",
            mm_s(v)
        );
    }
    println!("  fixed point X*       {}", mm_s(s.core.fixed_point));
    println!(
        "  contraction γ, γ*    {:.4}, {:.4}",
        s.core.contraction.unwrap_or(f64::NAN),
        s.core.contraction_worst.unwrap_or(f64::NAN)
    );
    let k = |c: Option<usize>| c.map_or("—".into(), |c| c.to_string());
    println!(
        "  settling κ, κ_est    {}, {}",
        k(s.core.settling_cycles),
        k(s.core.settling_cycles_estimate)
    );
    println!(
        "  stick fraction       {:.4} (potential {:?})",
        s.core.stick_fraction,
        s.potential_stick_fraction
            .iter()
            .map(|f| format!("{f:.4}"))
            .collect::<Vec<_>>()
    );
    if let Some(m) = &s.measured {
        let sigma = m
            .mean_velocity_sigma
            .map_or(String::new(), |sd| format!(" ± {}", mm_s(sd)));
        let runs = m
            .runs
            .map_or(String::new(), |n| format!(" (mean ± σ of {n} runs)"));
        println!(
            "  measured v̄ ({})   {}{sigma}{runs}",
            m.chain,
            mm_s(m.mean_velocity)
        );
    }
    if let Some(e) = &s.ensemble {
        let orbits: std::collections::BTreeSet<usize> =
            e.members.iter().map(|m| m.orbit_cycles).collect();
        println!(
            "  ensemble true v̄      {} ± {} over {} runs (orbit periods {:?} cycles)",
            mm_s(e.mean_velocity.mean),
            mm_s(e.mean_velocity.sigma),
            e.members.len(),
            orbits
        );
    }
    for e in &s.sensitivity {
        println!(
            "  e_ss {:<20} {:+.0}%: {:+.3} %",
            e.key,
            e.change * 100.0,
            e.e_ss
        );
    }
    println!("  results in {}", dir.display());
}
