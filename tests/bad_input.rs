//! Property tests of bad input (proptest): mutated scene files (values of
//! every type and size, NaN and infinities, dropped and duplicated keys,
//! random and flipped bytes), `--set` over every key of the generated
//! reference, and mutated URDF models (broken XML, bad masses and
//! inertias, missing links). Every case runs the built binary and asserts:
//! no panic, exit code 0 or 2, a rejection (2) names the file and the key
//! or element, and an accepted input writes no non-finite number.
//!
//! Case counts are bounded so the suite stays fast, and the cases are
//! seeded so it is deterministic; a long campaign:
//! `PIEZOSTEP_PROPTEST_CASES=2000 PIEZOSTEP_PROPTEST_SEED=7 cargo test --release --test bad_input`.

mod common;

use common::{dotted_keys, piezostep};
use proptest::prelude::*;
use proptest::test_runner::{Config, TestCaseError};
use std::path::{Path, PathBuf};
use std::process::Output;
use toml::Value;

fn repo() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// Cases per property: `PIEZOSTEP_PROPTEST_CASES`, else `default`. The
/// generator is seeded (`PIEZOSTEP_PROPTEST_SEED`, else 1), so the suite
/// runs the same cases every time; a campaign varies the seed.
fn config(default: u32) -> Config {
    let env = |name: &str| std::env::var(name).ok().and_then(|s| s.parse().ok());
    Config {
        cases: env("PIEZOSTEP_PROPTEST_CASES").map_or(default, |n: u64| n as u32),
        rng_seed: proptest::test_runner::RngSeed::Fixed(
            env("PIEZOSTEP_PROPTEST_SEED").unwrap_or(1),
        ),
        failure_persistence: None,
        ..Config::default()
    }
}

/// The shipped tripod scene as a TOML table, its model path made absolute
/// so a copy anywhere still finds it.
fn tripod_scene() -> toml::Table {
    let text = std::fs::read_to_string(repo().join("scenes/tripod.toml")).unwrap();
    let mut t: toml::Table = text.parse().unwrap();
    let model = repo().join("models/tripod_stepper.urdf");
    t["engine"]["model"] = Value::String(model.display().to_string());
    t
}

fn entry<'a>(t: &'a mut toml::Table, path: &str) -> (&'a mut toml::Table, String) {
    let mut parts: Vec<&str> = path.split('.').collect();
    let last = parts.pop().unwrap().to_string();
    let mut table = t;
    for p in parts {
        table = table.get_mut(p).and_then(Value::as_table_mut).unwrap();
    }
    (table, last)
}

/// Values of every TOML type, with the numbers a validator must think of.
fn any_value() -> impl Strategy<Value = Value> {
    prop_oneof![
        prop_oneof![
            Just(f64::NAN),
            Just(f64::INFINITY),
            Just(f64::NEG_INFINITY),
            Just(0.0),
            Just(-0.0),
            Just(-1.0),
            Just(1e308),
            Just(-1e308),
            Just(5e-324),
            Just(1e-300),
            any::<f64>(),
        ]
        .prop_map(Value::Float),
        prop_oneof![
            Just(0i64),
            Just(-1),
            Just(i64::MAX),
            Just(i64::MIN),
            any::<i64>()
        ]
        .prop_map(Value::Integer),
        "[a-z+_ .]{0,10}".prop_map(Value::String),
        any::<bool>().prop_map(Value::Boolean),
        prop::collection::vec(any::<f64>().prop_map(Value::Float), 0..4).prop_map(Value::Array),
        Just(Value::Table(toml::Table::new())),
    ]
}

/// A number token in output text that is not finite.
fn non_finite_in(text: &str) -> Option<String> {
    text.split([',', '\n', ' ', ':', '[', ']'])
        .map(|t| t.trim().trim_matches('"').to_ascii_lowercase())
        .find(|t| {
            matches!(
                t.as_str(),
                "nan" | "inf" | "-inf" | "+inf" | "infinity" | "-infinity"
            )
        })
}

/// Every CSV and JSON file under `dir` is free of non-finite numbers.
fn outputs_finite(dir: &Path) -> Result<(), TestCaseError> {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return Ok(());
    };
    for e in entries.flatten() {
        let p = e.path();
        if p.is_dir() {
            outputs_finite(&p)?;
        } else if p.extension().is_some_and(|x| x == "csv" || x == "json") {
            let text = std::fs::read_to_string(&p).unwrap_or_default();
            if let Some(t) = non_finite_in(&text) {
                return Err(TestCaseError::fail(format!("{} holds {t}", p.display())));
            }
        }
    }
    Ok(())
}

