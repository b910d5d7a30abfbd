//! Rerun recordings: the `.rrd` files `run` and `rom` write are opened with
//! the official Python SDK (`tests/rrd_check.py`, rerun-sdk of the `rerun`
//! crate's minor version, installed by `.ci/run` from
//! `tests/requirements.txt`): the expected entities and components exist, a
//! default layout is stored, and every logged time series equals the CSV
//! column at the same time within 1e-9 (they are the same f64 values; the
//! tolerance only allows for a lossy path, which there should not be).

mod common;

use common::{piezostep, scene_path};
use piezostep::model::load_urdf;
use serde_json::{json, Value};
use std::collections::BTreeMap;
use std::path::Path;

const TOLERANCE: f64 = 1e-9;

/// Run `rrd_check.py` on a spec; panics with its output on failure. A
/// missing Python SDK is a failure too (with the command that installs it):
/// the recording is part of what every run promises.
fn check(spec: &Value, dir: &Path) {
    let file = dir.join("rrd_spec.json");
    std::fs::write(&file, serde_json::to_string_pretty(spec).unwrap()).unwrap();
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/rrd_check.py");
    let out = std::process::Command::new("python3")
        .arg(&script)
        .arg(&file)
        .output()
        .expect("python3 runs");
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    if text.contains("No module named 'rerun'") || text.contains("could not be imported") {
        panic!("the Python Rerun SDK is missing: pip install -r tests/requirements.txt\n{text}");
    }
    assert!(out.status.success(), "rrd_check.py failed:\n{text}");
    eprintln!("{text}");
}

fn components(list: &[&str]) -> Value {
    json!(list)
}

fn series(entity: String, csv: &Path, column: &str, name: Option<&str>) -> Value {
    json!({
        "entity": entity,
        "csv": csv.display().to_string(),
        "column": column,
        "where": name.map(|n| json!({ "name": n })),
        "tolerance": TOLERANCE,
    })
}

#[test]
fn engine_recording_has_the_model_contacts_and_csv_values() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("tripod");
    let o = piezostep(&[
        "run",
        scene_path("tripod.toml").to_str().unwrap(),
        "--set",
        "engine.cycles=4",
        "--log-every",
        "25",
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let rrd = out.join("tripod.rrd");
    assert!(rrd.is_file(), "run writes DIR/<scene>.rrd by default");
    let summary: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("engine_summary.json")).unwrap())
            .unwrap();
    let contacts: Vec<String> = summary["contacts"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c["name"].as_str().unwrap().to_string())
        .collect();
    assert_eq!(contacts.len(), 3, "three tripod legs touch the track");
    let mut entities: BTreeMap<String, Value> = BTreeMap::new();
    entities.insert("/world".into(), components(&["ViewCoordinates:xyz"]));
    entities.insert("/world/track".into(), components(&["Boxes3D:half_sizes"]));
    let model =
        load_urdf(&Path::new(env!("CARGO_MANIFEST_DIR")).join("models/tripod_stepper.urdf"))
            .unwrap();
    for link in &model.links {
        entities.insert(
            format!("/world/links/{}", link.name),
            components(&["Transform3D:translation", "Transform3D:quaternion"]),
        );
        for v in &link.visuals {
            let shape = match v.shape {
                piezostep::model::Shape::Cuboid(_) => "Boxes3D:half_sizes",
                piezostep::model::Shape::Sphere(_) => "Ellipsoids3D:half_sizes",
                _ => continue,
            };
            let name = v.name.clone().unwrap();
            entities.insert(
                format!("/world/links/{}/{name}", link.name),
                components(&[shape]),
            );
        }
    }
    let body = out.join("engine_body.csv");
    let contacts_csv = out.join("engine_contacts.csv");
    let mut checks = vec![
        series("/plots/velocity/body".into(), &body, "vy", None),
        series("/plots/velocity/rom".into(), &body, "rom_vy", None),
    ];
    for c in &contacts {
        let base = format!("/world/contacts/{c}");
        entities.insert(
            base.clone(),
            components(&["Points3D:positions", "Points3D:colors"]),
        );
        for arrow in ["normal", "friction"] {
            entities.insert(
                format!("{base}/{arrow}"),
                components(&["Arrows3D:vectors", "Arrows3D:origins"]),
            );
        }
        entities.insert(format!("/states/{c}"), components(&["StateChange:state"]));
        for (path, column) in [
            ("tip", "tip_vy"),
            ("force/normal", "normal"),
            ("force/friction", "fy"),
            ("stick", "stick"),
        ] {
            checks.push(series(
                format!("/plots/{path}/{c}"),
                &contacts_csv,
                column,
                Some(c),
            ));
        }
    }
    for e in ["/poincare/rom/offset_0", "/poincare/3d"] {
        entities.insert(e.into(), components(&["Points2D:positions"]));
    }
    entities.insert("/summary".into(), components(&["TextDocument:text"]));
    // The body link's frame moves with the centre of mass (no rotation to
    // speak of: yaw ~1e-6 rad); 1e-7 m covers the f32 transform (ε·y ≈ 3e-10 m)
    // and yaw × lever arm (~1e-6 × 0.02 m).
    let transforms = json!([{
        "entity": "/world/links/body", "csv": body.display().to_string(),
        "column": "y", "axis": 1, "tolerance": 1e-7,
    }]);
    // 4 cycles × 1000 steps (100 Hz, dt 1e-5 s) / 25, plus the row at t = 0.
    check(
        &json!({
            "rrd": rrd, "entities": entities, "series": checks,
            "transforms": transforms, "min_rows": 161,
        }),
        dir.path(),
    );
}

