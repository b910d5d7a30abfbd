//! The 3-D engine's own Poincaré maps (MODEL §5): the steady world's body
//! velocity set to X, one period driven, P[X] read back — over the ROM's
//! region, points and offsets, compared with the ROM's maps key by key and
//! sample by sample.

mod common;
use common::plan_of;

use common::{close, scene, scene_path};
use piezostep::job::engine::{run_3d, EngineReport};
use piezostep::rom::GRAVITY;

fn run(name: &str, sets: &[&str]) -> EngineReport {
    run_3d(&plan_of(&scene(name, sets), &scene_path(name)), |_| {}).expect("engine runs")
}

/// Every sample of the engine's maps against the ROM's at the same X and
/// offset: within μ_k g dt, the velocity one base step of kinetic friction
/// changes (a switch misplaced by one step would cost that much).
fn assert_maps_match_rom(r: &EngineReport, mu_k: f64) {
    let rom = r.rom.as_ref().expect("ROM result");
    assert_eq!(r.maps.len(), rom.maps.len());
    let bound = mu_k * GRAVITY * r.run.dt;
    for (m3, mr) in r.maps.iter().zip(&rom.maps) {
        assert!((m3.offset - mr.offset).abs() < 1e-15);
        assert_eq!(m3.points.len(), mr.points.len());
        for ((x3, p3), (xr, pr)) in m3.points.iter().zip(&mr.points) {
            assert_eq!(x3, xr, "same samples as the ROM");
            assert!(
                (p3 - pr).abs() <= bound,
                "τ = {}: P[{x3}] = {p3} (3-D) against {pr} (ROM), bound {bound}",
                m3.offset
            );
        }
    }
}

/// The targets on the tripod: X* within 0.5 % and γ within 0.02 of
/// the ROM's (measured: −0.001 %, −2e-6); γ* and κ_est agree as well.
#[test]
fn tripod_map_matches_the_rom_map() {
    let r = run("tripod.toml", &[]);
    let s = &r.summary;
    let rom = s.rom.as_ref().unwrap();
    assert!(
        close(s.core.fixed_point, rom.fixed_point, 5e-3),
        "X* {} vs {}",
        s.core.fixed_point,
        rom.fixed_point
    );
    let (g, g_rom) = (s.core.contraction.unwrap(), rom.contraction.unwrap());
    assert!((g - g_rom).abs() < 0.02, "γ {g} vs {g_rom}");
    let (w, w_rom) = (
        s.core.contraction_worst.unwrap(),
        rom.contraction_worst.unwrap(),
    );
    assert!((w - w_rom).abs() < 0.02, "γ* {w} vs {w_rom}");
    assert_eq!(
        s.core.settling_cycles_estimate,
        rom.settling_cycles_estimate
    );
    assert_eq!(s.poincare_maps.len(), 10);
    assert_maps_match_rom(&r, 0.4);
    // The map's fixed point is the steady cycle's own velocity at τ = 0:
    // the run from rest reached it to its steady residual.
    assert!(close(s.core.fixed_point, s.observed.fixed_point, 1e-3));
    // The summary's relative errors compare the map's keys.
    assert!(s.relative_error["contraction"].abs() < 0.02 / g_rom);
}

/// The stage in single mode (φ = 0, the grazing contact at its tip's turning
/// point): X* within 0.5 %, γ and γ* within 0.02 of model B's (measured
/// +0.017 %, +4e-5).
#[test]
fn stage_single_mode_map_matches_model_b() {
    let r = run("stage.toml", &["drive.phase=0"]);
    let s = &r.summary;
    let rom = s.rom.as_ref().unwrap();
    assert!(close(s.core.fixed_point, rom.fixed_point, 5e-3));
    assert!((s.core.contraction.unwrap() - rom.contraction.unwrap()).abs() < 0.02);
    assert!((s.core.contraction_worst.unwrap() - rom.contraction_worst.unwrap()).abs() < 0.02);
    assert_maps_match_rom(&r, 0.2);
}

/// Without maps the map keys are absent (null in JSON), not the observed
/// decay under their name; the observed decay has its own keys.
#[test]
fn without_maps_the_contraction_keys_are_absent() {
    let r = run(
        "tripod.toml",
        &["engine.poincare=false", "engine.cycles=10"],
    );
    let s = &r.summary;
    assert!(r.maps.is_empty() && s.poincare_maps.is_empty());
    assert_eq!(s.core.contraction, None);
    assert_eq!(s.core.contraction_worst, None);
    assert_eq!(s.core.settling_cycles_estimate, None);
    assert!(!s.relative_error.contains_key("contraction"));
    assert!(s.observed.decay > 0.0 && s.observed.decay < 1.0);
    let json = serde_json::to_value(s).unwrap();
    assert!(json["contraction"].is_null());
    assert!(json["observed"]["decay"].is_number());
}

/// The samples run in parallel on independent copies of the world: two
/// runs give bit-identical maps.
#[test]
fn maps_are_deterministic() {
    let sets = [
        "analysis.poincare_shifts=2",
        "analysis.poincare_points=9",
        "engine.cycles=12",
    ];
    let a = run("tripod.toml", &sets);
    let b = run("tripod.toml", &sets);
    assert_eq!(a.maps.len(), 2);
    for (ma, mb) in a.maps.iter().zip(&b.maps) {
        assert_eq!(ma.points, mb.points);
        assert_eq!(ma.fixed_point.to_bits(), mb.fixed_point.to_bits());
    }
}
