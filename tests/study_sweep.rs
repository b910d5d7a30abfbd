//! Sweeps: the grid, agreement with single runs, resume, shards and merge,
//! and the dual-mode phase minimum.

mod common;
use common::plan_of;

use common::{piezostep, scene, scene_path};
use piezostep::job::engine::run_3d;
use piezostep::job::run_rom;
use piezostep::record::Summary;
use piezostep::study::{merge_sweeps, run_sweep, EngineChoice, Shard, SweepOptions};
use std::path::{Path, PathBuf};

fn options(scene: &str, varies: &[&str], engine: EngineChoice, out: &Path) -> SweepOptions {
    SweepOptions {
        scene: scene_path(scene),
        sets: vec![],
        varies: varies.iter().map(|v| v.to_string()).collect(),
        engine,
        shard: Shard::ALL,
        out: out.to_path_buf(),
        threads: None,
    }
}

/// The CSV as header + rows of fields.
fn read(path: &Path) -> (Vec<String>, Vec<Vec<String>>) {
    let mut r = csv::Reader::from_path(path).unwrap();
    let header = r.headers().unwrap().iter().map(String::from).collect();
    let rows = r
        .records()
        .map(|x| x.unwrap().iter().map(String::from).collect())
        .collect();
    (header, rows)
}

fn column(header: &[String], name: &str) -> usize {
    header
        .iter()
        .position(|h| h == name)
        .unwrap_or_else(|| panic!("no column {name}"))
}

#[test]
fn grid_rows_equal_single_runs_of_the_same_points() {
    let dir = tempfile::tempdir().unwrap();
    let opts = options(
        "stage.toml",
        &["drive.phase=0,0.5", "drive.frequency=±10%"],
        EngineChoice::Rom,
        dir.path(),
    );
    let outcome = run_sweep(&opts, |_, _| {}).unwrap();
    assert_eq!(outcome.grid.len(), 6);
    let (header, rows) = read(&outcome.csv);
    assert_eq!(rows.len(), 6);
    let base = scene("stage.toml", &[]);
    let f0 = base.drive.frequency;
    for (i, r) in rows.iter().enumerate() {
        // Point i: phase = i / 3 (slow axis), frequency = f0 (0.9, 1, 1.1)[i % 3].
        assert_eq!(r[0], i.to_string());
        let phase: f64 = r[column(&header, "drive.phase")].parse().unwrap();
        let f: f64 = r[column(&header, "drive.frequency")].parse().unwrap();
        assert_eq!(phase, [0.0, 0.5][i / 3]);
        assert!((f - f0 * [0.9, 1.0, 1.1][i % 3]).abs() < 1e-12 * f0);
        // The same point as a single run: identical numbers.
        let sc = scene(
            "stage.toml",
            &[
                &format!("drive.phase={phase}"),
                &format!("drive.frequency={f}"),
            ],
        );
        let single = Summary::new(
            &run_rom(&plan_of(&sc, &scene_path("stage.toml")), |_| {}).unwrap(),
            "",
            "",
        )
        .core;
        for (k, v) in single.fields() {
            let cell = &r[column(&header, &format!("rom_{k}"))];
            assert_eq!(
                cell,
                &v.map_or(String::new(), |x| format!("{x:e}")),
                "point {i} {k}"
            );
        }
    }
    // One thread or all: the same file.
    let one = tempfile::tempdir().unwrap();
    let serial = run_sweep(
        &SweepOptions {
            threads: Some(1),
            out: one.path().into(),
            ..opts
        },
        |_, _| {},
    )
    .unwrap();
    assert_eq!(
        std::fs::read(&serial.csv).unwrap(),
        std::fs::read(&outcome.csv).unwrap()
    );
}

