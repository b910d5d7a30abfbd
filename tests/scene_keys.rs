//! The scene-key reference (docs/scene-keys.md) is generated from the
//! schema and must be current; and it must cover every key the shipped
//! scenes and studies use, so a key cannot be accepted yet undocumented.

mod common;

use common::dotted_keys;
use std::path::Path;

fn repo() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

#[test]
fn the_scene_key_reference_is_current() {
    let file = repo().join("docs/scene-keys.md");
    let on_disk = std::fs::read_to_string(&file).unwrap_or_default();
    let generated = piezostep::scene::key_reference();
    assert!(
        on_disk == generated,
        "{} is stale: regenerate it with `cargo run --release -- keys > docs/scene-keys.md`",
        file.display()
    );
}

#[test]
fn every_key_of_every_shipped_scene_is_in_the_reference() {
    let documented: Vec<String> = piezostep::scene::key_rows()
        .into_iter()
        .flat_map(|(_, rows)| rows)
        .map(|r| r.key)
        .collect();
    let files = common::files_with_extension(&repo().join("scenes"), "toml");
    assert!(files.len() >= 10, "shipped scenes not found");
    let mut missing = Vec::new();
    let mut seen = 0;
    for f in files {
        let t: toml::Table = std::fs::read_to_string(&f).unwrap().parse().unwrap();
        let mut ks = Vec::new();
        dotted_keys(&t, "", false, &mut ks);
        for k in ks {
            seen += 1;
            if !documented.contains(&k) {
                missing.push(format!("{}: {k}", f.display()));
            }
        }
    }
    assert!(seen > 200, "only {seen} keys read");
    assert!(
        missing.is_empty(),
        "keys not in the reference:\n{}",
        missing.join("\n")
    );
}

#[test]
fn the_reference_gives_types_defaults_and_units() {
    // Spot checks against schema.rs, so a broken walker cannot produce an
    // empty or wrong table that is then faithfully "current".
    let rows: Vec<_> = piezostep::scene::key_rows()
        .into_iter()
        .flat_map(|(_, r)| r)
        .collect();
    let row = |k: &str| {
        rows.iter()
            .find(|r| r.key == k)
            .unwrap_or_else(|| panic!("no row {k}"))
    };
    assert_eq!(row("engine.cycles").default, "20");
    assert_eq!(row("engine.contact_frequency").default, "3000.0");
    assert_eq!(row("engine.poincare").default, "true");
    assert_eq!(row("engine.dt").default, "required");
    assert_eq!(row("device").kind, "\"tripod\" | \"stage\"");
    assert!(row("drive.frequency").meaning.contains("Hz"));
    assert_eq!(row("imperfections.gain").kind, "[number; 2]");
    assert!(row("instrument.velocity.method")
        .kind
        .contains("\"lowpass\""));
    assert!(rows.iter().any(|r| r.key == "instrument.filters[].cutoff"));
    assert!(rows.iter().any(|r| r.key == "extends"));
}