/// The outcome rules: exit 0 with finite outputs, or exit 2 with a
/// message naming `file` and one of `names`.
fn judge(o: &Output, file: &str, names: &[String], out: &Path) -> Result<(), TestCaseError> {
    let stderr = String::from_utf8_lossy(&o.stderr);
    match o.status.code() {
        Some(0) => outputs_finite(out),
        Some(2) => {
            prop_assert!(
                stderr.contains(file),
                "message does not name {file}: {stderr}"
            );
            prop_assert!(
                names.iter().any(|n| stderr.contains(n.as_str())),
                "message names none of {names:?}: {stderr}"
            );
            Ok(())
        }
        code => Err(TestCaseError::fail(format!(
            "exit {code:?} (panic or crash?): {stderr}"
        ))),
    }
}

/// Run `rom` on a scene text written to a scratch file.
fn rom_on(text: &[u8]) -> (Output, PathBuf, tempfile::TempDir) {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("mutant.toml");
    std::fs::write(&file, text).unwrap();
    let out = dir.path().join("out");
    let o = piezostep(&[
        "rom",
        file.to_str().unwrap(),
        "--no-rrd",
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ]);
    (o, file, dir)
}

/// What a message may name for a dotted key: the key, its last segment,
/// or the table it is in (`instrument.sensor: missing field \`gain\``).
fn names_of(key: &str) -> Vec<String> {
    let parts: Vec<&str> = key.split('.').collect();
    let mut names: Vec<String> = (1..=parts.len()).map(|n| parts[..n].join(".")).collect();
    names.push(parts[parts.len() - 1].to_string());
    names
}

proptest! {
    #![proptest_config(config(24))]

    #[test]
    fn a_scene_with_any_value_anywhere_is_run_or_rejected_by_name(
        leaf in any::<prop::sample::Index>(),
        value in any_value(),
    ) {
        let mut scene = tripod_scene();
        let mut leaves = Vec::new();
        dotted_keys(&scene, "", false, &mut leaves);
        let key = leaf.get(&leaves).clone();
        let (table, last) = entry(&mut scene, &key);
        table.insert(last, value);
        let (o, file, dir) = rom_on(toml::to_string(&scene).unwrap().as_bytes());
        judge(&o, &file.display().to_string(), &names_of(&key), &dir.path().join("out"))?;
    }

    #[test]
    fn a_scene_missing_a_key_or_table_is_run_or_rejected_by_name(
        pick in any::<prop::sample::Index>(),
    ) {
        let mut scene = tripod_scene();
        let mut all = Vec::new();
        dotted_keys(&scene, "", true, &mut all);
        let key = pick.get(&all).clone();
        let (table, last) = entry(&mut scene, &key);
        table.remove(&last);
        let (o, file, dir) = rom_on(toml::to_string(&scene).unwrap().as_bytes());
        judge(&o, &file.display().to_string(), &names_of(&key), &dir.path().join("out"))?;
    }

    #[test]
    fn a_scene_with_a_duplicated_key_is_rejected_by_name(
        pick in any::<prop::sample::Index>(),
    ) {
        let text = toml::to_string(&tripod_scene()).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        let keyed: Vec<usize> = (0..lines.len()).filter(|&i| lines[i].contains(" = ")).collect();
        let at = *pick.get(&keyed);
        let key = lines[at].split(" = ").next().unwrap().trim().to_string();
        let mut mutant: Vec<&str> = lines.clone();
        mutant.insert(at + 1, lines[at]);
        let (o, file, _dir) = rom_on(mutant.join("\n").as_bytes());
        prop_assert_eq!(o.status.code(), Some(2), "a duplicate of {} was accepted", key);
        judge(&o, &file.display().to_string(), &[key], Path::new("/nonexistent"))?;
    }

    #[test]
    fn random_or_flipped_bytes_as_a_scene_are_rejected_naming_the_file(
        bytes in prop::collection::vec(any::<u8>(), 0..400),
        flips in prop::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 1..6),
        random in any::<bool>(),
    ) {
        let mut text = toml::to_string(&tripod_scene()).unwrap().into_bytes();
        if random {
            text = bytes;
        } else {
            for (i, b) in flips {
                let at = i.index(text.len());
                text[at] = b;
            }
        }
        let (o, file, dir) = rom_on(&text);
        // A flip may leave a valid scene (a digit for a digit); what is
        // rejected must name the file, and a key or the TOML position.
        let mut names = reference_keys();
        names.extend(["line", "key", "UTF-8", "missing field", "unknown"].map(String::from));
        judge(&o, &file.display().to_string(), &names, &dir.path().join("out"))?;
    }
}

