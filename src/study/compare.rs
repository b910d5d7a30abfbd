//! The ROM-vs-3-D comparison report of one scene (`piezostep compare`):
//! Markdown with the figures embedded, and the same numbers as JSON.

use super::plot::{write_line_figure, Line, ENGINE_COLOUR, ROM_COLOUR};
use super::{io_error, StudyError};
use crate::job::engine::{Effects3d, EngineReport};
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// One summary key in both engines.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct KeyComparison {
    /// The 3-D value.
    pub engine_3d: Option<f64>,
    /// The reduced-order value.
    pub rom: Option<f64>,
    /// (3-D − ROM)/|ROM| where defined.
    pub relative: Option<f64>,
}

/// The comparison (also `compare.json`).
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct Comparison {
    /// Scene name.
    pub scene: String,
    /// Per summary key.
    pub keys: BTreeMap<String, KeyComparison>,
    /// What the 1-D model lacks: yaw, lateral drift, pitch, roll, sinking.
    pub effects: Effects3d,
    /// Each touching contact's share of the total normal load.
    pub load_share: BTreeMap<String, f64>,
    /// The share every contact has in the 1-D model (1/n).
    pub equal_share: f64,
    /// Largest share over smallest, minus one (0 = equal sharing).
    pub load_imbalance: f64,
    /// The figures written with the report.
    pub figures: Vec<String>,
}

/// Write `compare.md`, `compare.json` and `compare_velocity.png/.svg` into
/// `dir`; returns the Markdown path and the comparison.
pub fn write_comparison(
    report: &EngineReport,
    dir: &Path,
) -> Result<(PathBuf, Comparison), StudyError> {
    let s = &report.summary;
    let rom: BTreeMap<&str, Option<f64>> = s
        .rom
        .as_ref()
        .map_or_else(BTreeMap::new, |r| r.fields().into_iter().collect());
    let keys = s
        .core
        .fields()
        .into_iter()
        .map(|(k, v)| {
            let c = KeyComparison {
                engine_3d: v,
                rom: rom.get(k).copied().flatten(),
                relative: s.relative_error.get(k).copied(),
            };
            (k.to_string(), c)
        })
        .collect();
    let load_share: BTreeMap<String, f64> = s
        .contacts
        .iter()
        .map(|c| (c.name.clone(), c.load_share))
        .collect();
    let shares: Vec<f64> = load_share.values().copied().collect();
    let (lo, hi) = shares
        .iter()
        .fold((f64::INFINITY, 0.0f64), |(a, b), &x| (a.min(x), b.max(x)));
    let figures = velocity_figure(report, &dir.join("compare_velocity"))?;
    let comparison = Comparison {
        scene: s.scene.clone(),
        keys,
        effects: s.effects.clone(),
        equal_share: 1.0 / shares.len().max(1) as f64,
        load_imbalance: if lo > 0.0 {
            hi / lo - 1.0
        } else {
            f64::INFINITY
        },
        load_share,
        figures: figures
            .iter()
            .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
            .collect(),
    };
    let json_path = dir.join("compare.json");
    let json = serde_json::to_string_pretty(&comparison).expect("comparison serializes");
    std::fs::write(&json_path, json).map_err(io_error(&json_path))?;
    let md_path = dir.join("compare.md");
    std::fs::write(&md_path, markdown(report, &comparison)).map_err(io_error(&md_path))?;
    Ok((md_path, comparison))
}

