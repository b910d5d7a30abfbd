//! Reduced-order model B (two-actuator stage, MODEL §4) against the physics.

mod common;
use common::stage_params;

use common::{close, mean_velocity_exact_and_fixed_step, scene, steady};
use piezostep::rom::stage::{
    half_period_velocity, stage_system, time_fraction_above, wedge_factor,
};
use piezostep::rom::{simulate, GRAVITY};

#[test]
fn half_period_phase_gives_the_constant_median_velocity() {
    // MODEL §4: at φ = 1/2 a constant Ẏ with ẏ₁ > Ẏ on exactly half the
    // period balances the two kinetic forces at all times. The event-driven
    // run reaches it to rounding; 1e-9 is the steady-state tolerance.
    let (device, _, dual) = steady("stage.toml", &[]);
    // Residual transient: the steady cycle repeats its predecessor to 1e-9
    // of the tip-velocity range.
    let (lo, hi) = device.system().tip_velocity_range();
    let slack = 2e-9 * (hi - lo);
    let (_, _, single) = steady("stage.toml", &["drive.phase=0"]);
    let sc = scene("stage.toml", &[]);
    let tip = stage_system(&stage_params(&sc)).contacts[0].tip;
    let median = half_period_velocity(&tip);
    assert!((time_fraction_above(&tip, median) - 0.5).abs() < 1e-12);
    assert!(
        (dual.mean_velocity - median).abs() <= slack,
        "{} vs {median}",
        dual.mean_velocity
    );
    assert!(
        dual.p2p_velocity <= 1e-6 * single.p2p_velocity,
        "{} vs {}",
        dual.p2p_velocity,
        single.p2p_velocity
    );
    assert!(single.p2p_velocity > 0.0);
}

#[test]
fn zero_phase_is_a_single_stepper_with_both_actuators_friction() {
    // φ = 0: both tips move together, so the stage is model A with the tips'
    // motion (model A's tip is body-relative: reversed drive) and the sum
    // of both actuators' friction, μ (P₁ + P₂) / sin γ_c = μ M g / sin γ_c.
    // Same mass, same waveform: identical to rounding.
    // Sticking at 300 Hz, always slipping at 400 and 500 Hz.
    for freq in ["300", "400", "500"] {
        let freq = format!("drive.frequency={freq}");
        let sets = vec!["drive.phase=0", freq.as_str()];
        let (device, sb, b) = steady("stage.toml", &sets);
        let (lo, hi) = device.system().tip_velocity_range();
        let slack = 2e-9 * (hi - lo);
        let sc = scene("stage.toml", &sets);
        let w = wedge_factor(sc.stage.contact_angle);
        let mu_k = format!("friction.mu_k={}", sc.friction.mu_k * w);
        let mu_s = format!("friction.mu_s={}", sc.friction.mu_s * w);
        let f = format!("drive.frequency={}", sc.drive.frequency);
        let mass = format!("tripod.total_mass={}", sc.stage.mass);
        let leg = format!("tripod.leg_mass={}", sc.stage.mass / 10.0);
        let a_sets = [
            "drive.skew=0.52",
            "drive.amplitude=3e-6",
            // The tripod's 3-D base step (unused here) must suit 500 Hz.
            "engine.dt=2e-5",
            "drive.direction=-1",
            &f,
            &mu_k,
            &mu_s,
            &mass,
            &leg,
        ];
        let (_, sa, a) = steady("tripod.toml", &a_sets);
        assert!(
            (b.mean_velocity - a.mean_velocity).abs() <= slack,
            "{sets:?}: B {} vs A {}",
            b.mean_velocity,
            a.mean_velocity
        );
        assert!((b.p2p_velocity - a.p2p_velocity).abs() <= slack);
        assert!((b.stick_fraction - a.stick_fraction).abs() < 1e-9);
        assert_eq!(sa.cycle_index, sb.cycle_index);
        if freq.ends_with("300") {
            assert!(
                b.stick_fraction > 0.01,
                "expected sticking at 300 Hz, φ = 0"
            );
        }
    }
}