/// Every key of the generated reference (docs/scene-keys.md), without the
/// list-of-tables rows.
fn reference_keys() -> Vec<String> {
    piezostep::scene::key_rows()
        .into_iter()
        .flat_map(|(_, rows)| rows)
        .map(|r| r.key)
        .filter(|k| !k.contains("[]"))
        .collect()
}

proptest! {
    #![proptest_config(config(32))]

    #[test]
    fn set_on_any_key_with_any_value_is_run_or_rejected_by_name(
        pick in any::<prop::sample::Index>(),
        value in any_value(),
    ) {
        let keys = reference_keys();
        let key = pick.get(&keys).clone();
        let text = match &value {
            Value::String(s) => s.clone(),
            v => v.to_string(),
        };
        let scene = repo().join("scenes/tripod.toml");
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("out");
        let set = format!("{key}={text}");
        let o = piezostep(&[
            "rom", scene.to_str().unwrap(), "--set", &set, "--no-rrd", "--quiet", "--out", out.to_str().unwrap(),
        ]);
        judge(&o, "tripod.toml", &names_of(&key), &out)?;
    }
}

/// The tripod URDF with one mutation, and the names a rejection may give.
fn mutate_urdf(kind: u8, pick: usize, value: &str) -> (String, Vec<String>) {
    let text = std::fs::read_to_string(repo().join("models/tripod_stepper.urdf")).unwrap();
    let nth = |pat: &str| -> Option<(usize, usize)> {
        let hits: Vec<usize> = text.match_indices(pat).map(|(i, _)| i).collect();
        let at = *hits.get(pick % hits.len().max(1))?;
        let start = at + pat.len();
        let end = start + text[start..].find('"')?;
        Some((start, end))
    };
    let replace =
        |(s, e): (usize, usize), with: &str| format!("{}{}{}", &text[..s], with, &text[e..]);
    let element = ["link".to_string(), "joint".to_string()];
    match kind % 5 {
        0 => {
            // Broken XML: cut anywhere.
            let mut cut = pick % text.len();
            while !text.is_char_boundary(cut) {
                cut -= 1;
            }
            (
                text[..cut].to_string(),
                vec![
                    "XML".into(),
                    "xml".into(),
                    "line".into(),
                    "element".into(),
                    "link".into(),
                    "robot".into(),
                ],
            )
        }
        1 => (
            replace(nth("<mass value=\"").unwrap(), value),
            vec!["mass".into()],
        ),
        2 => {
            let attr = ["ixx=\"", "iyy=\"", "izz=\"", "ixy=\"", "iyz=\"", "ixz=\""][pick % 6];
            (
                replace(nth(attr).unwrap(), value),
                vec!["inertia".into(), attr.trim_end_matches("=\"").into()],
            )
        }
        3 => {
            let attr = if pick.is_multiple_of(2) {
                "<parent link=\""
            } else {
                "<child link=\""
            };
            (
                replace(nth(attr).unwrap(), "nowhere"),
                vec!["nowhere".into()],
            )
        }
        _ => {
            // Drop one whole <link> element: joints then name a missing link.
            let starts: Vec<usize> = text.match_indices("<link ").map(|(i, _)| i).collect();
            let s = starts[pick % starts.len()];
            let e = s + text[s..].find("</link>").map_or(0, |i| i + "</link>".len());
            let name = text[s..].split('"').nth(1).unwrap_or("").to_string();
            (
                format!("{}{}", &text[..s], &text[e..]),
                [vec![name], element.to_vec()].concat(),
            )
        }
    }
}

