//! Friction laws beyond Coulomb (`friction.law`): each bristle law's rigid
//! limit, the Stribeck law's Coulomb limit, the stiff integrator against a
//! tight reference, the analysis on every law, and bad parameters.

mod common;

use common::{piezostep, plan, scene_path, steady, validate_json};
use piezostep::analysis::Approach;
use piezostep::job::{device, steady_metrics};

/// Steady mean velocity of a shipped scene with overrides, m/s.
fn mean_velocity(name: &str, sets: &[&str]) -> f64 {
    steady(name, sets).2.mean_velocity
}

/// Relative distances of `values` from `limit`, and the convergence rate
/// over the last decade (decades of error per decade of the parameter, the
/// parameter stepping by ×10): the asymptotic rate, nearest the limit.
fn convergence(values: &[f64], limit: f64) -> (Vec<f64>, f64) {
    let errors: Vec<f64> = values.iter().map(|v| ((v - limit) / limit).abs()).collect();
    let n = errors.len();
    let rate = (errors[n - 2] / errors[n - 1]).log10();
    (errors, rate)
}

#[test]
fn bristle_laws_reach_their_rigid_limits_at_the_rate_of_the_bristle_compliance() {
    // σ₀ → ∞: LuGre and the elasto-plastic law become the static Stribeck
    // law (same v_s), Dahl becomes Coulomb with μ_s = μ_k. The error left
    // at finite σ₀ comes from the bristle's compliance: a pre-sliding
    // deflection F/σ₀ and a ringing time √(M/σ₀) at every transition,
    // so it should fall as σ₀^(-1/2) (rate 0.5 per decade).
    let stribeck = mean_velocity("tripod.toml", &["friction.law=\"stribeck\""]);
    let coulomb_equal = mean_velocity("tripod.toml", &["friction.mu_s=0.4"]);
    let cases = [
        ("lugre", stribeck),
        ("elastoplastic", stribeck),
        ("dahl", coulomb_equal),
    ];
    for (law, limit) in cases {
        let values: Vec<f64> = ["1e6", "1e7", "1e8"]
            .iter()
            .map(|s0| {
                let law = format!("friction.law=\"{law}\"");
                let s0 = format!("friction.sigma0={s0}");
                mean_velocity("tripod.toml", &[&law, &s0])
            })
            .collect();
        let (errors, rate) = convergence(&values, limit);
        eprintln!("{law}: v̄ {values:?} → {limit}, errors {errors:?}, rate {rate:.2}/decade");
        assert!(
            errors.windows(2).all(|w| w[1] < w[0]),
            "{law}: not converging: {errors:?}"
        );
        assert!((0.35..0.65).contains(&rate), "{law}: rate {rate}");
        assert!(
            errors[2] < 0.01,
            "{law}: {:.3} % off at σ₀ = 1e8",
            errors[2] * 100.0
        );
    }
}

#[test]
fn the_stribeck_law_becomes_coulomb_as_the_stribeck_velocity_vanishes() {
    // The Stribeck curve differs from Coulomb's step only for |v| ≲ v_s,
    // which a body accelerating at ~μ g crosses in a time ∝ v_s: the
    // error in v̄ falls linearly in v_s once v_s is small (0.68 decades
    // per decade from 1e-3 to 1e-4 m/s, 0.88 from 1e-4 to 1e-5 here).
    let coulomb = mean_velocity("tripod.toml", &[]);
    let values: Vec<f64> = ["1e-3", "1e-4", "1e-5"]
        .iter()
        .map(|vs| {
            let vs = format!("friction.stribeck_velocity={vs}");
            mean_velocity("tripod.toml", &["friction.law=\"stribeck\"", &vs])
        })
        .collect();
    let (errors, rate) = convergence(&values, coulomb);
    eprintln!("stribeck: v̄ {values:?} → {coulomb}, errors {errors:?}, rate {rate:.2}/decade");
    assert!(errors.windows(2).all(|w| w[1] < w[0]), "{errors:?}");
    assert!((0.7..1.3).contains(&rate), "rate {rate}");
    assert!(errors[2] < 2e-3, "{errors:?}");
}

