//! The architecture, checked: a scene is resolved into plans in one
//! junction (`src/plan/`), and nothing below it sees a `Scene`
//! (ARCHITECTURE "One junction"; issue 13).

mod common;

use common::files_with_extension;
use std::path::Path;

/// Where a `Scene` may appear: the scene files themselves, the junction,
/// and the layers above it that edit scenes (studies) or load them (CLI).
const ABOVE_OR_AT_JUNCTION: [&str; 4] = ["src/scene/", "src/plan/", "src/study/", "src/cli/"];

/// What code below the junction may take from `crate::scene`: vocabulary
/// (enums naming a choice) and the error type, never a section.
const VOCABULARY: [&str; 4] = ["DeviceKind", "TipMode", "InputName", "SceneError"];

/// The code of a line: without its `//` comment (doc comments included).
fn code(line: &str) -> &str {
    line.split("//").next().unwrap_or("")
}

/// Whether `word` occurs in `text` as a whole identifier.
fn has_identifier(text: &str, word: &str) -> bool {
    text.match_indices(word).any(|(i, _)| {
        let ident = |c: char| c.is_alphanumeric() || c == '_';
        let before = text[..i].chars().next_back().is_none_or(|c| !ident(c));
        let after = text[i + word.len()..]
            .chars()
            .next()
            .is_none_or(|c| !ident(c));
        before && after
    })
}

/// The names a source text takes from `crate::scene` (`use
/// crate::scene::{A, B}` or a path `crate::scene::A`).
fn scene_items(text: &str) -> Vec<String> {
    let mut items = Vec::new();
    for (i, _) in text.match_indices("crate::scene::") {
        let rest = &text[i + "crate::scene::".len()..];
        let group = if let Some(inner) = rest.strip_prefix('{') {
            &inner[..inner.find('}').unwrap_or(inner.len())]
        } else {
            let end = rest
                .find(|c: char| !(c.is_alphanumeric() || c == '_'))
                .unwrap_or(rest.len());
            &rest[..end]
        };
        items.extend(
            group
                .split(',')
                .map(|s| s.trim().to_string())
                .filter(|s| !s.is_empty()),
        );
    }
    items
}

/// Violations in one file's text: lines naming `Scene` (or loading one)
/// in code, and items of `crate::scene` that are not vocabulary.
fn violations(text: &str) -> Vec<String> {
    let code_text: String = text.lines().map(code).collect::<Vec<_>>().join("\n");
    let mut found: Vec<String> = text
        .lines()
        .enumerate()
        .filter(|(_, l)| {
            ["Scene", "load_scene", "parse_scene"]
                .iter()
                .any(|w| has_identifier(code(l), w))
        })
        .map(|(n, l)| format!("line {}: {}", n + 1, l.trim()))
        .collect();
    found.extend(
        scene_items(&code_text)
            .into_iter()
            .filter(|item| !VOCABULARY.contains(&item.as_str()))
            .map(|item| format!("uses crate::scene::{item}")),
    );
    found
}

#[test]
fn the_checker_finds_a_scene_in_code_and_not_in_comments() {
    let bad = "use crate::scene::{DeviceKind, Scene};\nfn f(s: &Scene) {}\n";
    let v = violations(bad);
    assert_eq!(v.len(), 3, "{v:?}");
    assert!(v[0].starts_with("line 1") && v[1].starts_with("line 2"));
    assert_eq!(v[2], "uses crate::scene::Scene");
    let section = "fn g(e: &crate::scene::Engine) {}\n";
    assert_eq!(violations(section), ["uses crate::scene::Engine"]);
    let fine = "/// The Scene name.\nuse crate::scene::{DeviceKind, TipMode};\nlet scene_name = 1; // a Scene\nstruct SceneArgs;\n";
    assert!(violations(fine).is_empty(), "{:?}", violations(fine));
}

#[test]
fn a_scene_is_read_only_at_the_junction_and_above_it() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let files = files_with_extension(&root.join("src"), "rs");
    let mut checked = 0;
    let mut report = Vec::new();
    for file in &files {
        let rel = file
            .strip_prefix(root)
            .unwrap()
            .to_string_lossy()
            .replace('\\', "/");
        if ABOVE_OR_AT_JUNCTION.iter().any(|d| rel.starts_with(d)) {
            continue;
        }
        checked += 1;
        let text = std::fs::read_to_string(file).unwrap();
        report.extend(violations(&text).into_iter().map(|v| format!("{rel}: {v}")));
    }
    // The layers below the junction: job, engine, rom, analysis, record,
    // piezo, model, instrument, experiment, waveform, poly, lib.rs …
    assert!(checked >= 40, "only {checked} files below the junction");
    assert!(
        report.is_empty(),
        "a Scene below the junction (resolve it in src/plan/ instead):\n{}",
        report.join("\n")
    );
}

#[test]
fn the_jobs_take_plans() {
    // Every job module works on a plan: each names `Plan`.
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("src/job");
    let files = files_with_extension(&root, "rs");
    assert!(files.len() >= 6);
    for file in files {
        let text = std::fs::read_to_string(&file).unwrap();
        assert!(
            has_identifier(&text, "Plan") || has_identifier(&text, "EngineReport"),
            "{} neither takes a Plan nor a finished report",
            file.display()
        );
    }
}
