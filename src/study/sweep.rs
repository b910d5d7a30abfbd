//! Running a sweep: every grid point of the shard as a scene with `--set`
//! overrides, in parallel (rayon), one CSV row per point appended as it
//! finishes.
//!
//! Output directory: `sweep.json` (the manifest: scene, overrides, axes,
//! engine, shard, and a SHA-256 of every file the scene reads) and `sweep.csv` with the columns `point` (grid index),
//! one per varied key, then `rom_<key>`, `3d_<key>` and `rel_<key>`
//! ((3-D − ROM)/|ROM|) for the nine summary keys, `3d_steady` (1 if the 3-D
//! run ended in a steady cycle, 0 if its figures describe a transient), and
//! `error` (why a point has no result). Rows are appended in completion order and sorted by
//! `point` when the shard is complete; a rerun with the same arguments
//! keeps the finished rows and computes only the missing points.

use super::grid::{Axis, Grid, Shard};
use super::plot::SweepTable;
use super::{io_error, StudyError};
use crate::job::engine::run_3d;
use crate::job::run_rom;
use crate::record::{CoreSummary, Summary};
use crate::scene::{load_scene, Scene};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

/// Which engines a sweep runs at each point.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum EngineChoice {
    /// The reduced-order job only.
    Rom,
    /// The 3-D engine only.
    #[serde(rename = "3d")]
    Engine3d,
    /// Both, with their relative difference.
    Both,
}

impl EngineChoice {
    /// Parse `rom`, `3d` or `both`.
    pub fn parse(arg: &str) -> Result<Self, StudyError> {
        match arg {
            "rom" => Ok(Self::Rom),
            "3d" => Ok(Self::Engine3d),
            "both" => Ok(Self::Both),
            _ => Err(StudyError::Spec {
                arg: format!("--engine {arg}"),
                message: "expected rom, 3d or both".into(),
            }),
        }
    }
}

/// What to sweep.
#[derive(Clone, Debug)]
pub struct SweepOptions {
    /// Scene file.
    pub scene: PathBuf,
    /// `--set` overrides applied to every point before the varied keys.
    pub sets: Vec<String>,
    /// The `--vary KEY=SPEC` arguments.
    pub varies: Vec<String>,
    /// Engines to run.
    pub engine: EngineChoice,
    /// The slice of the grid to run.
    pub shard: Shard,
    /// Output directory.
    pub out: PathBuf,
    /// Worker threads (`None`: one per core).
    pub threads: Option<usize>,
}

/// The description of a sweep stored beside its CSV (`sweep.json`): a
/// resumed sweep must match it, and `merge` checks that shards agree.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SweepManifest {
    /// Scene file as given.
    pub scene: String,
    /// Common overrides.
    pub sets: Vec<String>,
    /// The scene as resolved (base scenes, overrides) before the varied
    /// keys: an edited scene file is a different sweep, not a resume.
    pub resolved: Scene,
    /// Varied keys and their values.
    pub axes: Vec<(String, Vec<f64>)>,
    /// Engines.
    pub engine: EngineChoice,
    /// Points in the whole grid.
    pub points: usize,
    /// `[I, N]` for a shard, `None` for the whole grid.
    pub shard: Option<[usize; 2]>,
    /// SHA-256 (hex) of each file the scene reads besides itself, by path:
    /// the URDF model, its meshes, `voltage.file`, `voltage.frf` (an edited
    /// model is a different sweep too). "missing" for a file not there.
    #[serde(default)]
    pub inputs: BTreeMap<String, String>,
}

impl SweepManifest {
    /// The grid it describes.
    pub fn grid(&self) -> Grid {
        Grid {
            axes: self
                .axes
                .iter()
                .map(|(key, values)| Axis {
                    key: key.clone(),
                    values: values.clone(),
                })
                .collect(),
        }
    }
}

/// A finished (or resumed) sweep.
#[derive(Clone, Debug)]
pub struct SweepOutcome {
    /// The grid.
    pub grid: Grid,
    /// Points of this shard.
    pub shard_points: usize,
    /// Points computed in this call.
    pub computed: usize,
    /// Points found finished in an earlier call.
    pub resumed: usize,
    /// Points with an error instead of a result.
    pub failed: usize,
    /// The CSV.
    pub csv: PathBuf,
    /// The plots written beside it (whole-grid sweeps over one or two keys).
    pub plots: Vec<PathBuf>,
}