proptest! {
    #![proptest_config(config(24))]

    #[test]
    fn a_mutated_urdf_is_run_or_rejected_naming_the_file_and_element(
        kind in any::<u8>(),
        pick in any::<usize>(),
        value in prop_oneof![
            Just("0"), Just("-1"), Just("-1e-6"), Just("nan"), Just("inf"), Just("1e300"), Just("abc"), Just(""), Just("1e-300"),
        ],
    ) {
        let (urdf, names) = mutate_urdf(kind, pick, value);
        let dir = tempfile::tempdir().unwrap();
        let model = dir.path().join("mutant.urdf");
        std::fs::write(&model, &urdf).unwrap();
        let mut scene = tripod_scene();
        scene["engine"]["model"] = Value::String(model.display().to_string());
        let scene_file = dir.path().join("scene.toml");
        std::fs::write(&scene_file, toml::to_string(&scene).unwrap()).unwrap();
        let out = dir.path().join("out");
        let o = piezostep(&[
            "run", scene_file.to_str().unwrap(),
            "--set", "engine.cycles=2", "--set", "engine.poincare=false",
            "--no-rrd", "--quiet", "--out", out.to_str().unwrap(),
        ]);
        judge(&o, "mutant.urdf", &names, &out)?;
    }
}

// The newer surface (issue 33): experiment files and their data, the
// specs of --fit, --vary, --jacobian-step, --scan-points, --refine and
// --shard, and shard manifests and rows. Same rules: no panic, exit 0
// with finite outputs or exit 2 naming the file (or flag) and the key.

/// A cheap experiment: the kinematic tripod filmed (video chain), two
/// amplitudes, in `dir`; returns its TOML table.
fn cheap_experiment(dir: &Path) -> toml::Table {
    let scene = dir.join("filmed.toml");
    std::fs::write(
        &scene,
        format!(
            "extends = {:?}\n[instrument.video]\nframe_rate = 60.0\nresolution = 1e-3\nmax_time = 2.0\n",
            repo().join("scenes/tripod.toml").display().to_string()
        ),
    )
    .unwrap();
    let text = format!(
        r#"name = "cheap"
scene = {:?}
engine = "rom"
instrument = "video"
[[point]]
label = "100 µm"
set = {{ "drive.amplitude" = 100e-6 }}
measured = [{{ quantity = "mean_velocity", value = 0.01, sigma = 0.001, runs = 7 }}]
[[point]]
label = "150 µm"
set = {{ "drive.amplitude" = 150e-6 }}
measured = [{{ quantity = "mean_velocity", value = 0.02, sigma = 0.001 }}]
"#,
        scene.display().to_string()
    );
    text.parse().unwrap()
}

/// One step of a path into a TOML value: a key (which may itself hold
/// dots, as the quoted keys of a point's `set` do) or an array index.
#[derive(Clone, Debug)]
enum Step {
    Key(String),
    At(usize),
}

/// The path of every leaf of a TOML value (arrays of tables entered).
fn leaves(v: &Value, at: &[Step], out: &mut Vec<Vec<Step>>) {
    match v {
        Value::Table(t) => {
            for (k, x) in t {
                leaves(x, &[at, &[Step::Key(k.clone())]].concat(), out);
            }
        }
        Value::Array(a) if a.iter().all(Value::is_table) && !a.is_empty() => {
            for (i, x) in a.iter().enumerate() {
                leaves(x, &[at, &[Step::At(i)]].concat(), out);
            }
        }
        _ => out.push(at.to_vec()),
    }
}

/// The table holding the leaf at `path`, and the leaf's key.
fn slot<'a>(root: &'a mut Value, path: &[Step]) -> (&'a mut toml::Table, String) {
    let (last, rest) = path.split_last().unwrap();
    let mut node = root;
    for step in rest {
        node = match step {
            Step::Key(k) => node.get_mut(k.as_str()).unwrap(),
            Step::At(i) => node.get_mut(*i).unwrap(),
        };
    }
    let Step::Key(last) = last else {
        unreachable!("leaves end in a key")
    };
    (node.as_table_mut().unwrap(), last.clone())
}

/// The path as an experiment message spells it (`point[0].measured[1].value`).
fn dotted(path: &[Step]) -> String {
    let mut s = String::new();
    for step in path {
        match step {
            Step::Key(k) if s.is_empty() => s += k,
            Step::Key(k) => s += &format!(".{k}"),
            Step::At(i) => s += &format!("[{i}]"),
        }
    }
    s
}