#[test]
fn the_stiff_integration_matches_a_tight_reference() {
    // The default tolerance (1e-7 per step) against 1e-11, LuGre on both
    // devices, kinematic tips and the lab tripod's voltage-driven legs:
    // the steady mean and p2p velocity agree to 1e-5 of the p2p. The runs
    // keep only their latest cycles (Approach::Shooting: a bristle device
    // is not shot, only run from rest): at 1e-11 the lab tripod takes
    // ~23 000 steps a cycle, and its whole run from rest would exceed the
    // memory budget (MAX_SEGMENTS).
    let steady = |name: &str, sets: &[&str]| {
        let plan = plan(name, sets);
        let (device, _) = device(&plan).unwrap();
        let (s, m) = steady_metrics(&device, &plan.simulation, Approach::Shooting).unwrap();
        assert!(s.converged, "{name} {sets:?}");
        m
    };
    for (name, extra) in [
        ("tripod.toml", None),
        ("stage.toml", None),
        ("lab/tripod.toml", Some("drive.amplitude=175e-6")),
    ] {
        let mut sets = vec!["friction.law=\"lugre\""];
        sets.extend(extra);
        let loose = steady(name, &sets);
        sets.push("simulation.bristle_tolerance=1e-11");
        let tight = steady(name, &sets);
        let scale = tight.p2p_velocity;
        let dv = (loose.mean_velocity - tight.mean_velocity).abs();
        let dp = (loose.p2p_velocity - tight.p2p_velocity).abs();
        eprintln!("{name}: Δv̄ {dv:e}, Δp2p {dp:e} (p2p {scale:e})");
        assert!(
            dv <= 1e-5 * scale && dp <= 1e-5 * scale,
            "{name}: {dv:e} {dp:e}"
        );
    }
}

#[test]
fn the_half_period_phase_cancels_the_oscillation_under_every_law() {
    // MODEL §4's argument needs only a friction law odd in the sliding
    // velocity: shifting by half a period swaps the two stacks' forces.
    // The bristle laws keep a memory (z), so the cancellation is not
    // exact; it must still remove ≥ 98 % of the single-mode p2p.
    for law in ["stribeck", "dahl", "lugre", "elastoplastic"] {
        let law_set = format!("friction.law=\"{law}\"");
        let single = steady("stage.toml", &[&law_set, "drive.phase=0"]).2;
        let dual = steady("stage.toml", &[&law_set, "drive.phase=0.5"]).2;
        let ratio = dual.p2p_velocity / single.p2p_velocity;
        eprintln!("{law}: dual/single p2p {ratio:.4}");
        assert!(ratio < 0.02, "{law}: dual/single = {ratio}");
        assert!(single.mean_velocity > 0.0 && dual.mean_velocity > 0.0);
    }
}