#[test]
fn both_engines_rows_equal_single_3d_runs() {
    let dir = tempfile::tempdir().unwrap();
    let mut opts = options(
        "tripod.toml",
        &["drive.frequency=80,100"],
        EngineChoice::Both,
        dir.path(),
    );
    opts.sets = vec!["engine.cycles=3".into()];
    let outcome = run_sweep(&opts, |_, _| {}).unwrap();
    let (header, rows) = read(&outcome.csv);
    for r in &rows {
        let f = &r[column(&header, "drive.frequency")];
        let sc = scene(
            "tripod.toml",
            &["engine.cycles=3", &format!("drive.frequency={f}")],
        );
        let single = run_3d(&plan_of(&sc, &scene_path("tripod.toml")), |_| {})
            .unwrap()
            .summary;
        let cell = |name: String| r[column(&header, &name)].clone();
        for (k, v) in single.core.fields() {
            assert_eq!(
                cell(format!("3d_{k}")),
                v.map_or(String::new(), |x| format!("{x:e}")),
                "{k}"
            );
        }
        assert_eq!(
            cell("3d_steady".into()),
            if single.steady { "1" } else { "0" }
        );
        let rom = single.rom.unwrap();
        assert_eq!(
            cell("rom_mean_velocity".into()),
            format!("{:e}", rom.mean_velocity)
        );
        assert_eq!(
            cell("rel_mean_velocity".into()),
            format!("{:e}", single.relative_error["mean_velocity"])
        );
    }
}

#[test]
fn resume_keeps_finished_rows_and_computes_only_the_missing_points() {
    let dir = tempfile::tempdir().unwrap();
    let opts = options(
        "tripod.toml",
        &["drive.frequency=60:120:4"],
        EngineChoice::Rom,
        dir.path(),
    );
    let first = run_sweep(&opts, |_, _| {}).unwrap();
    let original = std::fs::read_to_string(&first.csv).unwrap();
    // Simulate an interruption: rows 2 and 3 not written, row 1 cut short;
    // and mark row 0 so a recomputation would show.
    let lines: Vec<&str> = original.lines().collect();
    let mean_velocity = lines[1].split(',').nth(2).unwrap();
    let marked = lines[1].replace(mean_velocity, "1e0");
    let cut = &lines[2][..lines[2].len() / 2];
    std::fs::write(&first.csv, format!("{}\n{marked}\n{cut}", lines[0])).unwrap();
    let second = run_sweep(&opts, |_, _| {}).unwrap();
    assert_eq!((second.resumed, second.computed), (1, 3));
    let resumed = std::fs::read_to_string(&second.csv).unwrap();
    let rlines: Vec<&str> = resumed.lines().collect();
    assert_eq!(rlines.len(), 5);
    assert_eq!(rlines[1], marked, "a finished row is kept, not recomputed");
    assert_eq!(
        rlines[2..],
        lines[2..],
        "the missing rows are computed as before"
    );
    // The scene edited since: a different sweep, refused (not resumed
    // with stale rows).
    let copy = dir.path().join("tripod_copy.toml");
    let text = std::fs::read_to_string(scene_path("tripod.toml")).unwrap();
    let text = text.replace(
        "../models/",
        &format!("{}/models/", env!("CARGO_MANIFEST_DIR")),
    );
    std::fs::write(&copy, &text).unwrap();
    let mut edited = options(
        "tripod.toml",
        &["drive.frequency=60:120:4"],
        EngineChoice::Rom,
        &dir.path().join("edit"),
    );
    edited.scene = copy.clone();
    run_sweep(&edited, |_, _| {}).unwrap();
    std::fs::write(&copy, text.replace("mu_k = 0.4", "mu_k = 0.41")).unwrap();
    let err = run_sweep(&edited, |_, _| {}).unwrap_err().to_string();
    assert!(err.contains("different sweep"), "{err}");
    // So is an edited URDF model (the scene unchanged): copy the model next
    // to the scene, sweep, change one inertia, sweep again.
    let models = dir.path().join("models");
    std::fs::create_dir_all(&models).unwrap();
    let urdf = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("models/tripod_stepper.urdf"),
    )
    .unwrap();
    std::fs::write(models.join("tripod_stepper.urdf"), &urdf).unwrap();
    let local = dir.path().join("tripod_local.toml");
    std::fs::write(
        &local,
        std::fs::read_to_string(scene_path("tripod.toml"))
            .unwrap()
            .replace("../models/", "models/"),
    )
    .unwrap();
    let mut model_edit = edited.clone();
    model_edit.scene = local;
    model_edit.out = dir.path().join("model_edit");
    run_sweep(&model_edit, |_, _| {}).unwrap();
    let changed = urdf.replacen("<mass value=\"", "<mass value=\"1", 1);
    assert_ne!(changed, urdf);
    std::fs::write(models.join("tripod_stepper.urdf"), changed).unwrap();
    let err = run_sweep(&model_edit, |_, _| {}).unwrap_err().to_string();
    assert!(
        err.contains("different sweep") && err.contains("files it reads"),
        "{err}"
    );
    // A different sweep in the same directory is refused.
    let other = options(
        "tripod.toml",
        &["drive.frequency=60:120:5"],
        EngineChoice::Rom,
        dir.path(),
    );
    let err = run_sweep(&other, |_, _| {}).unwrap_err().to_string();
    assert!(err.contains("different sweep"), "{err}");
}

