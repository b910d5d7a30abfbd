//! The recording of a closed-loop run (`piezostep control`), one row per
//! interval on `sim_time` (the interval's start, s), SI units as in
//! `control.csv`:
//!
//! | entity | archetype | what |
//! |---|---|---|
//! | `plots/position/true`, `…/measured`, `…/target` | Scalars | true and measured position, the target (position control), m |
//! | `plots/error/true` | Scalars | true position − target, m (position control) |
//! | `plots/velocity/interval`, `…/target` | Scalars | each interval's true mean velocity, the command (velocity control), m/s |
//! | `plots/command/amplitude` | Scalars | the stepping amplitude scale |
//! | `plots/command/deflection` | Scalars | the deflection command, m of body motion |
//! | `states/mode` | StateChange | step, scan, hold, slip |
//! | `summary` | TextDocument | the report's one-screen summary |

use super::columns::{scalars, series, Index};
use super::{log_error, RecordError};
use crate::control::closed_loop::LoopRecord;
use crate::control::Mode;
use rerun::RecordingStream;

/// What a closed-loop run was asked to reach.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Target {
    /// A position, m.
    Position(f64),
    /// A mean velocity, m/s.
    Velocity(f64),
}

/// Mode colours (RGB): step red, scan green, hold gold, slip purple.
const MODE_COLOURS: [[u8; 3]; 4] = [[220, 40, 60], [40, 160, 60], [230, 180, 0], [140, 60, 190]];

/// Log `record` (aiming at `target`) and the summary `markdown`.
pub fn log_control(
    rec: &RecordingStream,
    record: &LoopRecord,
    target: Target,
    markdown: &str,
) -> Result<(), RecordError> {
    let cycles = &record.cycles;
    let index = Index {
        sim_time: cycles.iter().map(|c| c.time).collect(),
        step: None,
    };
    let column = |f: &dyn Fn(&crate::control::closed_loop::CycleRecord) -> f64| -> Vec<f64> {
        cycles.iter().map(f).collect()
    };
    series(
        rec,
        "plots/position/true",
        "true",
        [30, 60, 160],
        &index,
        column(&|c| c.true_position),
    )?;
    series(
        rec,
        "plots/position/measured",
        "measured",
        [200, 30, 150],
        &index,
        column(&|c| c.measured_position),
    )?;
    match target {
        Target::Position(y) => {
            series(
                rec,
                "plots/position/target",
                "target",
                [120, 120, 120],
                &index,
                column(&|_| y),
            )?;
            series(
                rec,
                "plots/error/true",
                "true − target",
                [30, 60, 160],
                &index,
                column(&|c| c.true_position - y),
            )?;
        }
        Target::Velocity(v) => {
            series(
                rec,
                "plots/velocity/interval",
                "interval mean (true)",
                [30, 60, 160],
                &index,
                column(&|c| c.mean_velocity),
            )?;
            series(
                rec,
                "plots/velocity/target",
                "command",
                [120, 120, 120],
                &index,
                column(&|_| v),
            )?;
        }
    }
    series(
        rec,
        "plots/command/amplitude",
        "amplitude scale",
        [240, 140, 20],
        &index,
        column(&|c| c.amplitude),
    )?;
    scalars(
        rec,
        "plots/command/deflection",
        &index,
        column(&|c| c.offset),
    )?;
    mode_lane(rec, &index, cycles.iter().map(|c| c.mode).collect())?;
    super::results::log_summary_text(rec, markdown)
}

/// The mode lane: a `StateChange` where the mode changes.
fn mode_lane(rec: &RecordingStream, index: &Index, modes: Vec<Mode>) -> Result<(), RecordError> {
    let name = |m: Mode| match m {
        Mode::Step => "step",
        Mode::Scan => "scan",
        Mode::Hold => "hold",
        Mode::Slip => "slip",
    };
    let changes: Vec<usize> = (0..modes.len())
        .filter(|&i| i == 0 || modes[i] != modes[i - 1])
        .collect();
    let rgba = |c: [u8; 3]| u32::from_be_bytes([c[0], c[1], c[2], 255]);
    rec.log_static(
        "states/mode",
        &rerun::StateConfiguration::new()
            .with_values(["step", "scan", "hold", "slip"])
            .with_colors(MODE_COLOURS.map(rgba)),
    )
    .map_err(log_error)?;
    let columns = rerun::StateChange::update_fields()
        .with_state(changes.iter().map(|&i| name(modes[i])))
        .columns_of_unit_batches()
        .map_err(log_error)?;
    rec.send_columns("states/mode", index.select(&changes).columns(), columns)
        .map_err(log_error)
}
