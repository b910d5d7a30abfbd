//! Model B with voltage-driven stacks (MODEL §4: `ÿ_i + 2ζω ẏ_i + ω² y_i =
//! K₁ F_i + K₂ V_i`): the reduction to the prescribed-tip model, the
//! Coulomb law at every instant of the steady cycle, the split of the
//! friction between two stacks that both hold the stage, and the
//! sensitivity study with these inputs.

mod common;
use common::plan_of;

use common::{scene, scene_path, steady};
use piezostep::job::run_rom;
use piezostep::rom::{ContactState, Trajectory};

const RIGID_INVERSE: [&str; 3] = [
    "stage.stack.force_gain=0",
    "voltage.coupling=[0.0, 0.0]",
    "stage.input=inverse",
];

#[test]
fn stacks_that_do_not_feel_friction_reproduce_model_b() {
    // K₁ = 0 and no coupling: each stack is driven open loop by V_piezo
    // (200 kHz DAC), follows the waveform to its tracking error (2–4e-4 of
    // the stroke), so the stage must move as in prescribed-tip model B.
    // Tolerance 5e-4 in v̄ (measured 0.9e-4 at φ = 0, 1.1e-4 at φ = ½); the
    // p2p at φ = 0 is set by friction (μ_k g-type bound), so the same 5e-4.
    for phase in ["drive.phase=0", "drive.phase=0.5"] {
        let mut sets = vec![phase];
        sets.extend(RIGID_INVERSE);
        let (_, _, v) = steady("stage_voltage.toml", &sets);
        let (_, _, k) = steady("stage.toml", &[phase]);
        let (mv, mk) = (v.mean_velocity, k.mean_velocity);
        assert!(common::close(mv, mk, 5e-4), "{phase}: v̄ {mv} vs {mk}");
        let (pv, pk) = (v.p2p_velocity, k.p2p_velocity);
        assert!(
            !phase.ends_with('0') || common::close(pv, pk, 5e-4),
            "{phase}: p2p {pv} vs {pk}"
        );
    }
}

/// Check the Coulomb law on `tr` over `[t0, t0 + period]`: sticking
/// contacts move with the stage and need at most μ_s N, slipping ones
/// carry μ_k N against the sliding. Returns the number of samples in which
/// both contacts stick and the largest `|F₁ − F₂|/(μ_s N)` among them.
fn check_coulomb(tr: &Trajectory, t0: f64, period: f64) -> (usize, f64) {
    let c = &tr.system.contacts;
    let v_scale = c[0].tip.peak_velocity();
    let mut both = (0, 0.0_f64);
    for k in 0..20_000 {
        let t = t0 + period * k as f64 / 20_000.0;
        let v = tr.state(t).v;
        let u = tr.contact_velocities(t);
        let f = tr.friction_forces(t);
        let states = tr.contact_states(t);
        for i in 0..2 {
            match states[i] {
                ContactState::Stick => {
                    // Tolerance: the integrator's 1e-10 relative tolerance,
                    // accumulated over a stick phase, and Hermite interpolation.
                    assert!(
                        (v - u[i]).abs() < 1e-7 * v_scale,
                        "t {t}: stage {v} vs tip {}",
                        u[i]
                    );
                    assert!(
                        f[i].abs() <= c[i].static_limit() * (1.0 + 1e-9),
                        "t {t}: {f:?}"
                    );
                }
                ContactState::Slip(s) => {
                    assert!((f[i] - c[i].kinetic_force(s)).abs() < 1e-12, "t {t}: {f:?}");
                    assert!(
                        s * (v - u[i]) > -1e-7 * v_scale,
                        "t {t}: slides against {s}"
                    );
                }
            }
        }
        if states.iter().all(|s| s.is_stick()) {
            both.0 += 1;
            both.1 = both.1.max((f[0] - f[1]).abs() / c[0].static_limit());
        }
    }
    both
}

#[test]
fn the_stage_sticks_and_slips_by_coulomb_on_compliant_stacks() {
    // The shipped scene (stacks at 4147 and 6150 Hz, coupled) in single
    // mode (φ = 0: the stage sticks to a stack 3 % of the time) and in dual
    // mode.
    for phase in ["drive.phase=0", "drive.phase=0.5"] {
        let (_, s, m) = steady("stage_voltage.toml", &[phase]);
        let (both, split) = check_coulomb(&s.trajectory, s.cycle_start, s.period);
        println!("{phase}: both stick in {both} of 20000 samples; split {split:.2e}");
        if phase.ends_with('0') {
            assert!(
                m.stick_fraction > 0.01,
                "{phase}: stick {}",
                m.stick_fraction
            );
            // Both stacks hold the stage at times (1.7 % of the cycle): the
            // stage-equals-tip check above then tests the determinate split
            // (unequal stacks: measured up to 0.19 μ_s N apart) — sharing
            // by normal load instead lets one tip drift off the stage.
            assert!(both > 100, "{phase}: both stick in {both} samples");
        }
    }
}

#[test]
fn two_equal_stacks_holding_the_stage_share_its_friction_equally() {
    // Identical stacks, identical inputs (φ = 0), no coupling: the two
    // contacts are exchangeable, so whenever both hold the stage the
    // (determinate, by the stacks' compliance) split must be equal — to the
    // integrator's tolerance, 1e-6 of μ_s N.
    let sets = [
        "drive.phase=0",
        "stage.stack.omega=[26056.4, 26056.4]",
        "voltage.coupling=[0.0, 0.0]",
    ];
    let (_, s, _) = steady("stage_voltage.toml", &sets);
    let (both, split) = check_coulomb(&s.trajectory, s.cycle_start, s.period);
    println!("both stick in {both} of 20000 samples; split {split:.2e}");
    assert!(both > 0, "both stacks never hold the stage together");
    assert!(split < 1e-6, "unequal split {split}");
}

#[test]
fn the_sensitivity_study_runs_with_the_stack_inputs_held() {
    // e_ss for ±5 % of ω₁, ζ, M and μ_k with the optimal inverse computed for
    // the nominal stacks and held. In dual mode the stage moves at the median
    // tip velocity (MODEL §4), set by the tips, not by M or μ_k: those move
    // e_ss by well under 1 %; a 5 % error in ω₁ mis-inverts stack 1 and
    // shows up more strongly than the friction coefficient does.
    let sc = scene("stage_voltage.toml", &[]);
    let r = run_rom(&plan_of(&sc, &scene_path("stage_voltage.toml")), |_| {}).unwrap();
    let keys: Vec<&str> = r.sensitivity.iter().map(|e| e.key.as_str()).collect();
    for key in [
        "stage.stack.omega[0]",
        "stage.stack.zeta",
        "stage.mass",
        "friction.mu_k",
    ] {
        assert_eq!(
            keys.iter().filter(|k| **k == key).count(),
            2,
            "{key}: {keys:?}"
        );
    }
    let worst = |key: &str| common::worst_e_ss(&r, key);
    println!(
        "e_ss: ω₁ {:.2e}, ζ {:.2e}, M {:.2e}, μ_k {:.2e}",
        worst("stage.stack.omega[0]"),
        worst("stage.stack.zeta"),
        worst("stage.mass"),
        worst("friction.mu_k")
    );
    // e_ss is in percent.
    assert!(worst("stage.mass") < 1.0 && worst("friction.mu_k") < 1.0);
    assert!(worst("stage.stack.omega[0]") > worst("friction.mu_k"));
}
