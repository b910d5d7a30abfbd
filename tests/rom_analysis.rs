//! Analysis quantities (MODEL §5): Poincaré maps, contraction, settling,
//! sticking sets, sensitivity.

mod common;
use common::plan_of;

use common::{scene, scene_path, steady};
use piezostep::analysis::steady::cycle_distance;
use piezostep::analysis::{settling_estimate, sticking_sets};
use piezostep::job::run_rom;
use piezostep::rom::GRAVITY;

#[test]
fn fixed_points_equal_the_simulated_steady_state_at_every_offset() {
    // X*(τ) is found by root finding on P[X] − X, independently of the run
    // from rest; both must give the steady velocity at τ. Tolerance: the
    // run's steady cycle repeats to 1e-9 of the tip-velocity range.
    for (name, sets) in [
        ("tripod.toml", vec![]),
        ("stage.toml", vec![]),
        ("tripod.toml", vec!["drive.frequency=60"]),
    ] {
        let sc = scene(name, &sets);
        let report = run_rom(&plan_of(&sc, &scene_path(name)), |_| {}).unwrap();
        let (lo, hi) = report.device.system().tip_velocity_range();
        for map in &report.maps {
            let v = report.steady.velocity(map.offset);
            assert!(
                (map.fixed_point - v).abs() <= 2e-9 * (hi - lo),
                "{name} τ={}: X* {} vs steady {v}",
                map.offset,
                map.fixed_point
            );
        }
    }
}

#[test]
fn shipped_scenes_are_contractive() {
    for name in ["tripod.toml", "stage.toml"] {
        let sc = scene(name, &[]);
        let r = run_rom(&plan_of(&sc, &scene_path(name)), |_| {}).unwrap();
        assert_eq!(r.maps.len(), 10);
        assert!(
            r.contraction() < 1.0 && r.contraction_worst() < 1.0,
            "{name}: γ {} γ* {}",
            r.contraction(),
            r.contraction_worst()
        );
        assert!(r.contraction_worst() >= r.contraction());
        // The definition: |P[X] − X*| ≤ γ |X − X*| at every sample.
        for m in &r.maps {
            for (x, p) in &m.points {
                assert!(
                    (p - m.fixed_point).abs()
                        <= m.contraction * (x - m.fixed_point).abs() * (1.0 + 1e-12) + 1e-15
                );
            }
        }
    }
}

#[test]
fn a_map_that_always_ends_in_a_stick_is_constant() {
    // At 30 Hz every initial velocity ends the period stuck to the tip, so
    // P[X] = ẏ_tip(T) for all X: γ = 0 (MODEL §5's finite-time settling).
    let sc = scene("tripod.toml", &["drive.frequency=30"]);
    let r = run_rom(&plan_of(&sc, &scene_path("tripod.toml")), |_| {}).unwrap();
    assert_eq!(r.contraction(), 0.0);
    for (_, p) in &r.maps[0].points {
        assert!((p - r.maps[0].fixed_point).abs() < 1e-15);
    }
}

#[test]
fn settling_counts_cycles_to_two_percent_of_the_first_distance() {
    let sc = scene("tripod.toml", &[]);
    let r = run_rom(&plan_of(&sc, &scene_path("tripod.toml")), |_| {}).unwrap();
    let s = &r.steady;
    let d = |k: usize| {
        cycle_distance(
            &s.trajectory,
            (k - 1) as f64 * s.period,
            s.cycle_start,
            s.period,
            500,
        )
    };
    let kappa = r.settling.cycles.unwrap();
    assert!(kappa >= 2);
    assert!(d(kappa) <= 0.02 * d(1));
    assert!(d(kappa - 1) > 0.02 * d(1));
    // The estimate solves (γ*)^κ ≤ 0.02.
    let g = r.contraction_worst();
    let est = r.settling_estimate.unwrap();
    assert!(g.powi(est as i32) <= 0.02 && g.powi(est as i32 - 1) > 0.02);
    // If every cycle contracted by at most γ*, d_k ≤ γ*^(k−1) d_1, so the
    // count cannot exceed κ_est + 1.
    assert!(kappa <= est + 1, "κ {kappa} vs κ_est {est}");
}

#[test]
fn settling_estimate_edge_cases() {
    assert_eq!(settling_estimate(0.0, 0.02), Some(1));
    assert_eq!(settling_estimate(0.5, 0.02), Some(6)); // 0.5^6 = 0.0156
    assert_eq!(settling_estimate(1.0, 0.02), None);
}

#[test]
fn potential_sticking_set_is_where_the_tip_acceleration_is_below_mu_s_g() {
    // Model A: S = {t : |ÿ_p(t)| < μ_s g}. Compare the exact measure with a
    // dense sampling of the waveform (1e5 samples: error ≤ 2 jumps × 1e-5).
    for f in ["60", "100"] {
        let (_, s, m) = steady("tripod.toml", &[&format!("drive.frequency={f}")]);
        let sets = sticking_sets(&s.trajectory, s.cycle_start, s.period);
        let tip = s.trajectory.system.contacts[0].tip;
        let n = 100_000;
        let inside = (0..n)
            .filter(|k| {
                tip.acceleration(s.cycle_start + s.period * (*k as f64 + 0.5) / n as f64)
                    .abs()
                    < 0.62 * GRAVITY
            })
            .count();
        assert!((sets.potential_fraction[0] - inside as f64 / n as f64).abs() < 1e-4);
        // The body can only stick where static friction can hold it: S* ⊂ S.
        for (a, b) in &sets.actual[0] {
            let held = sets.potential[0]
                .iter()
                .any(|(p, q)| p - 1e-12 <= *a && *b <= q + 1e-12);
            assert!(held, "stick interval [{a}, {b}] outside S");
        }
        assert!((sets.actual_fraction[0] - m.stick_fraction).abs() < 1e-12);
    }
}

#[test]
fn sensitivity_of_the_kinematic_tripod() {
    // With prescribed tips every force scales with M_t (friction μ M g,
    // inertia M a), so the mass drops out: e_ss = 0 exactly. μ_k does matter.
    let sc = scene("tripod.toml", &[]);
    let r = run_rom(&plan_of(&sc, &scene_path("tripod.toml")), |_| {}).unwrap();
    let mass: Vec<_> = r
        .sensitivity
        .iter()
        .filter(|e| e.key == "tripod.total_mass")
        .collect();
    assert_eq!(mass.len(), 2);
    assert!(mass.iter().all(|e| e.e_ss.abs() < 1e-9));
    let mu: Vec<_> = r
        .sensitivity
        .iter()
        .filter(|e| e.key == "friction.mu_k")
        .collect();
    assert!(mu.iter().all(|e| e.e_ss.abs() > 0.1));
    // More kinetic friction brakes the backward slip harder: opposite signs.
    assert!(mu[0].e_ss * mu[1].e_ss < 0.0);
}

#[test]
fn dual_mode_velocity_is_insensitive_to_mass_and_friction() {
    // At φ = 1/2 the steady velocity is the tip velocity's median (MODEL §4),
    // which depends on neither M nor μ_k, as long as it is reached.
    let sc = scene("stage.toml", &[]);
    let r = run_rom(&plan_of(&sc, &scene_path("stage.toml")), |_| {}).unwrap();
    assert_eq!(r.sensitivity.len(), 4);
    for e in &r.sensitivity {
        assert!(e.e_ss.abs() < 1e-4, "{} {:+}: {}", e.key, e.change, e.e_ss);
    }
}
