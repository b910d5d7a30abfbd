//! Rerun recordings: the `.rrd` files `run` and `rom` write are opened with
//! the official Python SDK (`tests/rrd_check.py`, rerun-sdk of the `rerun`
//! crate's minor version, installed by `.ci/run` from
//! `tests/requirements.txt`): the expected entities and components exist, a
//! default layout is stored, and every logged time series equals the CSV
//! column at the same time within 1e-9 (they are the same f64 values; the
//! tolerance only allows for a lossy path, which there should not be).

mod common;

use common::{free_port, piezostep, scene_path};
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

/// `piezostep run scenes/tripod.toml --quiet --out OUT` with `extra`
/// options and `cycles` driven cycles, as a command (callers may add env).
fn tripod_run(out: &Path, cycles: usize, extra: &[&str]) -> std::process::Command {
    let mut c = std::process::Command::new(env!("CARGO_BIN_EXE_piezostep"));
    c.args([
        "run",
        scene_path("tripod.toml").to_str().unwrap(),
        "--quiet",
    ])
    .args(["--set", &format!("engine.cycles={cycles}")])
    .args(["--out", out.to_str().unwrap()])
    .args(extra);
    c
}

fn output(mut c: std::process::Command) -> std::process::Output {
    c.output().expect("binary runs")
}