/// `calibrate` of one start and one iteration: a few model runs a case.
fn calibrate_on(exp: &Path, extra: &[&str], out: &Path) -> Output {
    let mut args = vec![
        "calibrate",
        exp.to_str().unwrap(),
        "--starts",
        "1",
        "--iterations",
        "1",
        "--no-3d",
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ];
    if !extra.contains(&"--fit") {
        args.extend(["--fit", "friction.mu_k=0.3:0.5"]);
    }
    args.extend(extra);
    piezostep(&args)
}

/// Names an experiment refusal may give for `key`: the key, its parts,
/// and serde's `point[i]` spelling.
fn experiment_names(key: &str) -> Vec<String> {
    let mut names = names_of(key);
    names.extend(
        key.split('.')
            .map(|p| p.split('[').next().unwrap().to_string()),
    );
    names
}

proptest! {
    #![proptest_config(config(16))]

    #[test]
    fn a_mutated_experiment_is_run_or_rejected_by_name(
        pick in any::<prop::sample::Index>(),
        value in any_value(),
        how in 0u8..4,
    ) {
        let dir = tempfile::tempdir().unwrap();
        let mut exp = Value::Table(cheap_experiment(dir.path()));
        let mut all = Vec::new();
        leaves(&exp, &[], &mut all);
        let path = pick.get(&all).clone();
        let key = dotted(&path);
        match how {
            0 | 1 => {
                let (t, last) = slot(&mut exp, &path);
                t.insert(last, value);
            }
            2 => {
                let (t, last) = slot(&mut exp, &path);
                t.remove(&last);
            }
            _ => {
                // A repeated point block.
                let points = exp["point"].as_array_mut().unwrap();
                let first = points[0].clone();
                points.push(first);
            }
        }
        let file = dir.path().join("mutant.toml");
        std::fs::write(&file, toml::to_string(&exp).unwrap()).unwrap();
        let out = dir.path().join("out");
        let o = calibrate_on(&file, &[], &out);
        let mut names = experiment_names(&key);
        names.extend(["point", "repeats", "scene", "filmed.toml"].map(String::from));
        judge(&o, "mutant", &names, &out)?;
    }

    #[test]
    fn a_mutated_series_file_is_run_or_rejected_by_name(
        picks in prop::collection::vec((any::<prop::sample::Index>(), any::<prop::sample::Index>()), 1..4),
        cell in prop_oneof![
            Just("NaN".to_string()), Just("inf".to_string()), Just("".to_string()), Just("1e308".to_string()),
            Just("-1e308".to_string()), Just("abc".to_string()), Just("0".to_string()), Just("5e-324".to_string()),
            any::<f64>().prop_map(|x| x.to_string()),
        ],
        drop_rows in any::<bool>(),
    ) {
        // The ramp experiment's position series (a release, filmed), one
        // cell or more replaced, or rows dropped.
        let dir = tempfile::tempdir().unwrap();
        std::fs::create_dir_all(dir.path().join("data")).unwrap();
        let csv = std::fs::read_to_string(repo().join("experiments/data/ramp_video.csv")).unwrap();
        let mut lines: Vec<String> = csv.lines().map(String::from).collect();
        let data: Vec<usize> = (0..lines.len()).filter(|&i| !lines[i].starts_with('#')).skip(1).collect();
        for (r, c) in picks {
            let row = *r.get(&data);
            let mut cells: Vec<String> = lines[row].split(',').map(String::from).collect();
            let k = c.index(cells.len());
            cells[k] = cell.clone();
            lines[row] = cells.join(",");
        }
        if drop_rows {
            lines.truncate(data[0] + 1);
        }
        std::fs::write(dir.path().join("data/ramp_video.csv"), lines.join("\n") + "\n").unwrap();
        let mut exp: toml::Table = std::fs::read_to_string(repo().join("experiments/ramp.toml")).unwrap().parse().unwrap();
        exp["scene"] = Value::String(repo().join("scenes/lab/ramp_rig.toml").display().to_string());
        exp.remove("calibrated");
        let file = dir.path().join("ramp.toml");
        std::fs::write(&file, toml::to_string(&exp).unwrap()).unwrap();
        let out = dir.path().join("out");
        let o = calibrate_on(&file, &[], &out);
        let names = ["ramp_video.csv", "series", "row"].map(String::from);
        judge(&o, "ramp", &names, &out)?;
    }
}