#[test]
fn shards_partition_the_grid_and_merge_back_to_the_unsharded_sweep() {
    let root = tempfile::tempdir().unwrap();
    // 18 phases: values such as 4/17 that a JSON parser without
    // float_roundtrip reads back 1 ulp off, which made merge reject the
    // sweep's own rows (found by the Slurm test).
    let varies = ["drive.phase=0:1:18", "friction.mu_k=0.15,0.2"];
    let whole = root.path().join("whole");
    let full = run_sweep(
        &options("stage.toml", &varies, EngineChoice::Rom, &whole),
        |_, _| {},
    )
    .unwrap();
    let n = 3;
    let mut dirs: Vec<PathBuf> = Vec::new();
    let mut seen = vec![0; full.grid.len()];
    for i in 1..=n {
        let dir = root.path().join(format!("shard{i}"));
        let mut opts = options("stage.toml", &varies, EngineChoice::Rom, &dir);
        opts.shard = Shard { index: i, count: n };
        let o = run_sweep(&opts, |_, _| {}).unwrap();
        let (_, rows) = read(&o.csv);
        for r in rows {
            seen[r[0].parse::<usize>().unwrap()] += 1;
        }
        dirs.push(dir);
    }
    assert!(
        seen.iter().all(|&c| c == 1),
        "every point in exactly one shard: {seen:?}"
    );
    let merged = root.path().join("merged");
    merge_sweeps(&dirs, &merged).unwrap();
    assert_eq!(
        std::fs::read(merged.join("sweep.csv")).unwrap(),
        std::fs::read(whole.join("sweep.csv")).unwrap()
    );
    assert_eq!(
        std::fs::read(merged.join("sweep.json")).unwrap(),
        std::fs::read(whole.join("sweep.json")).unwrap()
    );
    // A missing shard is named, not silently merged.
    let err = merge_sweeps(&dirs[..2], &root.path().join("partial"))
        .unwrap_err()
        .to_string();
    assert!(err.contains("points missing"), "{err}");
    let twice = [dirs[0].clone(), dirs[0].clone(), dirs[1].clone()];
    let err = merge_sweeps(&twice, &root.path().join("twice"))
        .unwrap_err()
        .to_string();
    assert!(err.contains("given twice"), "{err}");
}

