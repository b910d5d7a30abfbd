//! `piezostep run` and `inspect` from the command line.

mod common;

use common::{piezostep, scene_path, SUMMARY_KEYS};

#[test]
fn run_writes_the_summary_with_rom_and_relative_errors() {
    let dir = tempfile::tempdir().unwrap();
    let scene = scene_path("tripod.toml");
    let o = piezostep(&[
        "run",
        scene.to_str().unwrap(),
        "--set",
        "engine.cycles=4",
        "--out",
        dir.path().to_str().unwrap(),
        "--json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    for key in SUMMARY_KEYS {
        assert!(j.get(key).is_some(), "missing {key}");
        assert!(j["rom"].get(key).is_some(), "rom lacks {key}");
    }
    // relative_error is (3-D − ROM)/|ROM| of the printed values.
    let (a, b) = (
        j["mean_velocity"].as_f64().unwrap(),
        j["rom"]["mean_velocity"].as_f64().unwrap(),
    );
    assert!(
        (j["relative_error"]["mean_velocity"].as_f64().unwrap() - (a - b) / b.abs()).abs() < 1e-12
    );
    for file in [
        "engine_body.csv",
        "engine_contacts.csv",
        "engine_summary.json",
    ] {
        assert!(dir.path().join(file).exists(), "{file}");
    }
    // The body CSV's velocity reproduces the summary's mean over the last
    // cycle (T = 0.01 s back from its last row).
    let mut rdr = csv::Reader::from_path(dir.path().join("engine_body.csv")).unwrap();
    let rows: Vec<csv::StringRecord> = rdr.records().map(|r| r.unwrap()).collect();
    let (t, y) = (
        |r: &csv::StringRecord| r[0].parse::<f64>().unwrap(),
        |r: &csv::StringRecord| r[2].parse::<f64>().unwrap(),
    );
    let n = rows.len();
    let start = rows
        .iter()
        .position(|r| (t(r) - (t(&rows[n - 1]) - 0.01)).abs() < 1e-9)
        .expect("a row one period before the last");
    let mean = (y(&rows[n - 1]) - y(&rows[start])) / 0.01;
    assert!((mean - a).abs() < 1e-9 * a.abs().max(1e-3), "{mean} vs {a}");
}

#[test]
fn run_rejects_a_time_step_too_large_for_the_waveform() {
    let scene = scene_path("stage.toml");
    // T = 2 ms: with event location (the shipped stage) at most T/50, with
    // fixed steps T/200.
    for (sets, limit) in [
        (vec!["engine.dt=1e-4"], "T/50"),
        (vec!["engine.dt=2e-5", "engine.min_dt=0"], "T/200"),
    ] {
        let mut args = vec!["run", scene.to_str().unwrap(), "--quiet"];
        for s in &sets {
            args.extend(["--set", s]);
        }
        let o = piezostep(&args);
        assert_eq!(o.status.code(), Some(2));
        let e = String::from_utf8_lossy(&o.stderr);
        assert!(
            e.contains("engine.dt") && e.contains(limit) && e.contains("stage.toml"),
            "{e}"
        );
    }
}

/// A voltage-driven tip is integrated by the engine step itself: event
/// location's T/50 does not apply to it, its fastest mode bounds the step
/// (tripod legs ω = 1501 rad/s: 0.05/ω = 3.3e-5 s; at 1e-4 s with event
/// location the run was 50 % off its ROM, silently).
#[test]
fn run_rejects_a_step_too_large_for_voltage_driven_tips() {
    let scene = scene_path("tripod_voltage.toml");
    for sets in [
        vec!["engine.dt=1e-4", "engine.min_dt=1e-6"],
        vec!["engine.dt=4e-5"],
    ] {
        let mut args = vec!["run", scene.to_str().unwrap(), "--quiet", "--no-rrd"];
        for s in &sets {
            args.extend(["--set", s]);
        }
        let o = piezostep(&args);
        assert_eq!(o.status.code(), Some(2), "{sets:?}");
        let e = String::from_utf8_lossy(&o.stderr);
        assert!(
            e.contains("engine.dt")
                && e.contains("0.05/ω = 3.331e-5 s")
                && e.contains("1501 rad/s")
                && e.contains("tripod_voltage.toml"),
            "{e}"
        );
    }
}

#[test]
fn inspect_prints_the_tree_and_drivable_joints() {
    let m = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("models/dual_stack_stage.urdf");
    let o = piezostep(&["inspect", m.to_str().unwrap()]);
    assert!(o.status.success());
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        out.contains("stage_float (floating)")
            && out.contains("drivable joints")
            && out.contains("stack_2_extension"),
        "{out}"
    );
    let bad = piezostep(&["inspect", "no/such.urdf"]);
    assert_eq!(bad.status.code(), Some(2));
}
