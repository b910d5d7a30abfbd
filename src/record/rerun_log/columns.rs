//! Column-wise logging helpers: one `send_columns` call per entity.

use super::{log_error, RecordError};
use rerun::{RecordingStream, TimeColumn};

/// The time index of a set of rows: `sim_time` (s, a duration timeline)
/// and, for engine runs, the driven `step`.
#[derive(Clone, Debug, Default)]
pub(super) struct Index {
    /// Simulated time of each row, s.
    pub sim_time: Vec<f64>,
    /// Engine step of each row.
    pub step: Option<Vec<i64>>,
}

impl Index {
    /// The rows at positions `keep`.
    pub fn select(&self, keep: &[usize]) -> Index {
        Index {
            sim_time: keep.iter().map(|&i| self.sim_time[i]).collect(),
            step: self
                .step
                .as_ref()
                .map(|s| keep.iter().map(|&i| s[i]).collect()),
        }
    }

    /// The Rerun time columns.
    pub fn columns(&self) -> Vec<TimeColumn> {
        let mut c = vec![TimeColumn::new_duration_secs(
            "sim_time",
            self.sim_time.iter().copied(),
        )];
        if let Some(s) = &self.step {
            c.push(TimeColumn::new_sequence("step", s.iter().copied()));
        }
        c
    }
}

/// Send one f64 time series (a `Scalars` column) to `path`.
pub(super) fn scalars(
    rec: &RecordingStream,
    path: &str,
    index: &Index,
    values: impl IntoIterator<Item = f64>,
) -> Result<(), RecordError> {
    let columns = rerun::Scalars::new(values)
        .columns_of_unit_batches()
        .map_err(log_error)?;
    rec.send_columns(path, index.columns(), columns)
        .map_err(log_error)
}

/// Give the series at `path` a legend name and a colour (RGB).
pub(super) fn series_style(
    rec: &RecordingStream,
    path: &str,
    name: &str,
    rgb: [u8; 3],
) -> Result<(), RecordError> {
    rec.log_static(
        path,
        &rerun::SeriesLines::new()
            .with_names([name])
            .with_colors([rerun::Color::from_rgb(rgb[0], rgb[1], rgb[2])]),
    )
    .map_err(log_error)
}

/// Send `values` to `path` and style it (the common case).
pub(super) fn series(
    rec: &RecordingStream,
    path: &str,
    name: &str,
    rgb: [u8; 3],
    index: &Index,
    values: impl IntoIterator<Item = f64>,
) -> Result<(), RecordError> {
    series_style(rec, path, name, rgb)?;
    scalars(rec, path, index, values)
}

/// Send the stick/slip state of one contact to `path` as `StateChange`s
/// (rows where the state changes, and the first row).
pub(super) fn stick_states(
    rec: &RecordingStream,
    path: &str,
    index: &Index,
    stick: &[bool],
) -> Result<(), RecordError> {
    let changes: Vec<usize> = (0..stick.len())
        .filter(|&i| i == 0 || stick[i] != stick[i - 1])
        .collect();
    let labels = changes
        .iter()
        .map(|&i| if stick[i] { "stick" } else { "slip" });
    let rgba = |c: [u8; 3]| u32::from_be_bytes([c[0], c[1], c[2], 255]);
    rec.log_static(
        path,
        &rerun::StateConfiguration::new()
            .with_values(["stick", "slip"])
            .with_colors([rgba(colour::STICK), rgba(colour::SLIP)]),
    )
    .map_err(log_error)?;
    let columns = rerun::StateChange::update_fields()
        .with_state(labels)
        .columns_of_unit_batches()
        .map_err(log_error)?;
    rec.send_columns(path, index.select(&changes).columns(), columns)
        .map_err(log_error)
}

/// Colours (RGB) used throughout: stick green, slip red, normal force blue,
/// 3-D result dark blue, reduced-order model orange.
pub(super) mod colour {
    /// A sticking contact.
    pub const STICK: [u8; 3] = [20, 160, 60];
    /// A slipping contact.
    pub const SLIP: [u8; 3] = [220, 40, 40];
    /// Normal-force arrows.
    pub const NORMAL: [u8; 3] = [40, 110, 230];
    /// The 3-D engine's result.
    pub const ENGINE: [u8; 3] = [30, 60, 160];
    /// The reduced-order model.
    pub const ROM: [u8; 3] = [240, 140, 20];
    /// A measured series (what the instrument chain makes of the motion).
    pub const MEASURED: [u8; 3] = [200, 30, 150];
    /// Tips, one per contact (cycled).
    pub const TIPS: [[u8; 3]; 4] = [
        [120, 120, 120],
        [150, 80, 190],
        [0, 150, 150],
        [180, 150, 0],
    ];
}

/// The instrument's series beside the true motion: `plots/velocity/measured`,
/// `plots/position/measured` and `plots/position/true` (the true position on
/// the same samples), on `sim_time` shifted by `offset` s.
pub(super) fn measured_series(
    rec: &RecordingStream,
    m: &crate::job::measure::MeasuredRun,
    offset: f64,
) -> Result<(), RecordError> {
    let s = &m.series;
    let index = Index {
        sim_time: s.t.iter().map(|t| t + offset).collect(),
        step: None,
    };
    let label = format!("measured ({})", m.summary.chain);
    series(
        rec,
        "plots/velocity/measured",
        &label,
        colour::MEASURED,
        &index,
        s.v.clone(),
    )?;
    series(
        rec,
        "plots/position/measured",
        &label,
        colour::MEASURED,
        &index,
        s.y.clone(),
    )?;
    series(
        rec,
        "plots/position/true",
        "true (instrument samples)",
        colour::ENGINE,
        &index,
        s.true_y.clone(),
    )
}