#[test]
fn dual_mode_phase_sweep_has_its_smallest_oscillation_at_one_half() {
    // Model B: the two tips' friction steps cancel at φ = ½ (MODEL §1B); the
    // p2p velocity there is rounding (measured 3e-12 m/s against 2.5e-3 m/s
    // at φ = 0; asserted < 1e-6 of it), and it rises on both sides.
    let dir = tempfile::tempdir().unwrap();
    let o = run_sweep(
        &options(
            "stage.toml",
            &["drive.phase=0:1:9"],
            EngineChoice::Rom,
            dir.path(),
        ),
        |_, _| {},
    )
    .unwrap();
    let (header, rows) = read(&o.csv);
    let p2p: Vec<f64> = rows
        .iter()
        .map(|r| r[column(&header, "rom_p2p_velocity")].parse().unwrap())
        .collect();
    let best = (0..p2p.len())
        .min_by(|&a, &b| p2p[a].total_cmp(&p2p[b]))
        .unwrap();
    assert_eq!(
        best,
        4,
        "φ = {} has the smallest oscillation: {p2p:?}",
        best as f64 / 8.0
    );
    assert!(p2p[4] < 1e-6 * p2p[0]);
    assert!(p2p[..4].windows(2).all(|w| w[1] < w[0]) && p2p[4..].windows(2).all(|w| w[1] > w[0]));
    // The 3-D stage agrees on the minimum (10 cycles: settled to < 1 % of
    // the φ = 0 oscillation, measured 0.5 % at φ = ½ with 20).
    let dir3 = tempfile::tempdir().unwrap();
    let mut opts = options(
        "stage.toml",
        &["drive.phase=0.25,0.5,0.75"],
        EngineChoice::Engine3d,
        dir3.path(),
    );
    opts.sets = vec!["engine.cycles=10".into()];
    let o = run_sweep(&opts, |_, _| {}).unwrap();
    let (header, rows) = read(&o.csv);
    let p3: Vec<f64> = rows
        .iter()
        .map(|r| r[column(&header, "3d_p2p_velocity")].parse().unwrap())
        .collect();
    assert!(
        p3[1] < 0.1 * p3[0] && p3[1] < 0.1 * p3[2],
        "3-D p2p over φ = ¼, ½, ¾: {p3:?}"
    );
}

#[test]
fn bad_sweep_arguments_are_input_errors_naming_the_argument() {
    let stage = scene_path("stage.toml");
    let stage = stage.to_str().unwrap();
    for (args, needle) in [
        (vec!["--vary", "drive.phase"], "expected KEY=SPEC"),
        (vec!["--vary", "drive.phase=0:1"], "start:stop:count"),
        (vec!["--vary", "drive.phase=0:1:0"], "count"),
        (vec!["--vary", "drive.phase=a,b"], "not a number"),
        (vec!["--vary", "drive.nonsense=1,2"], "nonsense"),
        (vec!["--vary", "drive.skew=0.1,0.5"], "drive.skew"),
        (
            vec!["--vary", "drive.phase=0,1", "--shard", "0/3"],
            "--shard 0/3",
        ),
        (
            vec!["--vary", "drive.phase=0,1", "--engine", "fast"],
            "rom, 3d or both",
        ),
        (
            vec!["--vary", "engine.friction_scale[1]=1,2"],
            "set the whole array first",
        ),
    ] {
        let dir = tempfile::tempdir().unwrap();
        let mut a = vec![
            "sweep",
            stage,
            "--quiet",
            "--out",
            dir.path().to_str().unwrap(),
        ];
        a.extend(args.iter());
        let o = piezostep(&a);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(needle), "{args:?}: {err}");
    }
}

/// Mean velocities (ROM, 3-D) per row of a `both` sweep.
fn mean_velocities(csv: &Path) -> Vec<(f64, f64)> {
    let (header, rows) = read(csv);
    let (r, e) = (
        column(&header, "rom_mean_velocity"),
        column(&header, "3d_mean_velocity"),
    );
    rows.iter()
        .map(|row| (row[r].parse().unwrap(), row[e].parse().unwrap()))
        .collect()
}

#[test]
fn tilt_and_contact_angle_sweeps_follow_the_reduced_order_trend() {
    // The shipped study scenes on three points each, 10 cycles (κ = 7 for
    // the stage): the 3-D v̄ moves the way model B's does between
    // neighbouring points, and stays within 3 % of it (measured within
    // 1 % at 20 cycles; the 2 % holds there, 3 % allows the
    // shorter run's unsettled remainder).
    for (study, vary) in [
        ("studies/leveling.toml", "track.tilt=-0.03,0,0.03"),
        (
            "studies/contact_angle.toml",
            "stage.contact_angle=0.6,0.9,1.2",
        ),
    ] {
        let dir = tempfile::tempdir().unwrap();
        let mut opts = options(study, &[vary], EngineChoice::Both, dir.path());
        opts.sets = vec!["engine.cycles=10".into()];
        let o = run_sweep(&opts, |_, _| {}).unwrap();
        let v = mean_velocities(&o.csv);
        for (rom, e3d) in &v {
            assert!(
                (e3d - rom).abs() < 0.03 * rom.abs(),
                "{study}: 3-D {e3d} vs ROM {rom}"
            );
        }
        for w in v.windows(2) {
            let (d_rom, d_3d) = (w[1].0 - w[0].0, w[1].1 - w[0].1);
            assert!(
                d_rom.abs() > 0.01 * w[0].0.abs(),
                "{study}: the ROM trend is not resolved: {v:?}"
            );
            assert!(
                d_rom.signum() == d_3d.signum(),
                "{study}: ROM and 3-D trends differ: {v:?}"
            );
        }
    }
}