/// Spec text a hostile user might give: numbers of every kind, words,
/// separators in the wrong places.
fn spec_number() -> impl Strategy<Value = String> {
    prop_oneof![
        Just("0".to_string()),
        Just("-1".to_string()),
        Just("1e-20".to_string()),
        Just("NaN".to_string()),
        Just("inf".to_string()),
        Just("1e308".to_string()),
        Just("18446744073709551615".to_string()),
        Just("4294967296".to_string()),
        Just("".to_string()),
        Just("x".to_string()),
        Just("0.35".to_string()),
        Just("0.5".to_string()),
        any::<f64>().prop_map(|x| x.to_string()),
        any::<u64>().prop_map(|x| x.to_string()),
    ]
}

fn spec_key() -> impl Strategy<Value = String> {
    prop_oneof![
        Just("friction.mu_k".to_string()),
        Just("drive.amplitude".to_string()),
        Just("simulation.max_cycles".to_string()),
        Just("imperfections.omega_scale[0]".to_string()),
        Just("imperfections.omega_scale[9]".to_string()),
        Just("no.such.key".to_string()),
        Just("".to_string()),
        "[a-z_.\\[\\]0-9]{0,24}",
    ]
}

proptest! {
    #![proptest_config(config(16))]

    #[test]
    fn fit_and_jacobian_specs_are_run_or_rejected_by_name(
        key in spec_key(),
        lo in spec_number(),
        hi in spec_number(),
        step in spec_number(),
        shape in 0u8..3,
    ) {
        let dir = tempfile::tempdir().unwrap();
        let exp = Value::Table(cheap_experiment(dir.path()));
        let file = dir.path().join("cheap.toml");
        std::fs::write(&file, toml::to_string(&exp).unwrap()).unwrap();
        let fit = match shape {
            0 => format!("{key}={lo}:{hi}"),
            1 => format!("{key}={lo}"),
            _ => format!("{key}:{lo}={hi}"),
        };
        let out = dir.path().join("out");
        let step_arg = format!("--jacobian-step={step}");
        let o = calibrate_on(&file, &["--fit", &fit, &step_arg], &out);
        let names = [key.clone(), "--fit".into(), "--jacobian-step".into(), "cheap.toml".into(), "filmed.toml".into()];
        judge(&o, "", &names, &out)?;
    }

    #[test]
    fn vary_and_shard_specs_are_run_or_rejected_by_name(
        key in spec_key(),
        a in spec_number(),
        b in spec_number(),
        count in prop_oneof![
            Just("1".to_string()), Just("2".to_string()), Just("0".to_string()), Just("100001".to_string()),
            Just("10000000000".to_string()), Just("18446744073709551615".to_string()), Just("-1".to_string()), Just("x".to_string()),
        ],
        shape in 0u8..4,
        shard in prop_oneof![
            Just("1/1".to_string()), Just("2/2".to_string()), Just("0/2".to_string()), Just("3/2".to_string()),
            Just("1/0".to_string()), Just("18446744073709551615/18446744073709551615".to_string()), Just("x".to_string()),
        ],
    ) {
        let vary = match shape {
            0 => format!("{key}={a}:{b}:{count}"),
            1 => format!("{key}={a},{b}"),
            2 => format!("{key}=±{a}%:{count}"),
            _ => format!("{key}={a}"),
        };
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("out");
        let scene = repo().join("scenes/tripod.toml");
        let vary_arg = format!("--vary={vary}");
        let shard_arg = format!("--shard={shard}");
        let o = piezostep(&[
            "sweep", scene.to_str().unwrap(), &vary_arg, &shard_arg, "--engine", "rom", "--quiet", "--out", out.to_str().unwrap(),
        ]);
        let names = [key.clone(), "--vary".into(), "--shard".into(), "tripod.toml".into()];
        judge(&o, "", &names, &out)?;
    }

    #[test]
    fn continue_specs_are_run_or_rejected_by_name(
        key in spec_key(),
        a in spec_number(),
        b in spec_number(),
        step in prop_oneof![Just(None), spec_number().prop_map(Some)],
        at in prop_oneof![Just(None), spec_number().prop_map(Some)],
        counts in prop_oneof![
            Just(("0", "2", "1")), Just(("1", "20", "2")), Just(("1001", "20", "1")),
            Just(("0", "1", "1")), Just(("0", "20", "0")), Just(("x", "-1", "65")),
        ],
    ) {
        // `continue`'s --vary KEY=LO:HI, --step, --at and counts on the
        // kinematic tripod (cheap where a case runs: a few points).
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("out");
        let scene = repo().join("scenes/tripod.toml");
        let vary_arg = format!("--vary={key}={a}:{b}");
        let mut args = vec![
            "continue".to_string(), scene.display().to_string(), vary_arg,
            format!("--starts={}", counts.0), format!("--max-points={}", counts.1),
            format!("--max-period={}", counts.2),
        ];
        args.extend(step.map(|s| format!("--step={s}")));
        args.extend(at.map(|v| format!("--at={v}")));
        args.extend(["--quiet", "--no-rrd", "--out"].map(String::from));
        args.push(out.display().to_string());
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        let o = piezostep(&args);
        let names = [
            key.clone(), "--vary".into(), "--step".into(), "--at".into(), "--starts".into(),
            "--max-points".into(), "--max-period".into(), "tripod.toml".into(),
        ];
        judge(&o, "", &names, &out)?;
    }

    #[test]
    fn scan_specs_of_explain_are_run_or_rejected_by_name(
        points in prop_oneof![Just("2".to_string()), Just("3".to_string()), spec_number()],
        refine in prop_oneof![Just("0".to_string()), Just("1".to_string()), spec_number()],
    ) {
        let dir = tempfile::tempdir().unwrap();
        let exp = dir.path().join("exp.toml");
        let scene = dir.path().join("scene.toml");
        std::fs::write(&scene, format!(
            "extends = {:?}\n[instrument]\nseed = 1\nrecord_periods = 4\nwarmup_periods = 1\n[instrument.sensor]\ngain = 2.012e5\nrange = [-50e-6, 50e-6]\nnoise = 0.0\namplifier = 1.0\n[instrument.adc]\nbits = 16\nrange = [-10.0, 10.0]\nrate = 50e3\n",
            repo().join("scenes/stage.toml").display().to_string()
        )).unwrap();
        std::fs::write(&exp, "name = \"scan\"\nscene = \"scene.toml\"\ninstrument = \"adc\"\n[[point]]\nlabel = \"dual\"\nset = { \"drive.phase\" = 0.5 }\nmeasured = [{ quantity = \"p2p_velocity\", value = 5e-4, sigma = 1e-4 }]\n[explain]\npoint = \"dual\"\n[[explain.candidate]]\nname = \"tilt\"\nfamily = \"tilt\"\nkeys = [\"track.tilt\"]\nnominal = 0.0\nrange = [0.0, 2.0]\nplausible = 0.01\nplausible_note = \"assumed\"\nmeasure = \"a level\"\n").unwrap();
        let out = dir.path().join("out");
        let (p, r) = (format!("--scan-points={points}"), format!("--refine={refine}"));
        let o = piezostep(&["explain", exp.to_str().unwrap(), &p, &r, "--quiet", "--out", out.to_str().unwrap()]);
        judge(&o, "", &["--scan-points".to_string(), "--refine".to_string()], &out)?;
    }
}

