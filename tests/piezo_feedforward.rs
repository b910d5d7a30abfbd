//! Feedforward inputs against the modal tip models (MODEL §3–4), played by
//! the 200 kHz DAC of the shipped scenes. "Tracking error" is the steady
//! `max |y − y_d|` over a period as a fraction of the stroke, the tip
//! simulated (Newmark, T/4000) with a *prescribed* body motion — at rest,
//! or the steady cycle of the prescribed-tip model with its friction.

mod common;
use common::plan_of;

use common::{piezostep, scene, scene_path};
use piezostep::job::run_rom;
use piezostep::job::voltage::{actuator_plant, feedforward_job, model_frf};
use piezostep::scene::InputName;

fn tracking(name: &str, sets: &[&str], input: InputName) -> (Vec<f64>, Vec<f64>) {
    let sc = scene(name, sets);
    let (_, s) = feedforward_job(&plan_of(&sc, &scene_path(name)), input).expect("feedforward");
    (s.tracking_unloaded, s.tracking_loaded)
}

#[test]
fn inversion_tracks_within_one_percent_and_the_static_gain_does_not() {
    // Tripod legs, body at rest: V_piezo inverts the mode; what is left is
    // the DAC's linear interpolation at 200 kHz (measured 1e-6 of the stroke).
    // V_DC ignores the 239 Hz resonance that the 100 Hz drive's harmonics
    // excite: measured 36 % of the stroke.
    let (inv, _) = tracking("tripod_voltage.toml", &[], InputName::Inverse);
    let (dc, _) = tracking("tripod_voltage.toml", &[], InputName::Dc);
    assert!(inv[0] < 0.01, "V_piezo: {}", inv[0]);
    assert!(dc[0] > 0.1, "V_DC: {}", dc[0]);
    assert!(
        dc[0] > 100.0 * inv[0],
        "V_DC {} vs V_piezo {}",
        dc[0],
        inv[0]
    );
}

#[test]
fn friction_feedforward_reduces_the_loaded_tracking_error() {
    // Under the steady load of the prescribed-tip cycle (K₁ÿ_b + K₂F/3,
    // about 100 m/s² against ω²y ≈ 225 m/s²) V_piezo alone misses by tens of
    // per cent; V_friction cancels exactly that load, so only the DAC error
    // is left. Stage stacks: the load (K₁ F ≈ 25 m/s² against ω² y ≈ 1000
    // m/s²) is smaller, the gain still clear.
    let (_, inv) = tracking("tripod_voltage.toml", &[], InputName::Inverse);
    let (_, ff) = tracking("tripod_voltage.toml", &[], InputName::InverseFriction);
    assert!(
        inv[0] > 0.1 && ff[0] < 0.01,
        "inverse {} vs inverse+friction {}",
        inv[0],
        ff[0]
    );
    let (_, inv) = tracking("stage_voltage.toml", &[], InputName::Inverse);
    let (_, ff) = tracking("stage_voltage.toml", &[], InputName::InverseFriction);
    for i in 0..2 {
        assert!(
            ff[i] < 0.25 * inv[i],
            "stack {}: inverse {} vs inverse+friction {}",
            i + 1,
            inv[i],
            ff[i]
        );
    }
}

#[test]
fn optimal_inverse_with_coupling_beats_the_static_gain_and_the_uncoupled_inverse() {
    // Stacks at 4147/6150 Hz with κ = 0.05 coupling, 500 Hz drive: V_DC
    // misses the resonances' dynamic gain (measured 0.8 % / 0.4 %), the
    // per-stack inverse misses the coupling (0.02 % / 0.04 %), the optimal
    // inverse has both; its residual is the 3 kHz cut-off of Q (the drive's
    // harmonics above it) — measured 0.005 %.
    let (opt, _) = tracking("stage_voltage.toml", &[], InputName::Optimal);
    let (dc, _) = tracking("stage_voltage.toml", &[], InputName::Dc);
    let (inv, _) = tracking("stage_voltage.toml", &[], InputName::Inverse);
    for i in 0..2 {
        assert!(
            opt[i] < 0.2 * dc[i],
            "stack {}: optimal {} vs V_DC {}",
            i + 1,
            opt[i],
            dc[i]
        );
        assert!(
            opt[i] < inv[i],
            "stack {}: optimal {} vs inverse {}",
            i + 1,
            opt[i],
            inv[i]
        );
    }
    // Without coupling the per-stack inverse is exact up to the DAC (400
    // samples per period: measured 1.06e-5 of the stroke), ten times below
    // its coupled error: the coupling, not the solve, is what it missed.
    let (inv0, _) = tracking(
        "stage_voltage.toml",
        &["voltage.coupling=[0,0]"],
        InputName::Inverse,
    );
    for i in 0..2 {
        assert!(
            inv0[i] < 3e-5 && inv0[i] < 0.2 * inv[i],
            "{inv0:?} vs {inv:?}"
        );
    }
}