/// Body velocity of both engines over the whole run and over the last cycle.
fn velocity_figure(report: &EngineReport, stem: &Path) -> Result<Vec<PathBuf>, StudyError> {
    let run = &report.run;
    let t: Vec<f64> = run.frames.iter().map(|f| run.records[f.step].t).collect();
    let v3: Vec<f64> = run
        .frames
        .iter()
        .map(|f| run.records[f.step].velocity[1])
        .collect();
    let period = report.setup.actuators[0].drive.period();
    let t_end = t.last().copied().unwrap_or(0.0);
    let lines = |from: f64, shift: f64| -> Vec<Line> {
        let pick = |v: &[f64]| -> Vec<(f64, f64)> {
            t.iter()
                .zip(v)
                .filter(|(t, _)| **t >= from)
                .map(|(t, v)| ((t - shift) * 1e3, v * 1e3))
                .collect()
        };
        let mut l: Vec<Line> = vec![("3-D".into(), ENGINE_COLOUR, pick(&v3))];
        if let Some(rom) = &report.rom_velocity {
            l.push(("reduced-order model".into(), ROM_COLOUR, pick(rom)));
        }
        l
    };
    let last = t_end - period;
    write_line_figure(
        stem,
        &format!(
            "piezostep compare — {}: body velocity",
            report.summary.scene
        ),
        &[
            ("t (ms)".into(), "velocity (mm/s)".into(), lines(0.0, 0.0)),
            (
                "t in the last cycle (ms)".into(),
                "velocity (mm/s)".into(),
                lines(last - 1e-12, last),
            ),
        ],
    )
}

fn cell(v: Option<f64>) -> String {
    v.map_or("—".into(), |x| format!("{x:.6e}"))
}

fn markdown(report: &EngineReport, c: &Comparison) -> String {
    let s = &report.summary;
    let mut md = format!(
        "# {}: 3-D engine against the reduced-order model\n\n\
         Model `{}`, {} steps of {:e} s; the ROM from rest over the same time.\n\n\
         ![body velocity](compare_velocity.png)\n\n\
         ## Summary keys\n\n| key | 3-D | ROM | (3-D − ROM)/\\|ROM\\| |\n|---|---|---|---|\n",
        c.scene, s.model, s.steps, s.dt
    );
    for (k, v) in &c.keys {
        md += &format!(
            "| {k} | {} | {} | {} |\n",
            cell(v.engine_3d),
            cell(v.rom),
            v.relative
                .map_or("—".into(), |r| format!("{:+.3} %", r * 100.0))
        );
    }
    if let Some(e) = &s.rom_error {
        md += &format!("\nNo ROM result: {e}\n");
    }
    if let Some(g) = &s.rom_stage {
        md += &format!(
            "\nThe ROM is model B at this run's geometry: the stage {:.3} µm along y from where it was placed (mean over the last cycle), its centre of mass {:.3} mm above the contacts; its stack loads follow that travel and the friction's pitch moment.\n",
            g.travel * 1e6,
            g.com_height * 1e3
        );
    }
    if let Some(note) = &s.rom_note {
        md += &format!("\nROM note: {note}\n");
    }
    if !s.steady {
        md += "\n**Not steady**: the 3-D run's last two cycles still differ by more than the settling threshold; the 3-D figures describe a transient (raise `engine.cycles`).\n";
    }
    let e = &c.effects;
    md += &format!(
        "\n## What the 1-D model does not have\n\n\
         | effect | 3-D | 1-D |\n|---|---|---|\n\
         | yaw at the end | {:.3e} rad | 0 |\n\
         | lateral drift (x) | {:.3e} m | 0 |\n\
         | mean pitch | {:.3e} rad | 0 |\n\
         | mean roll | {:.3e} rad | 0 |\n\
         | sinking into the contacts | {:.3e} m | 0 |\n\
         | load imbalance (max/min share − 1) | {:.3e} | 0 |\n\n\
         | contact | load share | 1-D share | mean F_y (N) | stick fraction |\n|---|---|---|---|---|\n",
        e.yaw, e.lateral_drift, e.pitch, e.roll, e.sinking, c.load_imbalance
    );
    for k in &s.contacts {
        md += &format!(
            "| {} | {:.4} | {:.4} | {:.4e} | {:.4} |\n",
            k.name, k.load_share, c.equal_share, k.mean_friction_y, k.stick_fraction
        );
    }
    md
}