/// A finished two-point ROM sweep of the kinematic tripod, made once.
fn shard_template() -> &'static Path {
    static DIR: std::sync::OnceLock<tempfile::TempDir> = std::sync::OnceLock::new();
    DIR.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let o = piezostep(&[
            "sweep",
            repo().join("scenes/tripod.toml").to_str().unwrap(),
            "--vary",
            "drive.amplitude=100e-6,120e-6",
            "--shard",
            "1/1",
            "--engine",
            "rom",
            "--quiet",
            "--out",
            dir.path().join("s").to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        dir
    })
    .path()
}

proptest! {
    #![proptest_config(config(24))]

    #[test]
    fn a_mutated_shard_is_merged_or_rejected_by_name(
        pick in any::<prop::sample::Index>(),
        value in any_value(),
        cell in prop_oneof![
            Just("NaN".to_string()), Just("inf".to_string()), Just("x".to_string()), Just("".to_string()),
            Just("2".to_string()), Just("-0".to_string()), any::<f64>().prop_map(|x| x.to_string()),
        ],
        (row, column) in (any::<prop::sample::Index>(), any::<prop::sample::Index>()),
        in_csv in any::<bool>(),
    ) {
        let template = shard_template().join("s");
        let dir = tempfile::tempdir().unwrap();
        let shard = dir.path().join("shard");
        std::fs::create_dir_all(&shard).unwrap();
        let manifest = std::fs::read_to_string(template.join("sweep.json")).unwrap();
        let csv = std::fs::read_to_string(template.join("sweep.csv")).unwrap();
        let mut names = vec!["sweep.json".to_string(), "sweep.csv".to_string()];
        let mut error_cell = false;
        let (manifest, csv) = if in_csv {
            let mut lines: Vec<String> = csv.lines().map(String::from).collect();
            let r = 1 + row.index(lines.len() - 1);
            let mut cells: Vec<String> = lines[r].split(',').map(String::from).collect();
            let k = column.index(cells.len());
            error_cell = k == cells.len() - 1;
            cells[k] = cell;
            lines[r] = cells.join(",");
            (manifest, lines.join("\n") + "\n")
        } else {
            // A JSON leaf replaced by any value (as JSON).
            let mut m: serde_json::Value = serde_json::from_str(&manifest).unwrap();
            let mut paths = Vec::new();
            json_leaves(&m, String::new(), &mut paths);
            let path = pick.get(&paths).clone();
            names.extend(path.split('/').filter(|p| !p.is_empty()).map(String::from));
            let v = serde_json::to_value(&value).unwrap_or(serde_json::Value::Null);
            if let Some(slot) = m.pointer_mut(&path) {
                *slot = v;
            }
            (m.to_string(), csv)
        };
        std::fs::write(shard.join("sweep.json"), manifest).unwrap();
        std::fs::write(shard.join("sweep.csv"), csv).unwrap();
        let out = dir.path().join("merged");
        let o = piezostep(&["merge", shard.to_str().unwrap(), "--out", out.to_str().unwrap()]);
        // The `error` column is free text (a point's failure message): a
        // "NaN" there is words, not a number, so only the exit is judged.
        let checked = if error_cell { Path::new("/nonexistent") } else { out.as_path() };
        judge(&o, "shard", &names, checked)?;
    }
}