#[test]
fn the_wedge_multiplies_the_available_friction_by_one_over_sin_gamma() {
    // At φ = 0 the stage slips on the way back with deceleration
    // μ_k g / sin γ_c: check the free acceleration of a slipping segment.
    for gamma in [0.5, 0.908, 1.2, std::f64::consts::FRAC_PI_2] {
        let sc = scene(
            "stage.toml",
            &["drive.phase=0", &format!("stage.contact_angle={gamma}")],
        );
        let sys = stage_system(&stage_params(&sc));
        let available: f64 = sys.contacts.iter().map(|c| c.mu_k * c.normal_load).sum();
        let expect = 0.2 * sc.stage.mass * GRAVITY / gamma.sin();
        assert!(close(available, expect, 1e-12));
        let tr = simulate(&sys, 0.0, 20.0 * sys.period(), 0.0).unwrap();
        let max_free = tr
            .segments
            .iter()
            .filter_map(|s| match s.motion {
                piezostep::rom::Motion::Free { accel } => Some(accel.abs()),
                _ => None,
            })
            .fold(0.0, f64::max);
        assert!(
            close(max_free, 0.2 * GRAVITY / gamma.sin(), 1e-12),
            "γ={gamma}: {max_free}"
        );
    }
}

#[test]
fn uphill_stage_slows_to_the_gravity_friction_balance() {
    // With tilt θ the mean friction must carry M g sin θ. If the stage moved
    // at a constant v, that needs a time fraction m(v) of tip velocity above
    // v with 2 μ_k N (2 m(v) − 1) = M g sin θ (N per actuator). The actual
    // velocity oscillates within [v_min, v_max]; since the balance is
    // monotone in v, the balance velocity lies in that band, so
    // |v̄ − v_bal| ≤ p2p (MODEL §4 with tilt).
    let (_, _, flat) = steady("stage.toml", &[]);
    let sc = scene("stage.toml", &[]);
    let sys0 = stage_system(&stage_params(&sc));
    let tip = sys0.contacts[0].tip;
    for tilt in [0.002, 0.005, -0.005] {
        let (_, _, m) = steady("stage.toml", &[&format!("track.tilt={tilt}")]);
        let sys = stage_system(&stage_params(&scene(
            "stage.toml",
            &[&format!("track.tilt={tilt}")],
        )));
        let n = sys.contacts[0].normal_load;
        let target = 0.5 + sc.stage.mass * GRAVITY * f64::sin(tilt) / (4.0 * 0.2 * n);
        let (mut lo, mut hi) = tip.range_of_derivative(1);
        for _ in 0..200 {
            let mid = 0.5 * (lo + hi);
            if time_fraction_above(&tip, mid) > target {
                lo = mid
            } else {
                hi = mid
            }
        }
        let v_bal = 0.5 * (lo + hi);
        assert!(
            (m.mean_velocity - v_bal).abs() <= m.p2p_velocity + 1e-12,
            "tilt {tilt}: v̄ {} vs balance {v_bal} (p2p {})",
            m.mean_velocity,
            m.p2p_velocity
        );
        if tilt > 0.0 {
            assert!(m.mean_velocity < flat.mean_velocity);
        } else {
            assert!(m.mean_velocity > flat.mean_velocity);
        }
    }
}

#[test]
fn stage_sticks_to_one_actuator_while_slipping_on_the_other() {
    // Low frequency, φ = 1/4: the stage can follow one tip (static friction
    // holds against the other's kinetic drag) while the other slides.
    let (_, s, m) = steady(
        "stage.toml",
        &[
            "drive.frequency=100",
            "drive.phase=0.25",
            "drive.amplitude=10e-6",
        ],
    );
    assert!(
        m.contact_stick_fraction[0] > 0.1,
        "{:?}",
        m.contact_stick_fraction
    );
    let one_stuck = s
        .trajectory
        .segments_in(s.cycle_start, s.cycle_start + s.period)
        .any(|(_, _, seg)| seg.states[0].is_stick() != seg.states[1].is_stick());
    assert!(one_stuck);
}

