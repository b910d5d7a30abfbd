//! Joining the outputs of `sweep --shard I/N` runs into one sweep.

use super::grid::MAX_POINTS;
use super::sweep::{finished_rows, header, write_plots, write_rows, SweepManifest};
use super::{io_error, StudyError};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// A merged sweep.
#[derive(Clone, Debug)]
pub struct MergeOutcome {
    /// Points in the merged grid.
    pub points: usize,
    /// The merged CSV.
    pub csv: PathBuf,
    /// Its plots.
    pub plots: Vec<PathBuf>,
}

fn output_error(path: &Path, message: impl Into<String>) -> StudyError {
    StudyError::Output {
        path: path.display().to_string(),
        message: message.into(),
    }
}

fn manifest(dir: &Path) -> Result<SweepManifest, StudyError> {
    let path = dir.join("sweep.json");
    let text = std::fs::read_to_string(&path).map_err(io_error(&path))?;
    let m: SweepManifest = serde_json::from_str(&text)
        .map_err(|e| output_error(&path, format!("not a sweep manifest: {e}")))?;
    if let Some([index, count]) = m.shard {
        if index == 0 || count == 0 || index > count {
            return Err(output_error(
                &path,
                format!("shard [{index}, {count}]: a shard is [I, N] with 1 ≤ I ≤ N"),
            ));
        }
    }
    let len = m
        .axes
        .iter()
        .try_fold(1usize, |n, (_, v)| n.checked_mul(v.len()));
    if m.axes.is_empty() || len != Some(m.points) || m.points > MAX_POINTS {
        return Err(output_error(
            &path,
            format!(
                "points = {}: the product of the axes' value counts ({}), at most {MAX_POINTS}",
                m.points,
                len.map_or("overflows".into(), |n| n.to_string())
            ),
        ));
    }
    if let Some((key, _)) = m
        .axes
        .iter()
        .find(|(_, v)| v.iter().any(|x| !x.is_finite()))
    {
        return Err(output_error(
            &path,
            format!("axis {key}: every value a finite number"),
        ));
    }
    Ok(m)
}

/// A shard row's result cells: each empty (no result) or a finite number;
/// `3d_steady` empty, 0 or 1. A merged sweep holds nothing a sweep would
/// not have written.
fn check_cells(
    csv: &Path,
    header: &[String],
    axes: usize,
    row: &[String],
) -> Result<(), StudyError> {
    let results = axes + 1..header.len() - 1;
    for k in results {
        let cell = row[k].trim();
        let ok = if header[k] == "3d_steady" {
            matches!(cell, "" | "0" | "1")
        } else {
            cell.is_empty() || cell.parse::<f64>().is_ok_and(f64::is_finite)
        };
        if !ok {
            return Err(output_error(
                csv,
                format!(
                    "point {}, column {}: \"{}\" is not a result (empty or a finite number{})",
                    row[0],
                    header[k],
                    crate::text::short_text(cell, 40),
                    if header[k] == "3d_steady" {
                        ": 0 or 1"
                    } else {
                        ""
                    }
                ),
            ));
        }
    }
    Ok(())
}

/// Merge the sweep directories `inputs` (each with `sweep.json` and
/// `sweep.csv`, from shards of one sweep) into `out`. Every input must be a
/// shard of the same sweep, each shard may appear once, and together they
/// must hold every point exactly once; the result is the sweep as an
/// unsharded run writes it (rows sorted by point).
pub fn merge_sweeps(inputs: &[PathBuf], out: &Path) -> Result<MergeOutcome, StudyError> {
    let first = inputs
        .first()
        .ok_or_else(|| output_error(out, "nothing to merge: give the shard directories"))?;
    let reference = SweepManifest {
        shard: None,
        ..manifest(first)?
    };
    let grid = reference.grid();
    let header = header(&grid);
    let mut rows: BTreeMap<usize, Vec<String>> = BTreeMap::new();
    let mut shards_seen = Vec::new();
    for dir in inputs {
        let m = manifest(dir)?;
        if (SweepManifest {
            shard: None,
            ..m.clone()
        }) != reference
        {
            return Err(output_error(
                dir,
                format!("not a shard of the same sweep as {}", first.display()),
            ));
        }
        let [index, count] = m.shard.unwrap_or([1, 1]);
        if shards_seen.iter().any(|&(_, n)| n != count) || shards_seen.contains(&(index, count)) {
            return Err(output_error(
                dir,
                format!("shard {index}/{count} given twice or with a different shard count"),
            ));
        }
        shards_seen.push((index, count));
        let csv = dir.join("sweep.csv");
        for (i, r) in finished_rows(&csv, &header, &grid)? {
            check_cells(&csv, &header, grid.axes.len(), &r)?;
            if i % count != index - 1 {
                return Err(output_error(
                    &csv,
                    format!("point {i} does not belong to shard {index}/{count}"),
                ));
            }
            rows.insert(i, r);
        }
    }
    let missing: Vec<usize> = (0..grid.len()).filter(|i| !rows.contains_key(i)).collect();
    if !missing.is_empty() {
        let shown: Vec<String> = missing.iter().take(10).map(|i| i.to_string()).collect();
        let csvs: Vec<String> = inputs
            .iter()
            .map(|d| d.join("sweep.csv").display().to_string())
            .collect();
        return Err(output_error(
            out,
            format!(
                "{} of {} points missing (first: {}): no finished row for them in {}; finish or resume the shards that hold them",
                missing.len(),
                grid.len(),
                shown.join(", "),
                csvs.join(", ")
            ),
        ));
    }
    std::fs::create_dir_all(out).map_err(io_error(out))?;
    let csv = out.join("sweep.csv");
    write_rows(&csv, &header, rows.values())?;
    let json = serde_json::to_string_pretty(&reference).expect("manifest serializes");
    let manifest_path = out.join("sweep.json");
    std::fs::write(&manifest_path, json).map_err(io_error(&manifest_path))?;
    Ok(MergeOutcome {
        points: grid.len(),
        plots: write_plots(&csv, &reference, out)?,
        csv,
    })
}