#[test]
fn engine_recording_has_the_model_contacts_and_csv_values() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("tripod");
    let o = output(tripod_run(&out, 4, &["--log-every", "2"]));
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
    for e in [
        "/poincare/rom/offset_0",
        "/poincare/3d/offset_0",
        "/poincare/3d_iterates",
    ] {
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
    // 4 cycles × 100 base steps (100 Hz, dt 1e-4 s) / 2, plus the row at t = 0.
    check(
        &json!({
            "rrd": rrd, "entities": entities, "series": checks,
            "transforms": transforms, "min_rows": 201,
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
    let o = output(tripod_run(dir.path(), 2, &["--no-rrd"]));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(dir.path().join("engine_body.csv").is_file());
    assert!(
        !dir.path().join("tripod.rrd").exists(),
        "--no-rrd must not write a recording"
    );
    let o = output(tripod_run(
        dir.path(),
        2,
        &["--no-rrd", "--connect", "http://nowhere"],
    ));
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

#[test]
fn connect_streams_the_recording_to_a_running_rerun_server() {
    // A real Rerun server (the `rerun` CLI of the Python SDK) saving what it
    // receives; piezostep streams to it with --connect and no file of its own.
    let dir = tempfile::tempdir().unwrap();
    let port = free_port();
    let saved = dir.path().join("received.rrd");
    let mut command = std::process::Command::new("rerun");
    command
        .args([
            "--port",
            &port.to_string(),
            "--save",
            saved.to_str().unwrap(),
        ])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null());
    // The server is stopped by SIGINT below. A test run launched in the
    // background of a non-interactive shell (`nohup … &`) inherits SIGINT
    // ignored, and the server would then never finish: restore the default.
    unsafe {
        use std::os::unix::process::CommandExt;
        command.pre_exec(|| {
            libc::signal(libc::SIGINT, libc::SIG_DFL);
            Ok(())
        });
    }
    let mut server = command
        .spawn()
        .expect("the rerun CLI (pip install -r tests/requirements.txt) starts");
    let started = std::time::Instant::now();
    while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
        assert!(
            started.elapsed().as_secs() < 30,
            "rerun server did not listen on {port}"
        );
        std::thread::sleep(std::time::Duration::from_millis(100));
    }
    let out = dir.path().join("tripod");
    let url = format!("rerun+http://127.0.0.1:{port}/proxy");
    let o = output(tripod_run(&out, 2, &["--no-rrd", "--connect", &url]));
    // SIGINT lets the server finish its file.
    unsafe { libc::kill(server.id() as i32, libc::SIGINT) };
    let _ = server.wait();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(!out.join("tripod.rrd").exists());
    let body = out.join("engine_body.csv");
    let entities = json!({
        "/world/links/body": ["Transform3D:translation"],
        "/plots/velocity/body": ["Scalars:scalars"],
    });
    let checks = json!([
        series("/plots/velocity/body".into(), &body, "vy", None),
        series("/plots/velocity/rom".into(), &body, "rom_vy", None),
    ]);
    check(
        &json!({ "rrd": saved, "entities": entities, "series": checks, "min_rows": 201 }),
        dir.path(),
    );
}

#[test]
fn connect_to_nothing_fails_before_the_run_with_a_clear_message() {
    let dir = tempfile::tempdir().unwrap();
    let url = format!("rerun+http://127.0.0.1:{}/proxy", free_port());
    let o = output(tripod_run(dir.path(), 20, &["--no-rrd", "--connect", &url]));
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains(&url) && err.contains("nothing answered"),
        "{err}"
    );
    assert!(
        !dir.path().join("engine_body.csv").exists(),
        "fails before running"
    );
}

#[test]
fn spawn_starts_the_viewer_on_path_and_streams_to_it() {
    // `--spawn` runs `rerun` from PATH. Here PATH's `rerun` is a wrapper
    // around the real one that adds `--save` (no window on a CI machine):
    // the process piezostep starts is the real viewer executable, and what
    // it receives is checked like a file recording.
    let dir = tempfile::tempdir().unwrap();
    let real = std::process::Command::new("sh")
        .args(["-c", "command -v rerun"])
        .output()
        .unwrap();
    let real = String::from_utf8_lossy(&real.stdout).trim().to_string();
    assert!(
        !real.is_empty(),
        "the rerun CLI is missing: pip install -r tests/requirements.txt"
    );
    let bin = dir.path().join("bin");
    std::fs::create_dir(&bin).unwrap();
    let saved = dir.path().join("spawned.rrd");
    let pid_file = dir.path().join("viewer.pid");
    let wrapper = bin.join("rerun");
    std::fs::write(
        &wrapper,
        format!(
            // (Its output goes to /dev/null: the SDK lets a spawned viewer
            // inherit stdout/stderr, which would keep this test's pipes open.)
            "#!/bin/sh\ncase \"$1\" in --version) exec {real} \"$@\";; esac\necho $$ > {pid}\nexec {real} \"$@\" --save {saved} >/dev/null 2>&1\n",
            pid = pid_file.display(),
            saved = saved.display()
        ),
    )
    .unwrap();
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(&wrapper, std::fs::Permissions::from_mode(0o755)).unwrap();
    let path = format!(
        "{}:{}",
        bin.display(),
        std::env::var("PATH").unwrap_or_default()
    );
    let out = dir.path().join("tripod");
    let mut run = tripod_run(&out, 2, &["--no-rrd", "--spawn"]);
    run.env("PATH", path);
    let o = output(run);
    // Stop the viewer (SIGINT: it finishes its file), whatever happened.
    if let Ok(pid) = std::fs::read_to_string(&pid_file) {
        let pid: i32 = pid.trim().parse().unwrap();
        unsafe { libc::kill(pid, libc::SIGINT) };
        let started = std::time::Instant::now();
        while unsafe { libc::kill(pid, 0) } == 0 && started.elapsed().as_secs() < 20 {
            std::thread::sleep(std::time::Duration::from_millis(100));
        }
    }
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(pid_file.exists(), "--spawn did not start `rerun` from PATH");
    let body = out.join("engine_body.csv");
    check(
        &json!({
            "rrd": saved,
            "entities": { "/plots/velocity/body": ["Scalars:scalars"] },
            "series": [series("/plots/velocity/body".into(), &body, "vy", None)],
            "min_rows": 201,
        }),
        dir.path(),
    );
}

#[test]
fn voltage_run_records_the_played_voltage() {
    // Voltage-driven legs: the recording carries the voltage of each signal
    // (and the layout its plot) next to the usual series.
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("tv");
    let o = output({
        let mut c = std::process::Command::new(env!("CARGO_BIN_EXE_piezostep"));
        c.args([
            "run",
            scene_path("tripod_voltage.toml").to_str().unwrap(),
            "--quiet",
        ])
        .args(["--set", "engine.cycles=2", "--out", out.to_str().unwrap()]);
        c
    });
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let body = out.join("engine_body.csv");
    let mut entities = serde_json::Map::new();
    entities.insert(
        "/plots/voltage/signal_1".into(),
        components(&["Scalars:scalars"]),
    );
    let checks = json!([series("/plots/velocity/body".into(), &body, "vy", None)]);
    check(
        &json!({
            "rrd": out.join("tripod_voltage.rrd").display().to_string(),
            "entities": entities, "series": checks, "transforms": [], "min_rows": 201,
        }),
        dir.path(),
    );
}

#[test]
fn continuation_recording_has_the_diagram() {
    // `continue` on the kinematic tripod: one stable branch and its
    // stick- point (tests/continuation.rs), recorded as a 2-D diagram that
    // the official SDK opens, with its blueprint and summary.
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("continue");
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_piezostep"))
        .args([
            "continue",
            scene_path("tripod.toml").to_str().unwrap(),
            "--vary",
            "drive.amplitude=150e-6:200e-6",
            "--starts",
            "0",
            "--quiet",
            "--out",
            out.to_str().unwrap(),
        ])
        .output()
        .expect("binary runs");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let rrd = out.join("continuation.rrd");
    assert!(
        rrd.is_file(),
        "continue writes DIR/continuation.rrd by default"
    );
    let mut entities: BTreeMap<String, Value> = BTreeMap::new();
    entities.insert(
        "/diagram/branch_0/stable".into(),
        components(&["LineStrips2D:strips"]),
    );
    entities.insert(
        "/diagram/bifurcations".into(),
        components(&["Points2D:positions", "Points2D:labels"]),
    );
    entities.insert("/summary".into(), components(&["TextDocument:text"]));
    let spec = json!({
        "rrd": rrd.display().to_string(),
        "entities": entities,
        "series": [],
    });
    check(&spec, dir.path());
}

#[test]
fn control_recording_has_the_loop() {
    // A 2 µm closed-loop move on the lab stage (ROM, its sensor chain in
    // the loop): position, error, commands and the mode lane, each series
    // equal to control.csv's column on the intervals' start times.
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("stage");
    let scene = scene_path("lab/stage.toml");
    let o = piezostep(&[
        "control",
        scene.to_str().unwrap(),
        "--position",
        "2e-6",
        "--set",
        "control.duration=0.05",
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let rrd = out.join("control/control.rrd");
    let csv = out.join("control/control.csv");
    assert!(
        rrd.is_file(),
        "control writes DIR/control/control.rrd by default"
    );
    let mut entities: BTreeMap<String, Value> = BTreeMap::new();
    for e in [
        "/plots/position/true",
        "/plots/position/measured",
        "/plots/position/target",
        "/plots/error/true",
        "/plots/command/amplitude",
        "/plots/command/deflection",
    ] {
        entities.insert(e.into(), components(&["Scalars:scalars"]));
    }
    entities.insert("/states/mode".into(), components(&["StateChange:state"]));
    entities.insert("/summary".into(), components(&["TextDocument:text"]));
    let spec = json!({
        "rrd": rrd.display().to_string(),
        "entities": entities,
        "series": [
            series("/plots/position/true".into(), &csv, "true_position_m", None),
            series("/plots/position/measured".into(), &csv, "measured_position_m", None),
            series("/plots/command/amplitude".into(), &csv, "amplitude", None),
            series("/plots/command/deflection".into(), &csv, "offset_m", None),
        ],
        "min_rows": 100,
    });
    check(&spec, dir.path());
}