#[test]
fn rom_recording_has_the_run_csv_values() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("stage");
    let o = piezostep(&[
        "rom",
        scene_path("stage.toml").to_str().unwrap(),
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let run = out.join("run.csv");
    let mut entities: BTreeMap<String, Value> = BTreeMap::new();
    let mut checks = vec![
        series("/plots/velocity/rom".into(), &run, "v", None),
        series("/plots/position/rom".into(), &run, "y", None),
    ];
    for i in 1..=2 {
        entities.insert(format!("/states/c{i}"), components(&["StateChange:state"]));
        for (path, column) in [
            ("tip", "u"),
            ("force/friction", "friction"),
            ("stick", "stick"),
        ] {
            checks.push(series(
                format!("/plots/{path}/c{i}"),
                &run,
                &format!("c{i}_{column}"),
                None,
            ));
        }
    }
    entities.insert(
        "/poincare/rom/offset_0".into(),
        components(&["Points2D:positions"]),
    );
    entities.insert(
        "/poincare/diagonal".into(),
        components(&["LineStrips2D:strips"]),
    );
    entities.insert("/summary".into(), components(&["TextDocument:text"]));
    check(
        &json!({ "rrd": out.join("stage.rrd"), "entities": entities, "series": checks, "min_rows": 100 }),
        dir.path(),
    );
}

#[test]
fn no_rrd_writes_no_recording_and_bad_connect_url_is_an_input_error() {
    let dir = tempfile::tempdir().unwrap();
    let scene = scene_path("tripod.toml");
    let o = piezostep(&[
        "run",
        scene.to_str().unwrap(),
        "--set",
        "engine.cycles=2",
        "--no-rrd",
        "--quiet",
        "--out",
        dir.path().to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(dir.path().join("engine_body.csv").is_file());
    assert!(
        !dir.path().join("tripod.rrd").exists(),
        "--no-rrd must not write a recording"
    );
    let o = piezostep(&[
        "run",
        scene.to_str().unwrap(),
        "--set",
        "engine.cycles=2",
        "--no-rrd",
        "--connect",
        "http://nowhere",
        "--quiet",
        "--out",
        dir.path().to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("--connect http://nowhere") && err.contains("rerun+http://"),
        "{err}"
    );
    let o = piezostep(&[
        "run",
        scene.to_str().unwrap(),
        "--log-every",
        "0",
        "--quiet",
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("log_every"), "{err}");
}

#[test]
fn view_opens_a_recording_in_the_viewer_and_rejects_other_files() {
    let dir = tempfile::tempdir().unwrap();
    let rrd = dir.path().join("x.rrd");
    std::fs::write(&rrd, b"").unwrap();
    // A stand-in viewer that prints its arguments.
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_piezostep"))
        .args(["view", rrd.to_str().unwrap()])
        .env("PIEZOSTEP_RERUN", "echo")
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(
        String::from_utf8_lossy(&o.stdout).trim(),
        rrd.to_str().unwrap()
    );
    let o = piezostep(&["view", scene_path("tripod.toml").to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("not a recording"));
    let o = piezostep(&["view", dir.path().join("missing.rrd").to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("no such recording"));
}