/// The summary keys, in column order.
fn summary_keys() -> Vec<&'static str> {
    CoreSummary::default()
        .fields()
        .into_iter()
        .map(|(k, _)| k)
        .collect()
}

/// The CSV header of a grid.
pub fn header(grid: &Grid) -> Vec<String> {
    let mut h = vec!["point".to_string()];
    h.extend(grid.axes.iter().map(|a| a.key.clone()));
    for prefix in ["rom", "3d", "rel"] {
        h.extend(summary_keys().iter().map(|k| format!("{prefix}_{k}")));
    }
    h.push("3d_steady".into());
    h.push("error".into());
    h
}

/// The result columns of one point.
struct Outcome {
    rom: Option<CoreSummary>,
    engine: Option<CoreSummary>,
    steady: Option<bool>,
    relative: BTreeMap<String, f64>,
    error: Option<String>,
}

fn evaluate(scene: &Scene, path: &Path, engine: EngineChoice) -> Outcome {
    let empty = |error: String| Outcome {
        rom: None,
        engine: None,
        steady: None,
        relative: BTreeMap::new(),
        error: Some(error),
    };
    let plan = match crate::plan::Plan::resolve(scene, path) {
        Ok(plan) => plan,
        Err(e) => return empty(e.to_string()),
    };
    match engine {
        EngineChoice::Rom => match run_rom(&plan, |_| {}) {
            Ok(r) => Outcome {
                rom: Some(Summary::new(&r, "", "").core),
                engine: None,
                steady: None,
                relative: BTreeMap::new(),
                error: None,
            },
            Err(e) => empty(e.to_string()),
        },
        EngineChoice::Engine3d | EngineChoice::Both => match run_3d(&plan, |_| {}) {
            Ok(r) => {
                let both = engine == EngineChoice::Both;
                let s = r.summary;
                Outcome {
                    steady: Some(s.steady),
                    engine: Some(s.core),
                    rom: s.rom.filter(|_| both),
                    relative: if both {
                        s.relative_error
                    } else {
                        BTreeMap::new()
                    },
                    error: s.rom_error.filter(|_| both),
                }
            }
            Err(e) => empty(e.to_string()),
        },
    }
}

fn format_value(v: Option<f64>) -> String {
    v.map_or(String::new(), |x| format!("{x:e}"))
}

/// One CSV row: point, values, results.
fn row(grid: &Grid, i: usize, o: &Outcome) -> Vec<String> {
    let keys = summary_keys();
    let mut r = vec![i.to_string()];
    r.extend(grid.point(i).iter().map(|v| format!("{v}")));
    for s in [&o.rom, &o.engine] {
        let fields = s.as_ref().map(|c| c.fields());
        r.extend(
            keys.iter()
                .enumerate()
                .map(|(k, _)| format_value(fields.as_ref().and_then(|f| f[k].1))),
        );
    }
    r.extend(
        keys.iter()
            .map(|k| format_value(o.relative.get(*k).copied())),
    );
    r.push(o.steady.map_or(String::new(), |s| u8::from(s).to_string()));
    r.push(o.error.clone().unwrap_or_default().replace('\n', " "));
    r
}

