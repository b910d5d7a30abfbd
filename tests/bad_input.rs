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
