//! The command line: outputs, JSON keys, determinism, and clear errors with
//! non-zero exit codes for bad scenes and bad `--set` values.

mod common;

use common::{piezostep, scene_path, SUMMARY_KEYS};
use std::process::Output;

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn rom_writes_csv_and_json_and_json_mode_prints_only_json() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().to_str().unwrap();
    let scene = scene_path("stage.toml");
    let o = piezostep(&["rom", scene.to_str().unwrap(), "--out", out, "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let printed: serde_json::Value =
        serde_json::from_slice(&o.stdout).expect("stdout is JSON only");
    let written: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("summary.json")).unwrap())
            .unwrap();
    assert_eq!(printed, written);
    for key in SUMMARY_KEYS {
        assert!(printed.get(key).is_some(), "missing {key}");
    }
    // The printed velocity is the analytic dual-mode velocity (MODEL §4),
    // to the steady tolerance (1e-9 of the ~9 mm/s tip-velocity range).
    let v = printed["mean_velocity"].as_f64().unwrap();
    let median = printed["bounds"]["half_period_velocity"].as_f64().unwrap();
    assert!((v - median).abs() < 1e-10, "{v} vs {median}");
    for file in [
        "run.csv",
        "steady_cycle.csv",
        "switches.csv",
        "poincare.csv",
    ] {
        assert!(dir.path().join(file).exists(), "missing {file}");
    }
    // The steady-cycle CSV reproduces the summary: v̄ = Δy/T over the cycle.
    let mut rdr = csv::Reader::from_path(dir.path().join("steady_cycle.csv")).unwrap();
    let rows: Vec<csv::StringRecord> = rdr.records().map(|r| r.unwrap()).collect();
    let get = |r: &csv::StringRecord, i: usize| r[i].parse::<f64>().unwrap();
    let (first, last) = (&rows[0], &rows[rows.len() - 1]);
    let period = get(last, 0) - get(first, 0);
    assert!((period - 1.0 / 500.0).abs() < 1e-15);
    assert!(((get(last, 1) - get(first, 1)) / period - v).abs() < 1e-9 * v.abs());
}

#[test]
fn same_scene_gives_bit_identical_results() {
    let a = tempfile::tempdir().unwrap();
    let b = tempfile::tempdir().unwrap();
    let scene = scene_path("tripod.toml");
    for d in [&a, &b] {
        let o = piezostep(&[
            "rom",
            scene.to_str().unwrap(),
            "--out",
            d.path().to_str().unwrap(),
            "--quiet",
        ]);
        assert!(o.status.success(), "{}", stderr(&o));
    }
    for file in [
        "summary.json",
        "run.csv",
        "steady_cycle.csv",
        "switches.csv",
        "poincare.csv",
    ] {
        let x = std::fs::read(a.path().join(file)).unwrap();
        let y = std::fs::read(b.path().join(file)).unwrap();
        assert!(x == y, "{file} differs between runs");
    }
}