/// Run (or resume) a sweep; `progress` is called once per finished point.
pub fn run_sweep(
    opts: &SweepOptions,
    progress: impl Fn(usize, usize) + Sync,
) -> Result<SweepOutcome, StudyError> {
    let base = load_scene(&opts.scene, &opts.sets)?;
    let axes = opts
        .varies
        .iter()
        .map(|v| Axis::parse(v, &base))
        .collect::<Result<Vec<_>, _>>()?;
    if axes.is_empty() {
        return Err(StudyError::Spec {
            arg: "sweep".into(),
            message: "nothing to vary: give --vary KEY=SPEC or use a scene with a [study] section"
                .into(),
        });
    }
    let grid = Grid::new(axes)?;
    // Every point of the shard must load before anything runs: a bad value
    // is an input error, not a row of errors.
    let scenes: Vec<(usize, Scene)> = (0..grid.len())
        .filter(|&i| opts.shard.contains(i))
        .map(|i| {
            let mut sets = opts.sets.clone();
            sets.extend(grid.sets(i));
            load_scene(&opts.scene, &sets).map(|s| (i, s))
        })
        .collect::<Result<_, _>>()?;
    let manifest = SweepManifest {
        scene: opts.scene.display().to_string(),
        sets: opts.sets.clone(),
        resolved: base.clone(),
        axes: grid
            .axes
            .iter()
            .map(|a| (a.key.clone(), a.values.clone()))
            .collect(),
        engine: opts.engine,
        points: grid.len(),
        shard: (opts.shard != Shard::ALL).then_some([opts.shard.index, opts.shard.count]),
        // A base scene that does not resolve has no inputs to fingerprint:
        // its points fail, each with the reason in its row.
        inputs: crate::plan::Plan::resolve(&base, &opts.scene)
            .map(|plan| input_fingerprints(&plan))
            .unwrap_or_default(),
    };
    std::fs::create_dir_all(&opts.out).map_err(io_error(&opts.out))?;
    check_manifest(&opts.out.join("sweep.json"), &manifest)?;
    let csv_path = opts.out.join("sweep.csv");
    let header = header(&grid);
    let done = finished_rows(&csv_path, &header, &grid)?;
    write_rows(&csv_path, &header, done.values())?;
    let pending: Vec<&(usize, Scene)> = scenes
        .iter()
        .filter(|(i, _)| !done.contains_key(i))
        .collect();
    let resumed = done.len();
    let file = std::fs::OpenOptions::new()
        .append(true)
        .open(&csv_path)
        .map_err(io_error(&csv_path))?;
    let writer = Mutex::new(csv::Writer::from_writer(file));
    let counter = std::sync::atomic::AtomicUsize::new(resumed);
    let total = scenes.len();
    let work = || {
        pending.par_iter().try_for_each(|(i, scene)| {
            let r = row(&grid, *i, &evaluate(scene, &opts.scene, opts.engine));
            let mut w = writer.lock().expect("no writer panicked");
            w.write_record(&r)
                .and_then(|_| w.flush().map_err(csv::Error::from))
                .map_err(|e| io_error(&csv_path)(std::io::Error::other(e)))?;
            drop(w);
            let n = counter.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
            progress(n, total);
            Ok::<(), StudyError>(())
        })
    };
    match opts.threads {
        Some(n) => rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build()
            .expect("a thread pool")
            .install(work)?,
        None => work()?,
    }
    drop(writer);
    // Complete: rewrite sorted by point, so the file does not depend on
    // which thread finished first.
    let rows = finished_rows(&csv_path, &header, &grid)?;
    write_rows(&csv_path, &header, rows.values())?;
    let error_column = header.len() - 1;
    let plots = if opts.shard == Shard::ALL {
        write_plots(&csv_path, &manifest, &opts.out)?
    } else {
        vec![]
    };
    Ok(SweepOutcome {
        plots,
        shard_points: total,
        computed: pending.len(),
        resumed,
        failed: rows
            .values()
            .filter(|r| !r[error_column].is_empty())
            .count(),
        csv: csv_path,
        grid,
    })
}

/// The numbers of a sweep's CSV (rows of `manifest`'s grid) as the table
/// the plots take.
pub fn read_table(csv: &Path, manifest: &SweepManifest) -> Result<SweepTable, StudyError> {
    let grid = manifest.grid();
    let header = header(&grid);
    let rows = finished_rows(csv, &header, &grid)?;
    let number = |s: &String| s.parse::<f64>().unwrap_or(f64::NAN);
    let keys: Vec<String> = grid.axes.iter().map(|a| a.key.clone()).collect();
    let values = (0..keys.len())
        .map(|k| rows.values().map(|r| number(&r[1 + k])).collect())
        .collect();
    let columns = header
        .iter()
        .enumerate()
        .skip(1 + keys.len())
        .map(|(c, name)| (name.clone(), rows.values().map(|r| number(&r[c])).collect()))
        .collect();
    Ok(SweepTable {
        keys,
        values,
        columns,
    })
}

/// The plots of a complete sweep, beside its CSV.
pub(crate) fn write_plots(
    csv: &Path,
    manifest: &SweepManifest,
    dir: &Path,
) -> Result<Vec<PathBuf>, StudyError> {
    let table = read_table(csv, manifest)?;
    let scene = Path::new(&manifest.scene)
        .file_stem()
        .map_or(String::new(), |s| s.to_string_lossy().into_owned());
    let title = format!("piezostep sweep — {scene} ({:?} engine)", manifest.engine)
        .replace("Engine3d", "3-D")
        .replace("Rom", "ROM")
        .replace("Both", "ROM and 3-D");
    super::plot::plot_sweep(&table, &title, dir)
}