#[test]
fn study_scenes_extend_their_base_scene() {
    let base = scene("stage.toml", &[]);
    let phase = scene("studies/phase.toml", &[]);
    assert_eq!(phase.drive, base.drive);
    assert_eq!(phase.stage, base.stage);
    assert_eq!(phase.name.as_deref(), Some("phase"));
    let (e, b) = (phase.engine.clone().unwrap(), base.engine.clone().unwrap());
    assert_eq!((e.cycles, b.cycles), (20, 30));
    // The base's model path is re-anchored to the study's directory.
    assert_eq!(e.model, "../../models/dual_stack_stage.urdf");
    assert_eq!(
        phase.study.unwrap().vary,
        vec!["drive.phase=0:1:11".to_string()]
    );
    // A missing base is named.
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.toml");
    std::fs::write(&bad, "extends = \"nowhere.toml\"\n").unwrap();
    let err = piezostep::scene::load_scene(&bad, &[])
        .unwrap_err()
        .to_string();
    assert!(err.contains("nowhere.toml"), "{err}");
    let looped = dir.path().join("loop.toml");
    std::fs::write(&looped, "extends = \"loop.toml\"\n").unwrap();
    let err = piezostep::scene::load_scene(&looped, &[])
        .unwrap_err()
        .to_string();
    assert!(err.contains("extends") && err.contains("loop"), "{err}");
}

#[test]
fn compare_reports_the_3d_run_against_the_rom_with_its_figure() {
    // The shipped tripod: v̄ within 1 % of model A (issue 3's tolerance;
    // measured +0.14 %), three equal load shares (centre of mass over the
    // tip centroid: three-point statics gives 1/3 each; 1 % allowed for the
    // contact springs), the figure beside the report.
    let dir = tempfile::tempdir().unwrap();
    let o = piezostep(&[
        "compare",
        scene_path("tripod.toml").to_str().unwrap(),
        "--quiet",
        "--out",
        dir.path().to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let c: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("compare.json")).unwrap())
            .unwrap();
    let rel = c["keys"]["mean_velocity"]["relative"].as_f64().unwrap();
    assert!(rel.abs() < 0.01, "v̄ 3-D vs ROM {rel}");
    let shares: Vec<f64> = c["load_share"]
        .as_object()
        .unwrap()
        .values()
        .map(|v| v.as_f64().unwrap())
        .collect();
    assert_eq!(shares.len(), 3);
    assert!((shares.iter().sum::<f64>() - 1.0).abs() < 1e-9);
    assert!(
        shares.iter().all(|s| (s - 1.0 / 3.0).abs() < 0.01 / 3.0),
        "{shares:?}"
    );
    assert!(c["load_imbalance"].as_f64().unwrap() < 0.01);
    let md = std::fs::read_to_string(dir.path().join("compare.md")).unwrap();
    assert!(md.contains("![body velocity](compare_velocity.png)"));
    let png = std::fs::read(dir.path().join("compare_velocity.png")).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
}

#[test]
fn plotting_takes_a_table_and_does_not_import_the_sweep() {
    // Data flows one way, sweep → table → plot (issue 13): the plot module
    // names no item of the sweep module.
    let plot = std::fs::read_to_string(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("src/study/plot.rs"),
    )
    .unwrap();
    for forbidden in ["super::sweep", "study::sweep", "crate::study::sweep"] {
        assert!(!plot.contains(forbidden), "plot.rs refers to {forbidden}");
    }
}
