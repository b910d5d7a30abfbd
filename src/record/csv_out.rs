//! CSV writers. Columns of the time series (SI units):
//! `t` (s), `y` (m), `v` (m/s), `a` (m/s²); per contact `i`:
//! `c{i}_u` the body velocity at which contact `i` does not slide (a stage
//! tip's velocity; `−ẏ_p` for the tripod), `c{i}_sliding` = `v − c{i}_u`,
//! `c{i}_friction` (N, on the body), `c{i}_stick` (1 stick, 0 slip); for
//! voltage-driven tips also each actuator's tip deflection and its rate,
//! `tip_y` (m) and `tip_v` (m/s) for the tripod's legs (`y_p`), `tip1_y`,
//! `tip1_v`, `tip2_y`, `tip2_v` for the stage's stacks.

use crate::analysis::PoincareMap;
use crate::rom::{ContactState, Trajectory};
use std::io;
use std::path::Path;

/// Which part of a trajectory to sample.
#[derive(Clone, Copy, Debug)]
pub struct TimeSeriesSpec {
    /// First sample time, s.
    pub start: f64,
    /// Last sample time, s.
    pub end: f64,
    /// Samples per drive period.
    pub samples_per_cycle: usize,
    /// Subtracted from `t` (and `y` is taken relative to `y(start)`), so a
    /// steady cycle can be written from t = 0.
    pub relative: bool,
}

fn csv_error(e: csv::Error) -> io::Error {
    io::Error::other(e)
}

/// A sampled reduced-order time series: column names and rows of numbers
/// (the columns of the module docs). The CSV writer and the Rerun recorder
/// both take their values from here.
#[derive(Clone, Debug, PartialEq)]
pub struct TimeSeriesTable {
    /// Column names.
    pub header: Vec<String>,
    /// One row per sample.
    pub rows: Vec<Vec<f64>>,
}

impl TimeSeriesTable {
    /// Sample `tr` as `spec` says.
    pub fn sample(tr: &Trajectory, spec: TimeSeriesSpec) -> Self {
        let n = tr.system.contacts.len();
        let tips = tr.tip_states(spec.start).map_or(0, |t| t.len());
        let mut header: Vec<String> = ["t", "y", "v", "a"].iter().map(|s| s.to_string()).collect();
        for i in 1..=n {
            for col in ["u", "sliding", "friction", "stick"] {
                header.push(format!("c{i}_{col}"));
            }
        }
        for i in 1..=tips {
            let name = if tips == 1 {
                String::new()
            } else {
                i.to_string()
            };
            header.extend([format!("tip{name}_y"), format!("tip{name}_v")]);
        }
        let period = tr.system.period();
        let count =
            ((spec.end - spec.start) / period * spec.samples_per_cycle as f64).round() as usize;
        let (t_shift, y_shift) = if spec.relative {
            (spec.start, tr.state(spec.start).y)
        } else {
            (0.0, 0.0)
        };
        let rows = (0..=count)
            .map(|k| {
                let t = spec.start + (spec.end - spec.start) * k as f64 / count.max(1) as f64;
                sample_row(tr, t, t_shift, y_shift)
            })
            .collect();
        TimeSeriesTable { header, rows }
    }

    /// The values of column `name` (`None` if there is no such column).
    pub fn column(&self, name: &str) -> Option<Vec<f64>> {
        let i = self.header.iter().position(|h| h == name)?;
        Some(self.rows.iter().map(|r| r[i]).collect())
    }
}

fn sample_row(tr: &Trajectory, t: f64, t_shift: f64, y_shift: f64) -> Vec<f64> {
    let s = tr.state(t);
    let mut row = vec![t - t_shift, s.y - y_shift, s.v, s.a];
    let forces = tr.friction_forces(t);
    let velocities = tr.contact_velocities(t);
    for (i, state) in tr.contact_states(t).iter().enumerate() {
        let u = velocities[i];
        row.extend([
            u,
            s.v - u,
            forces[i],
            if state.is_stick() { 1.0 } else { 0.0 },
        ]);
    }
    for tip in tr.tip_states(t).unwrap_or_default() {
        row.extend([tip.y, tip.v]);
    }
    row
}

/// Write the sampled time series of `tr`.
pub fn write_timeseries(path: &Path, tr: &Trajectory, spec: TimeSeriesSpec) -> io::Result<()> {
    write_table(path, &TimeSeriesTable::sample(tr, spec))
}

/// Write a sampled time series.
pub fn write_table(path: &Path, table: &TimeSeriesTable) -> io::Result<()> {
    let mut w = csv::Writer::from_path(path).map_err(csv_error)?;
    w.write_record(&table.header).map_err(csv_error)?;
    // The run from rest is ~10⁵ rows: one digit buffer for all of them,
    // shortest round-trip digits from ryu (the slow part was formatting).
    let mut digits = ryu::Buffer::new();
    for row in &table.rows {
        for &x in row {
            w.write_field(float_field(&mut digits, x))
                .map_err(csv_error)?;
        }
        w.write_record(None::<&[u8]>).map_err(csv_error)?;
    }
    w.flush()
}

/// `x` in the shortest digits that read back to the same f64 (non-finite
/// values, which no table should hold, as Rust writes them).
fn float_field(digits: &mut ryu::Buffer, x: f64) -> &str {
    if x.is_finite() {
        digits.format_finite(x)
    } else if x.is_nan() {
        "NaN"
    } else if x > 0.0 {
        "inf"
    } else {
        "-inf"
    }
}