#[test]
fn event_driven_agrees_with_fixed_step_at_dt_1e_7() {
    // First-order fixed step at dt = 1e-7 s: the error in v̄ is
    // O(dt/T · v_tip/v̄), ~1e-4 here, so 0.1 % holds. (Near a grazing
    // contact — the stage at 500 Hz, φ = 0 just touches the tip velocity —
    // a fixed step can capture a stick that does not exist: 0.23 % off at
    // 1e-7 s, 1.6e-5 at 5e-8 s. Not used here for that reason.)
    let cases = [
        vec![],
        vec!["drive.phase=0", "drive.frequency=300"],
        vec!["drive.phase=0.25", "drive.frequency=300"],
        vec!["drive.phase=0.25", "track.tilt=0.003"],
    ];
    for sets in cases {
        let sc = scene("stage.toml", &sets);
        let sys = stage_system(&stage_params(&sc));
        let (exact, v_ref) = mean_velocity_exact_and_fixed_step(&sys, 40, 1e-7);
        assert!(
            close(v_ref, exact, 1e-3),
            "{sets:?}: fixed-step {v_ref} vs event-driven {exact}"
        );
    }
}

/// The stage scene with model B's loads following its geometry: centre of
/// mass 12 mm above the contacts (a tall stage; the shipped one is 4.5 mm),
/// moved 50 µm toward stack 2.
const TALL: [&str; 2] = ["stage.com_height=12e-3", "stage.travel=50e-6"];

#[test]
fn loads_that_follow_the_friction_keep_the_stage_in_moment_balance() {
    // Statics of a rigid stage on two supports L apart, its centre of mass
    // δ toward stack 2 and h above the contacts, friction F along y at the
    // contacts: (L/2)(P₂ − P₁) = δ W − h F and P₁ + P₂ = W. In dual mode
    // both contacts slide throughout, so each friction force is
    // μ_k Pᵢ / sin γ_c and the loads can be read back from the forces.
    // Every sample of the steady cycle, to 1e-9 of the weight.
    let mut sets = TALL.to_vec();
    sets.push("drive.phase=0.5");
    let sc = scene("stage.toml", &sets);
    let (_, s, _) = steady("stage.toml", &sets);
    let p = stage_params(&sc);
    let (w, l, h, d) = (p.mass * GRAVITY, p.stack_spacing, p.com_height, p.travel);
    let sin = p.contact_angle.sin();
    for k in 0..200 {
        let t = s.cycle_start + s.period * (k as f64 + 0.5) / 200.0;
        let f = s.trajectory.friction_forces(t);
        let loads: Vec<f64> = f.iter().map(|fi| fi.abs() * sin / p.mu_k).collect();
        let net: f64 = f.iter().sum();
        assert!(
            (loads[0] + loads[1] - w).abs() < 1e-9 * w,
            "t = {t}: {loads:?}"
        );
        let moment = 0.5 * l * (loads[1] - loads[0]) - (d * w - h * net);
        assert!(
            moment.abs() < 1e-9 * w * l,
            "t = {t}: moment residual {moment:e} N m"
        );
    }
}

#[test]
fn loads_that_follow_the_friction_agree_between_integrators() {
    // The event-driven integrator takes the static limit μ_s Σ Pᵢ(F) as a
    // polynomial along a stick, and the slip acceleration from
    // F = Σ −μ_k sᵢ Pᵢ(F); the fixed-step reference takes both per step.
    // The two agree as for fixed loads (the first test's 0.1 % at
    // dt = 1e-7 s), in dual mode, with one contact stuck while the other
    // slides (100 Hz, φ = 1/4), and uphill; and the geometry matters: each
    // v̄ differs from the fixed-load one by more than 5 %.
    let cases = [
        vec![],
        vec![
            "drive.frequency=100",
            "drive.phase=0.25",
            "drive.amplitude=10e-6",
        ],
        vec!["drive.phase=0.25", "track.tilt=0.003"],
    ];
    for sets in cases {
        let mut tall = sets.clone();
        tall.extend_from_slice(&TALL);
        let sys = stage_system(&stage_params(&scene("stage.toml", &tall)));
        assert!(sys.transfers_load());
        let (exact, v_ref) = mean_velocity_exact_and_fixed_step(&sys, 40, 1e-7);
        assert!(
            close(v_ref, exact, 1e-3),
            "{sets:?}: fixed-step {v_ref} vs event-driven {exact}"
        );
        let fixed = stage_system(&stage_params(&scene("stage.toml", &sets)));
        let (flat, _) = mean_velocity_exact_and_fixed_step(&fixed, 40, 1e-5);
        assert!(
            !close(exact, flat, 0.05),
            "{sets:?}: {exact} vs fixed loads {flat}"
        );
    }
}