/// JSON pointers of every leaf of `v`.
fn json_leaves(v: &serde_json::Value, at: String, out: &mut Vec<String>) {
    match v {
        serde_json::Value::Object(m) => {
            for (k, x) in m {
                json_leaves(x, format!("{at}/{k}"), out);
            }
        }
        serde_json::Value::Array(a) if !a.is_empty() => {
            for (i, x) in a.iter().enumerate() {
                json_leaves(x, format!("{at}/{i}"), out);
            }
        }
        _ => out.push(at),
    }
}

proptest! {
    #![proptest_config(config(12))]

    #[test]
    fn control_targets_and_keys_are_run_or_rejected_by_name(
        target in prop_oneof![
            spec_number().prop_map(|v| ("--velocity", v)),
            spec_number().prop_map(|v| ("--position", v)),
            Just(("--velocity", "0.02".to_string())),
        ],
        window in prop_oneof![Just(None), spec_number().prop_map(Some)],
        seeds in prop_oneof![Just("1".to_string()), Just("0".to_string()), Just("2".to_string()), spec_number()],
        key in prop_oneof![
            Just(None),
            Just(Some("control.ki")),
            Just(Some("control.map")),
            Just(Some("control.rate")),
            Just(Some("control.delay")),
            Just(Some("control.cycles")),
        ],
        value in spec_number(),
    ) {
        // `control` on the kinematic tripod (its position control is
        // refused by name: prescribed tips cannot scan), cheap where a case
        // runs: 20 cycles.
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("out");
        let scene = repo().join("scenes/tripod.toml");
        let mut args = vec![
            "control".to_string(), scene.display().to_string(),
            format!("{}={}", target.0, target.1), format!("--seeds={seeds}"),
            "--set".into(), "control.cycles=20".into(),
        ];
        args.extend(window.map(|w| format!("--window={w}")));
        if let Some(k) = key {
            args.extend(["--set".to_string(), format!("{k}={value}")]);
        }
        args.extend(["--quiet", "--out"].map(String::from));
        args.push(out.display().to_string());
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        let o = piezostep(&args);
        let mut names: Vec<String> = [target.0, "--window", "--seeds", "tripod.toml", "control.map"]
            .map(String::from)
            .to_vec();
        names.extend(key.map(String::from));
        judge(&o, "", &names, &out)?;
    }
}