#[test]
fn maps_settling_and_sticking_work_for_a_bristle_law() {
    // The rom job on LuGre: the Poincaré map's fixed point is the steady
    // cycle's start velocity, the map contracts, settling is counted, and
    // the stick fraction (|v| below the stick velocity) lies in [0, 1].
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let scene = scene_path("tripod.toml");
    let o = piezostep(&[
        "rom",
        scene.to_str().unwrap(),
        "--set",
        "friction.law=\"lugre\"",
        "--no-rrd",
        "--quiet",
        "--json",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(j["friction_law"], "lugre");
    let p = plan("tripod.toml", &["friction.law=\"lugre\""]);
    let (dev, _) = device(&p).unwrap();
    let (s, m) = steady_metrics(&dev, &p.simulation, Approach::FromRest).unwrap();
    let start = s.trajectory.state(s.cycle_start).v;
    let x_star = j["fixed_point"].as_f64().unwrap();
    assert!(
        (x_star - start).abs() <= 1e-6 * m.p2p_velocity,
        "X* {x_star} vs the steady cycle's start {start}"
    );
    let gamma = j["contraction"].as_f64().unwrap();
    assert!(gamma > 0.0 && gamma < 1.0, "γ = {gamma}");
    assert!(j["settling_cycles"].as_u64().unwrap() >= 1);
    let stick = j["stick_fraction"].as_f64().unwrap();
    assert!(
        (0.0..=1.0).contains(&stick) && stick > 0.0,
        "stick fraction {stick}"
    );
}

#[test]
fn bad_law_parameters_are_refused_by_name() {
    let scene = scene_path("tripod.toml");
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    for (set, key) in [
        ("friction.sigma0=-1e5", "friction.sigma0"),
        ("friction.stribeck_velocity=0", "friction.stribeck_velocity"),
        ("friction.sigma1=-3", "friction.sigma1"),
        ("friction.breakaway_ratio=1.5", "friction.breakaway_ratio"),
        ("friction.law=\"viscous\"", "friction.law"),
        (
            "simulation.bristle_tolerance=0",
            "simulation.bristle_tolerance",
        ),
    ] {
        let o = piezostep(&[
            "rom",
            scene.to_str().unwrap(),
            "--set",
            set,
            "--no-rrd",
            "--quiet",
            "--out",
            out.to_str().unwrap(),
        ]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{set} was accepted");
        assert!(
            err.contains(key) && err.contains("tripod.toml"),
            "{set}: {err}"
        );
        assert!(!err.contains("panicked"), "{set}: {err}");
    }
    // The 3-D engine is Coulomb's: another law is refused by name.
    let o = piezostep(&[
        "run",
        scene.to_str().unwrap(),
        "--set",
        "friction.law=\"lugre\"",
        "--no-rrd",
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(
        err.contains("friction.law") && err.contains("coulomb"),
        "{err}"
    );
}

#[test]
fn sweep_varies_a_law_parameter() {
    // `sweep --vary friction.sigma0=…` on LuGre: each row's v̄ is that of
    // the single steady run at its σ₀ (to the bristle laws' steady
    // tolerance, 1e-7 of the tip-velocity range, on v̄ ~ 0.1 of it).
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("sweep");
    let scene = scene_path("tripod.toml");
    let o = piezostep(&[
        "sweep",
        scene.to_str().unwrap(),
        "--set",
        "friction.law=\"lugre\"",
        "--vary",
        "friction.sigma0=1e6,1e7",
        "--engine",
        "rom",
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = std::fs::read_to_string(out.join("sweep.csv")).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let (key, mean) = (col("friction.sigma0"), col("rom_mean_velocity"));
    let rows: Vec<Vec<String>> = lines
        .map(|l| l.split(',').map(String::from).collect())
        .collect();
    assert_eq!(rows.len(), 2);
    for r in rows {
        let s0: f64 = r[key].parse().unwrap();
        let swept: f64 = r[mean].parse().unwrap();
        let sets = [
            "friction.law=\"lugre\"".to_string(),
            format!("friction.sigma0={s0}"),
        ];
        let sets: Vec<&str> = sets.iter().map(String::as_str).collect();
        let single = mean_velocity("tripod.toml", &sets);
        assert!(
            ((swept - single) / single).abs() < 1e-5,
            "σ₀ = {s0}: sweep {swept} vs single {single}"
        );
    }
}

#[test]
fn validate_puts_every_law_beside_coulomb_with_their_curves() {
    // The stage's single and dual modes through the lab's instrument chain,
    // under each law: each law predicts a smaller dual-mode p2p than
    // single-mode (the half-period cancellation), and the report carries
    // the laws' curves: LuGre's and the elasto-plastic steady force lie on
    // the Stribeck law's curve, Dahl's on Coulomb's.
    let dir = tempfile::tempdir().unwrap();
    let j = validate_json("stage_modes.toml", dir.path());
    let report = &j[0];
    for law in ["stribeck_rom", "dahl_rom", "lugre_rom", "elastoplastic_rom"] {
        let v = report["variants"]
            .as_array()
            .unwrap()
            .iter()
            .find(|v| v["variant"] == law)
            .unwrap_or_else(|| panic!("no {law} variant"));
        assert!(v["error"].is_null(), "{law}: {}", v["error"]);
        let p: Vec<f64> = v["predicted"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect();
        assert!(p[1] < p[0], "{law}: dual {} ≥ single {}", p[1], p[0]);
        assert!(v["chi2"].as_f64().unwrap().is_finite());
    }
    let curves = &report["friction_laws"];
    let sliding = |law: &str| -> Vec<f64> {
        curves["sliding"]
            .as_array()
            .unwrap()
            .iter()
            .find(|c| c["law"] == law)
            .unwrap()["points"]
            .as_array()
            .unwrap()
            .iter()
            .map(|p| p[1].as_f64().unwrap())
            .collect()
    };
    assert_eq!(sliding("lugre"), sliding("stribeck"));
    assert_eq!(sliding("elastoplastic"), sliding("stribeck"));
    assert_eq!(sliding("dahl"), sliding("coulomb"));
    assert!(dir.path().join("friction_laws_stage_modes.png").exists());
}
