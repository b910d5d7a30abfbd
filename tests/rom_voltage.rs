//! Model A with voltage-driven legs (MODEL §3): the co-integrated modal tip
//! against the prescribed-tip model, and the feedforward inputs.

mod common;
use common::plan_of;

use common::{scene, scene_path, steady};
use piezostep::job::run_rom;

/// Largest tip tracking error |y_p − y_d| over the steady cycle, m.
fn tracking_error(sets: &[&str]) -> f64 {
    let (_, s, _) = steady("tripod_voltage.toml", sets);
    let tip = s.trajectory.system.contacts[0].tip; // −y_d (body-relative reversed)
    (0..=2000)
        .map(|k| {
            let t = s.cycle_start + s.period * k as f64 / 2000.0;
            (s.trajectory.tip_states(t).unwrap()[0].y + tip.position(t)).abs()
        })
        .fold(0.0, f64::max)
}

/// Legs that do not feel the body, played the ideal continuous input (an
/// infinitely fast DAC), so that inversion is exact to the RK tolerance.
const DECOUPLED: [&str; 3] = ["tripod.leg.k1=0", "tripod.leg.k2=0", "voltage.dac_rate=0"];

#[test]
fn decoupled_legs_with_the_inverse_input_reproduce_the_prescribed_model() {
    // With K₁ = K₂ = 0 the leg does not feel the body, V_piezo inverts it
    // exactly, so the tip follows y_d and the body must move as in the
    // prescribed-tip model. Tolerance: the RK tolerance (1e-10) and the
    // steady tolerance (1e-7 of the tip-velocity range ≈ 2e-8 m/s) allow
    // ~1e-6 relative in v̄. Checked where the body always slips (100 Hz) and
    // where it sticks (60 Hz, which exercises the stick-mode equations).
    for f in ["100", "60"] {
        let freq = format!("drive.frequency={f}");
        let mut sets = vec!["tripod.input=inverse", freq.as_str()];
        sets.extend(DECOUPLED);
        let (_, _, v) = steady("tripod_voltage.toml", &sets);
        let (_, _, k) = steady("tripod.toml", &[freq.as_str()]);
        assert!(
            (v.mean_velocity - k.mean_velocity).abs() <= 1e-6 * k.mean_velocity.abs().max(1e-3),
            "{f} Hz: {} vs {}",
            v.mean_velocity,
            k.mean_velocity
        );
        assert!((v.p2p_velocity - k.p2p_velocity).abs() <= 1e-5 * k.p2p_velocity);
        assert!((v.stick_fraction - k.stick_fraction).abs() <= 1e-5);
    }
}

#[test]
fn inversion_tracks_and_the_static_gain_does_not() {
    // Decoupled leg: V_piezo inverts the dynamics exactly (error at the RK
    // tolerance, < 1e-6 of the 200 µm stroke); V_DC = y/K_DC ignores the
    // 239 Hz resonance that the 100 Hz drive's harmonics excite, and misses
    // by a large fraction of the stroke.
    let amp = 200e-6;
    let mut inv = vec!["tripod.input=inverse"];
    inv.extend(DECOUPLED);
    let mut dc = vec!["tripod.input=dc"];
    dc.extend(DECOUPLED);
    let e_inv = tracking_error(&inv);
    let e_dc = tracking_error(&dc);
    assert!(e_inv < 1e-6 * amp, "inverse: {e_inv}");
    assert!(e_dc > 0.1 * amp, "dc: {e_dc}");
}

#[test]
fn friction_feedforward_reduces_tracking_error_of_the_loaded_leg() {
    // Coupled leg (K₁, K₂ of MODEL §1A): the friction force and the body's
    // acceleration push the tip off; V_friction subtracts their steady
    // (prescribed-tip) values, so tracking improves over V_piezo alone.
    let e_inv = tracking_error(&["tripod.input=inverse"]);
    let e_ff = tracking_error(&["tripod.input=inverse+friction"]);
    assert!(
        e_ff < 0.5 * e_inv,
        "inverse {e_inv} vs inverse+friction {e_ff}"
    );
}

#[test]
fn sensitivity_study_runs_with_the_input_held_fixed() {
    let sc = scene("tripod_voltage.toml", &[]);
    let r = run_rom(&plan_of(&sc, &scene_path("tripod_voltage.toml")), |_| {}).unwrap();
    let keys: Vec<&str> = r.sensitivity.iter().map(|e| e.key.as_str()).collect();
    assert_eq!(
        keys,
        [
            "tripod.leg.omega",
            "tripod.leg.omega",
            "tripod.leg.zeta",
            "tripod.leg.zeta",
            "tripod.total_mass",
            "tripod.total_mass",
            "friction.mu_k",
            "friction.mu_k"
        ]
    );
    assert!(r.sensitivity.iter().all(|e| e.e_ss.is_finite()));
    // With the input fixed, the mass matters through the leg coupling K₂ F/3
    // (it scales the friction force the leg feels) — unlike the kinematic
    // model, where it drops out exactly.
    let mass = r
        .sensitivity
        .iter()
        .find(|e| e.key == "tripod.total_mass")
        .unwrap();
    assert!(mass.e_ss.abs() > 0.01);
}

#[test]
fn decoupled_leg_makes_the_mass_drop_out_again() {
    // K₂ = 0: the leg no longer feels the friction force, so (as for
    // prescribed tips) M_t scales every force and cancels: e_ss ≈ 0 to the
    // integrator's tolerance.
    let sc = scene(
        "tripod_voltage.toml",
        &[
            "tripod.leg.k1=0",
            "tripod.leg.k2=0",
            "analysis.sensitivity_keys=[\"tripod.total_mass\"]",
        ],
    );
    let r = run_rom(&plan_of(&sc, &scene_path("tripod_voltage.toml")), |_| {}).unwrap();
    for e in &r.sensitivity {
        assert!(e.e_ss.abs() < 1e-4, "{e:?}");
    }
}

#[test]
fn shipped_sensitivity_study_runs_with_dac_inputs_and_omega_dominates() {
    // scenes/studies/sensitivity.toml: the DAC-sampled V_piezo + V_friction
    // and the optimal inverse, each held at its nominal value while the
    // plant is off by ±5 %. A 5 % error in ω₁ mistunes the inversion of the
    // 239 Hz mode the drive's harmonics excite (ω₁² y is the largest term of
    // V_piezo); ζ₁ enters only through 2ζ₁ω₁ẏ, 20× smaller: so |e_ss(ω₁)| must
    // exceed |e_ss(ζ₁)| by at least 10× for both inputs.
    for input in ["inverse+friction", "optimal"] {
        let set = format!("tripod.input={input}");
        let sc = scene("studies/sensitivity.toml", &[&set]);
        let r = run_rom(
            &plan_of(&sc, &scene_path("studies/sensitivity.toml")),
            |_| {},
        )
        .unwrap();
        assert_eq!(r.sensitivity.len(), 8, "{input}");
        let worst = |key: &str| common::worst_e_ss(&r, key);
        assert!(r.sensitivity.iter().all(|e| e.e_ss.is_finite()));
        assert!(
            worst("tripod.leg.omega") > 10.0 * worst("tripod.leg.zeta"),
            "{input}: ω₁ {} vs ζ₁ {}",
            worst("tripod.leg.omega"),
            worst("tripod.leg.zeta")
        );
    }
}