/// The files a plan depends on besides its scene (the URDF and its
/// meshes, the voltage file, the measured coupling), and a SHA-256 of each.
fn input_fingerprints(plan: &crate::plan::Plan) -> BTreeMap<String, String> {
    let mut files: Vec<PathBuf> = Vec::new();
    if let Some(e) = &plan.engine {
        let model = e.model.clone();
        if let Ok(d) = crate::model::load_urdf(&model) {
            for link in &d.links {
                for g in link.collisions.iter().chain(&link.visuals) {
                    if let crate::model::Shape::Mesh(mesh, _) = &g.shape {
                        files.push(mesh.clone());
                    }
                }
            }
        }
        files.push(model);
    }
    files.extend(plan.inputs.file.iter().cloned());
    if let crate::plan::CouplingSource::Measured { file, .. } =
        &plan.device.nominal.actuators.coupling
    {
        files.push(file.clone());
    }
    files
        .into_iter()
        .map(|f| {
            let digest = std::fs::read(&f).map_or("missing".to_string(), |bytes| {
                Sha256::digest(&bytes)
                    .iter()
                    .map(|b| format!("{b:02x}"))
                    .collect()
            });
            (f.display().to_string(), digest)
        })
        .collect()
}

/// A manifest already in the directory must be this sweep's.
fn check_manifest(path: &Path, manifest: &SweepManifest) -> Result<(), StudyError> {
    if let Ok(text) = std::fs::read_to_string(path) {
        let old: SweepManifest = serde_json::from_str(&text).map_err(|e| StudyError::Output {
            path: path.display().to_string(),
            message: format!("not a sweep manifest: {e}"),
        })?;
        if &old != manifest {
            return Err(StudyError::Output {
                path: path.display().to_string(),
                message: "this directory holds a different sweep (scene file or its contents, the files it reads, overrides, axes, engine or shard differ); use another --out or remove it".into(),
            });
        }
    }
    let json = serde_json::to_string_pretty(manifest).expect("manifest serializes");
    std::fs::write(path, json).map_err(io_error(path))
}

/// The complete rows already in `path` (none if it does not exist), by
/// point. A row cut short by an interruption is dropped (and recomputed);
/// a row whose values are not the grid's is an error.
pub(crate) fn finished_rows(
    path: &Path,
    header: &[String],
    grid: &Grid,
) -> Result<BTreeMap<usize, Vec<String>>, StudyError> {
    let mut rows = BTreeMap::new();
    let Ok(file) = std::fs::File::open(path) else {
        return Ok(rows);
    };
    let mut reader = csv::ReaderBuilder::new().flexible(true).from_reader(file);
    let output_error = |message: String| StudyError::Output {
        path: path.display().to_string(),
        message,
    };
    let found: Vec<String> = reader
        .headers()
        .map_err(|e| output_error(e.to_string()))?
        .iter()
        .map(String::from)
        .collect();
    if found.as_slice() != header {
        return Err(output_error(
            "columns differ from this sweep's; use another --out or remove the file".into(),
        ));
    }
    let values_at =
        |i: usize| -> Vec<String> { grid.point(i).iter().map(|v| format!("{v}")).collect() };
    for record in reader.records() {
        let Ok(record) = record else { continue };
        if record.len() != header.len() {
            continue;
        }
        let r: Vec<String> = record.iter().map(String::from).collect();
        let Ok(i) = r[0].parse::<usize>() else {
            continue;
        };
        if i >= grid.len() || r[1..=grid.axes.len()] != values_at(i)[..] {
            return Err(output_error(format!(
                "row for point {i} has other values than this sweep's grid"
            )));
        }
        rows.insert(i, r);
    }
    Ok(rows)
}

/// Write `header` and `rows` to `path` (through a temporary file, so an
/// interruption never leaves a half-written file).
pub(crate) fn write_rows<'a>(
    path: &Path,
    header: &[String],
    rows: impl Iterator<Item = &'a Vec<String>>,
) -> Result<(), StudyError> {
    let tmp = path.with_extension("csv.tmp");
    let mut w =
        csv::Writer::from_path(&tmp).map_err(|e| io_error(&tmp)(std::io::Error::other(e)))?;
    let fail = |e: csv::Error| io_error(&tmp)(std::io::Error::other(e));
    w.write_record(header).map_err(fail)?;
    for r in rows {
        w.write_record(r).map_err(fail)?;
    }
    w.flush().map_err(io_error(&tmp))?;
    drop(w);
    std::fs::rename(&tmp, path).map_err(io_error(path))
}