#[test]
fn poincare_reports_the_fixed_point_and_contraction() {
    let dir = tempfile::tempdir().unwrap();
    let scene = scene_path("tripod.toml");
    let o = piezostep(&[
        "poincare",
        scene.to_str().unwrap(),
        "--points",
        "11",
        "--out",
        dir.path().to_str().unwrap(),
        "--json",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let gamma = j["contraction"].as_f64().unwrap();
    assert!(gamma > 0.0 && gamma < 1.0);
    assert!(j["contraction_worst"].as_f64().unwrap() >= gamma);
    let lines = std::fs::read_to_string(dir.path().join("poincare.csv"))
        .unwrap()
        .lines()
        .count();
    assert_eq!(lines, 1 + 11 * 10, "header + 11 points × 10 offsets");
}

/// Run `rom` on a scene text (or shipped scene with sets); expect exit 2 and
/// a message containing every `needle`.
fn expect_error(scene: Option<&str>, sets: &[&str], needles: &[&str]) {
    let dir = tempfile::tempdir().unwrap();
    let path = match scene {
        Some(text) => {
            let p = dir.path().join("bad.toml");
            std::fs::write(&p, text).unwrap();
            p
        }
        None => scene_path("tripod.toml"),
    };
    let mut args = vec![
        "rom",
        path.to_str().unwrap(),
        "--out",
        dir.path().to_str().unwrap(),
        "--quiet",
    ];
    for s in sets {
        args.extend(["--set", s]);
    }
    let o = piezostep(&args);
    let msg = stderr(&o);
    assert_eq!(
        o.status.code(),
        Some(2),
        "expected exit 2 for {sets:?}: {msg}"
    );
    assert!(!msg.contains("panicked"), "{msg}");
    for n in needles {
        assert!(msg.contains(n), "message lacks '{n}': {msg}");
    }
}

#[test]
fn bad_set_values_name_the_key_and_what_is_allowed() {
    expect_error(
        None,
        &["drive.skew=1.2"],
        &["tripod.toml", "drive.skew", "0.01"],
    );
    expect_error(None, &["drive.skew=0.2"], &["drive.skew", "monotone"]);
    expect_error(
        None,
        &["drive.frequency=nan"],
        &["drive.frequency", "1e-3 to 1e6 Hz"],
    );
    expect_error(None, &["drive.frequency=-5"], &["drive.frequency"]);
    expect_error(
        None,
        &["drive.frequency=fast"],
        &["drive.frequency", "invalid type"],
    );
    expect_error(
        None,
        &["drive.frequncy=100"],
        &["drive.frequncy", "unknown field"],
    );
    expect_error(
        None,
        &["friction.mu_s=0.3"],
        &["friction.mu_s", "μ_s ≥ μ_k"],
    );
    expect_error(None, &["tripod.total_mass=0"], &["tripod.total_mass", "kg"]);
    expect_error(
        None,
        &["tripod.leg_mass=0.01"],
        &["tripod.leg_mass", "total_mass"],
    );
    expect_error(None, &["track.tilt=2"], &["track.tilt", "π/2"]);
    // Steeper than atan μ_k = atan 0.4 = 0.3805 rad, kinetic friction cannot
    // hold the sliding tripod: no steady state, refused by name (found by
    // tests/bad_input.rs: it used to fail in the Poincaré analysis, exit 1).
    expect_error(
        None,
        &["track.tilt=-0.385"],
        &["track.tilt", "μ_k × contact load"],
    );
    expect_error(None, &["track.tilt=0.385"], &["track.tilt", "slides away"]);
    // Counts have ceilings (a 2⁶³ − 1 point map aborted on allocation).
    expect_error(
        None,
        &["analysis.poincare_points=9223372036854775807"],
        &["analysis.poincare_points", "an integer from 3 to 100000"],
    );
    expect_error(
        None,
        &["drive.direction=2"],
        &["drive.direction", "1 or -1"],
    );
    expect_error(None, &["drive.phase=1.5"], &["drive.phase"]);
    expect_error(
        None,
        &["tripod.tip=voltage", "tripod.leg.k2=-100"],
        &["tripod.leg.k2", "1 + K₁ + K₂ M_t/3 > 0"],
    );
    expect_error(
        None,
        &["tripod.tip=hydraulic"],
        &["tripod.tip", "unknown variant"],
    );
    expect_error(
        None,
        &["analysis.sensitivity_keys=[\"drive.waveform\"]"],
        &["analysis.sensitivity_keys", "numeric"],
    );
    expect_error(None, &["noequals"], &["--set noequals", "key=value"]);
    expect_error(None, &["drive.frequency.x=1"], &["drive.frequency.x"]);
}

#[test]
fn bad_scene_files_name_the_file_and_the_problem() {
    let ok = std::fs::read_to_string(scene_path("stage.toml")).unwrap();
    expect_error(
        Some("device = \"stage\"\n[drive\nfrequency = 1"),
        &[],
        &["bad.toml", "not a valid TOML"],
    );
    expect_error(
        Some(&ok.replace("device = \"stage\"", "device = \"hexapod\"")),
        &[],
        &["bad.toml", "device", "unknown variant"],
    );
    expect_error(
        Some(&ok.replace("mass = 0.006", "mass = -0.006")),
        &[],
        &["bad.toml", "stage.mass", "> 0 kg"],
    );
    expect_error(
        Some(&ok.replace("contact_angle = 0.908", "contact_angle = 0")),
        &[],
        &["stage.contact_angle"],
    );
    expect_error(
        Some(&ok.replace("amplitude = 3e-6", "")),
        &[],
        &["bad.toml", "drive", "missing field `amplitude`"],
    );
    expect_error(
        Some(&ok.replace("[stage]", "[stage]\ngroove = 1")),
        &[],
        &["stage.groove", "unknown field"],
    );
    expect_error(
        Some(&ok.replace("# preload = [0.0294, 0.0294]", "preload = [-1.0, 0.03]")),
        &[],
        &["stage.preload[0]", "≥ 0 N"],
    );
}

#[test]
fn missing_scene_file_is_a_clear_error() {
    let o = piezostep(&["rom", "no/such/scene.toml", "--quiet"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("no/such/scene.toml") && stderr(&o).contains("cannot read"));
}

#[test]
fn rom_rejects_a_stage_geometry_it_cannot_model() {
    // Each refusal names the scene, the key and what is allowed: a stage
    // so tall that the largest static friction's moment unloads a stack
    // (h/L · μ_s (P₁ + P₂)/sin γ_c ≥ the lesser load: above 15.8 mm here),
    // a negative height, loads that follow the friction under a law or tip
    // mode whose integrator takes fixed loads, and a travel that moves the
    // whole weight past a stack.
    let cases: [(&str, &[&str], &str); 5] = [
        (
            "stage.toml",
            &["stage.com_height=0.02"],
            "leaves both loaded",
        ),
        ("stage.toml", &["stage.com_height=-1e-3"], "a height ≥ 0 m"),
        (
            "stage.toml",
            &["stage.com_height=4e-3", "friction.law=\"stribeck\""],
            "friction.law = \"coulomb\"",
        ),
        (
            "stage_voltage.toml",
            &["stage.com_height=4e-3"],
            "stage.tip = \"kinematic\"",
        ),
        (
            "stage.toml",
            &["stage.travel=0.007"],
            "leaves both stacks loaded",
        ),
    ];
    for (name, sets, allowed) in cases {
        let scene = common::scene_path(name);
        let mut args = vec!["rom", scene.to_str().unwrap(), "--quiet", "--no-rrd"];
        for s in sets {
            args.extend(["--set", s]);
        }
        let o = piezostep(&args);
        assert_eq!(o.status.code(), Some(2), "{sets:?} was accepted");
        let e = String::from_utf8_lossy(&o.stderr);
        let key = sets[0].split('=').next().unwrap();
        assert!(
            e.contains(key) && e.contains(allowed) && e.contains(name),
            "{sets:?}: {e}"
        );
    }
}