fn state_name(s: &ContactState) -> &'static str {
    match s {
        ContactState::Stick => "stick",
        ContactState::Slip(x) if *x > 0.0 => "slip+",
        ContactState::Slip(_) => "slip-",
    }
}

/// Write every stick/slip switch of `tr` in `[start, end]`: time, contact
/// (1-based), state before and after. `slip+` means the body is faster than
/// the tip (`v > u`).
pub fn write_switches(path: &Path, tr: &Trajectory, start: f64, end: f64) -> io::Result<()> {
    let mut w = csv::Writer::from_path(path).map_err(csv_error)?;
    w.write_record(["t", "contact", "from", "to"])
        .map_err(csv_error)?;
    for pair in tr.segments.windows(2) {
        let t = pair[1].t0;
        if t < start || t > end {
            continue;
        }
        for (i, (a, b)) in pair[0].states.iter().zip(&pair[1].states).enumerate() {
            if a != b {
                w.write_record([
                    format!("{t:e}"),
                    (i + 1).to_string(),
                    state_name(a).into(),
                    state_name(b).into(),
                ])
                .map_err(csv_error)?;
            }
        }
    }
    w.flush()
}

/// Write the sampled maps: offset τ (s), X (m/s), P\[X\] (m/s).
pub fn write_poincare(path: &Path, maps: &[PoincareMap]) -> io::Result<()> {
    let mut w = csv::Writer::from_path(path).map_err(csv_error)?;
    w.write_record(["offset", "x", "p_x"]).map_err(csv_error)?;
    for m in maps {
        for (x, p) in &m.points {
            w.write_record([
                format!("{:e}", m.offset),
                format!("{x:e}"),
                format!("{p:e}"),
            ])
            .map_err(csv_error)?;
        }
    }
    w.flush()
}

/// Write the moving body's state at every logged frame: `t, x, y, z` (m,
/// centre of mass), `vx, vy, vz` (m/s), `yaw, pitch, roll` (rad), and
/// `rom_vy`, the reduced-order model's velocity at the same time (m/s; empty
/// when the scene's ROM has no result).
pub fn write_engine_body(
    path: &Path,
    run: &crate::engine::EngineRun,
    rom_velocity: Option<&[f64]>,
) -> io::Result<()> {
    let mut w = csv::Writer::from_path(path).map_err(csv_error)?;
    w.write_record([
        "t", "x", "y", "z", "vx", "vy", "vz", "yaw", "pitch", "roll", "rom_vy",
    ])
    .map_err(csv_error)?;
    let mut digits = ryu::Buffer::new();
    for (i, f) in run.frames.iter().enumerate() {
        let r = &run.records[f.step];
        let row = [
            r.t,
            r.position[0],
            r.position[1],
            r.position[2],
            r.velocity[0],
            r.velocity[1],
            r.velocity[2],
            r.attitude[0],
            r.attitude[1],
            r.attitude[2],
        ];
        for x in row {
            w.write_field(float_field(&mut digits, x))
                .map_err(csv_error)?;
        }
        match rom_velocity {
            Some(v) => w.write_field(float_field(&mut digits, v[i])),
            None => w.write_field(""),
        }
        .map_err(csv_error)?;
        w.write_record(None::<&[u8]>).map_err(csv_error)?;
    }
    w.flush()
}

/// Write the sampled contacts: `t, contact, name, normal` (N), `fx, fy, fz`
/// (friction on the tip's body, N), `slide_x, slide_y, slide_z` (m/s),
/// `stick` (1/0), `x, y, z` (contact point, m), `tip_vx, tip_vy, tip_vz`
/// (the actuator's tip velocity relative to its body, m/s).
pub fn write_engine_contacts(path: &Path, run: &crate::engine::EngineRun) -> io::Result<()> {
    let mut w = csv::Writer::from_path(path).map_err(csv_error)?;
    let header = [
        "t", "contact", "name", "normal", "fx", "fy", "fz", "slide_x", "slide_y", "slide_z",
        "stick", "x", "y", "z", "tip_vx", "tip_vy", "tip_vz",
    ];
    w.write_record(header).map_err(csv_error)?;
    // Ten rows a frame on the stage: formatting was a fifth of a run's
    // time with `format!`; ryu's shortest digits into one buffer.
    let mut digits = ryu::Buffer::new();
    for f in &run.frames {
        let t = run.records[f.step].t;
        for (i, s) in f
            .contacts
            .iter()
            .enumerate()
            .filter(|(i, _)| run.contact_touched[*i])
        {
            w.write_field(float_field(&mut digits, t))
                .map_err(csv_error)?;
            w.write_field((i + 1).to_string()).map_err(csv_error)?;
            w.write_field(&run.contact_names[i]).map_err(csv_error)?;
            let forces = std::iter::once(&s.normal_force)
                .chain(&s.friction)
                .chain(&s.sliding);
            for &x in forces {
                w.write_field(float_field(&mut digits, x))
                    .map_err(csv_error)?;
            }
            w.write_field(if s.stick { "1" } else { "0" })
                .map_err(csv_error)?;
            for &x in s.point.iter().chain(&s.tip_velocity) {
                w.write_field(float_field(&mut digits, x))
                    .map_err(csv_error)?;
            }
            w.write_record(None::<&[u8]>).map_err(csv_error)?;
        }
    }
    w.flush()
}
