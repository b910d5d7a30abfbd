//! The recording of a reduced-order run (`piezostep rom`). Entity paths:
//!
//! | entity | archetype | content |
//! |---|---|---|
//! | `plots/velocity/rom` | Scalars | body velocity from rest, m/s (`run.csv` `v`) |
//! | `plots/tip/c<i>` | Scalars | contact i's no-sliding body velocity u, m/s (`c<i>_u`: a stage tip's velocity, −ẏ_p for the tripod) |
//! | `plots/force/friction/c<i>` | Scalars | friction force on the body, N (`c<i>_friction`) |
//! | `plots/stick/c<i>` | Scalars | 1 sticking, 0 slipping (`c<i>_stick`) |
//! | `plots/position/rom` | Scalars | body position, m (`y`) |
//! | `plots/velocity/measured`, `plots/position/measured`, `plots/position/true` | Scalars | with an `[instrument]`: the steady cycle repeated (from its start) through the chain, and the true position on the same samples (relative to the steady cycle's start) |
//! | `states/c<i>` | StateChange | `stick` / `slip` lanes, at the exact switching times |
//! | `poincare/rom/offset_<k>` | Points2D | (X, P\[X\]) of the k-th map (k = 0: the section at t = 0), mm/s |
//! | `poincare/diagonal` | LineStrips2D | X = P\[X\] |
//! | `summary` | TextDocument | the summary keys, bounds and sticking |
//!
//! Rows are the `run.csv` samples (`simulation.samples_per_cycle` per
//! period, on `sim_time`), so the recording and the CSV hold the same numbers.

use super::columns::{colour, measured_series, series, stick_states, Index};
use super::results::{log_poincare, log_summary_text};
use super::RecordError;
use crate::job::RomReport;
use crate::record::{Summary, TimeSeriesTable};
use rerun::RecordingStream;

/// Log a finished reduced-order job whose `run.csv` rows are `table`.
pub fn log_rom_report(
    rec: &RecordingStream,
    report: &RomReport,
    table: &TimeSeriesTable,
    summary: &Summary,
) -> Result<(), RecordError> {
    let col = |name: &str| table.column(name).unwrap_or_default();
    let index = Index {
        sim_time: col("t"),
        step: None,
    };
    series(
        rec,
        "plots/velocity/rom",
        "reduced-order model",
        colour::ROM,
        &index,
        col("v"),
    )?;
    series(
        rec,
        "plots/position/rom",
        "position",
        colour::ROM,
        &index,
        col("y"),
    )?;
    let contacts = report.device.system().contacts.len();
    for i in 1..=contacts {
        let tint = colour::TIPS[(i - 1) % colour::TIPS.len()];
        let c = |k: &str| col(&format!("c{i}_{k}"));
        series(
            rec,
            &format!("plots/tip/c{i}"),
            &format!("u contact {i}"),
            tint,
            &index,
            c("u"),
        )?;
        series(
            rec,
            &format!("plots/force/friction/c{i}"),
            &format!("F contact {i}"),
            tint,
            &index,
            c("friction"),
        )?;
        series(
            rec,
            &format!("plots/stick/c{i}"),
            &format!("stick contact {i}"),
            tint,
            &index,
            c("stick"),
        )?;
        log_switches(rec, report, i - 1)?;
    }
    if let Some(m) = &report.measured {
        measured_series(rec, m, report.steady.cycle_start)?;
    }
    log_poincare(rec, &report.maps, &[], None)?;
    log_summary_text(rec, &summary_markdown(summary))
}

/// The stick/slip lanes of contact `i` at the trajectory's exact segment
/// boundaries (not the sampled rows).
fn log_switches(rec: &RecordingStream, report: &RomReport, i: usize) -> Result<(), RecordError> {
    let tr = &report.steady.trajectory;
    let (times, stick): (Vec<f64>, Vec<bool>) = tr
        .segments
        .iter()
        .map(|s| (s.t0, s.states[i].is_stick()))
        .unzip();
    let index = Index {
        sim_time: times,
        step: None,
    };
    stick_states(rec, &format!("states/c{}", i + 1), &index, &stick)
}

fn summary_markdown(s: &Summary) -> String {
    let mut md = format!(
        "# piezostep rom — {}\n\nModel {} ({} tips), {} Hz; steady cycle {} (converged: {}).\n\n| key | value |\n|---|---|\n",
        s.scene, s.model, s.tip, s.frequency, s.steady_cycle, s.steady_converged
    );
    for (k, v) in s.core.fields() {
        md += &format!(
            "| {k} | {} |\n",
            v.map_or("—".into(), |x| format!("{x:.6e}"))
        );
    }
    md += "\nVelocities in m/s, positions in m, forces in N; the Poincaré plane is in mm/s.\n";
    md
}