#[test]
fn optimal_inverse_from_a_measured_response_matches_the_model_design() {
    // The model's own FRF written as a "measured" table (4001 rows to 4·f₂)
    // and read back: the design from data must play the same voltages to
    // the table's interpolation error (linear in frequency, 6 Hz rows).
    let dir = tempfile::tempdir().unwrap();
    let sc = scene("stage_voltage.toml", &[]);
    let path = scene_path("stage_voltage.toml");
    let plant = actuator_plant(&plan_of(&sc, &path).device.nominal.actuators).unwrap();
    let frf = dir.path().join("frf.csv");
    model_frf(&plant, 24_600.0, 4001).write(&frf).unwrap();
    let (model, _) = feedforward_job(&plan_of(&sc, &path), InputName::Optimal).unwrap();
    let sets = [format!("voltage.frf=\"{}\"", frf.display())];
    let sets: Vec<&str> = sets.iter().map(|s| s.as_str()).collect();
    let measured_scene = scene("stage_voltage.toml", &sets);
    let (data, s) = feedforward_job(&plan_of(&measured_scene, &path), InputName::Optimal).unwrap();
    assert!(s.coupling.starts_with("measured"));
    let peak = model[0].range().1;
    for (a, b) in model.iter().zip(&data) {
        let diff = a
            .values
            .iter()
            .zip(&b.values)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f64::max);
        assert!(diff < 1e-3 * peak, "max difference {diff} V of {peak} V");
    }
}

#[test]
fn feedforward_csv_plays_back_bit_identically_and_limits_are_reported() {
    // The CSV holds every f64 in full (`{:e}`), so a scene playing it
    // (`input = "file"`) gives exactly the result of the computed input.
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("v.csv");
    let out = piezostep(&[
        "feedforward",
        scene_path("tripod_voltage.toml").to_str().unwrap(),
        "--method",
        "inverse+friction",
        "--out",
        csv.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(csv.with_extension("json")).unwrap())
            .unwrap();
    assert_eq!(json["samples"], 2000);
    let computed = scene("tripod_voltage.toml", &["simulation.max_cycles=60"]);
    let file = format!("voltage.file=\"{}\"", csv.display());
    let played = scene(
        "tripod_voltage.toml",
        &["simulation.max_cycles=60", "tripod.input=file", &file],
    );
    let path = scene_path("tripod_voltage.toml");
    let a = run_rom(&plan_of(&computed, &path), |_| {}).unwrap();
    let b = run_rom(&plan_of(&played, &path), |_| {}).unwrap();
    assert_eq!(
        a.metrics.mean_velocity.to_bits(),
        b.metrics.mean_velocity.to_bits()
    );
    // A range narrower than the ±50 V the legs need: reported, then clipped.
    let narrow = ["--set", "voltage.range=[-20,20]"];
    let mut args = vec![
        "feedforward",
        path.to_str().unwrap(),
        "--method",
        "inverse",
        "--out",
        csv.to_str().unwrap(),
    ];
    args.extend(narrow);
    let out = piezostep(&args);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("outside the actuator range -20 … 20 V") && text.contains("not clipped"),
        "{text}"
    );
    args.push("--clip");
    let out = piezostep(&args);
    assert!(String::from_utf8_lossy(&out.stdout).contains("(clipped)"));
    let clipped = std::fs::read_to_string(&csv).unwrap();
    let max = clipped
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(1).unwrap().parse::<f64>().unwrap().abs())
        .fold(0.0, f64::max);
    assert_eq!(max, 20.0);
}

#[test]
fn bad_voltage_inputs_are_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.csv");
    std::fs::write(&bad, "time_s,v1_V\n0,1\n0.001,2\n").unwrap();
    let path = scene_path("tripod_voltage.toml");
    let cases: Vec<(Vec<String>, &str)> = vec![
        (
            vec![
                "tripod.input=file".into(),
                format!("voltage.file=\"{}\"", bad.display()),
            ],
            "at least 8 samples",
        ),
        (vec!["tripod.input=file".into()], "voltage.file"),
        (vec!["voltage.dac_rate=1000".into()], "voltage.dac_rate"),
        (
            vec!["tripod.input=optimal".into(), "voltage.dac_rate=0".into()],
            "voltage.dac_rate",
        ),
    ];
    for (sets, needle) in cases {
        let mut args = vec![
            "rom".to_string(),
            path.display().to_string(),
            "--quiet".into(),
            "--no-rrd".into(),
        ];
        args.push("--out".into());
        args.push(dir.path().display().to_string());
        for s in &sets {
            args.push("--set".into());
            args.push(s.clone());
        }
        let refs: Vec<&str> = args.iter().map(|s| s.as_str()).collect();
        let out = piezostep(&refs);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{sets:?}: {err}");
        assert!(
            err.contains(needle) && (err.contains("tripod_voltage") || err.contains("bad.csv")),
            "{sets:?}: {err}"
        );
    }
}
