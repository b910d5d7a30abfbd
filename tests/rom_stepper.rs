//! Reduced-order model A (tripod, MODEL §3) against the physics: the
//! oscillation bound, amplitude and direction trends, static vs kinetic
//! friction, tilt, and the fixed-step cross-check.

mod common;
use common::stepper_params;

use common::{close, mean_velocity_exact_and_fixed_step, scene, steady};
use piezostep::rom::stepper::{stepper_system, velocity_oscillation_bound};
use piezostep::rom::{simulate, Motion, GRAVITY};

#[test]
fn steady_oscillation_meets_the_kinetic_bound_where_the_body_always_slips() {
    // Shipped scene at several amplitudes: the body never sticks, so its
    // acceleration is ±μ_k g at all times and MODEL §5's bounds hold; with
    // bang-bang acceleration they are attained. Tolerance: the steady cycle
    // is the first that repeats its predecessor to 1e-9 of the tip-velocity
    // range, so what is left of the transient can move each extreme by
    // about that much: 2e-9 × range on a difference of extremes.
    for amp in ["200e-6", "250e-6", "300e-6"] {
        let (device, _, m) = steady("tripod.toml", &[&format!("drive.amplitude={amp}")]);
        let (lo, hi) = device.system().tip_velocity_range();
        let slack = 2e-9 * (hi - lo);
        let bound = velocity_oscillation_bound(0.4, 100.0);
        assert_eq!(m.stick_fraction, 0.0);
        assert!(
            m.p2p_velocity <= bound + slack,
            "{amp}: {} > {bound}",
            m.p2p_velocity
        );
        assert!((m.p2p_velocity - bound).abs() <= slack);
        // Position: the same residual over at most a period.
        let pos_bound = 0.4 * GRAVITY / (16.0 * 100.0f64.powi(2));
        let pos_slack = slack * 0.01;
        assert!(
            m.p2p_position <= pos_bound + pos_slack
                && (m.p2p_position - pos_bound).abs() <= pos_slack
        );
    }
}

#[test]
fn oscillation_bound_with_sticking() {
    // Where the body sticks its acceleration is −ÿ_p, up to μ_s g. Over a
    // steady period the rises and falls of v cancel, so
    // p2p ≤ max|a| · T/2. With μ_s = μ_k this is MODEL's μ_k g/(2f).
    for f in ["40", "60", "80"] {
        for mu_s in ["0.4", "0.62"] {
            let (_, s, m) = steady(
                "tripod.toml",
                &[
                    &format!("drive.frequency={f}"),
                    &format!("friction.mu_s={mu_s}"),
                ],
            );
            assert!(m.stick_fraction > 0.0, "f={f}: expected some sticking");
            let t0 = s.cycle_start;
            let max_accel = (0..=20000)
                .map(|k| {
                    s.trajectory
                        .state(t0 + s.period * k as f64 / 20000.0)
                        .a
                        .abs()
                })
                .fold(0.0, f64::max);
            let limit = max_accel * s.period / 2.0;
            assert!(
                m.p2p_velocity <= limit * (1.0 + 1e-9),
                "f={f} μ_s={mu_s}: {} > {limit}",
                m.p2p_velocity
            );
            if mu_s == "0.4" {
                let bound = velocity_oscillation_bound(0.4, f.parse().unwrap());
                assert!(
                    m.p2p_velocity <= bound * (1.0 + 1e-9),
                    "f={f}: {} > {bound}",
                    m.p2p_velocity
                );
            }
        }
    }
}

#[test]
fn mean_velocity_rises_with_amplitude_and_flips_with_direction() {
    let mut last = 0.0;
    for amp in [100e-6, 150e-6, 200e-6, 250e-6, 300e-6] {
        let a = format!("drive.amplitude={amp}");
        let (_, _, fwd) = steady("tripod.toml", &[&a]);
        let (_, _, back) = steady("tripod.toml", &[&a, "drive.direction=-1"]);
        assert!(
            fwd.mean_velocity > last,
            "v̄ not rising at {amp}: {} ≤ {last}",
            fwd.mean_velocity
        );
        // The reversed drive is the mirror image: exact up to rounding.
        assert!(close(back.mean_velocity, -fwd.mean_velocity, 1e-12));
        assert!(close(back.p2p_velocity, fwd.p2p_velocity, 1e-12));
        last = fwd.mean_velocity;
    }
}

#[test]
fn equal_coefficients_give_pure_kinetic_friction() {
    // With μ_s = μ_k there is one friction level: the body acceleration is
    // continuous at every break-away (stick ends where |ÿ_p| = μ_k g, slip
    // starts at μ_k g). With μ_s > μ_k it jumps by exactly (μ_s − μ_k) g.
    for (mu_s, jump) in [(0.4, 0.0), (0.62, 0.22 * GRAVITY)] {
        let (_, s, _) = steady(
            "tripod.toml",
            &["drive.frequency=60", &format!("friction.mu_s={mu_s}")],
        );
        let segs = &s.trajectory.segments;
        let mut breakaways = 0;
        for pair in segs.windows(2) {
            if matches!(pair[0].motion, Motion::Stuck { .. })
                && matches!(pair[1].motion, Motion::Free { .. })
            {
                let t = pair[1].t0;
                let before =
                    piezostep::rom::trajectory::segment_state(&s.trajectory.system, &pair[0], t).a;
                let after = s.trajectory.state(t).a;
                assert!(
                    ((after - before).abs() - jump).abs() <= 1e-9 * GRAVITY,
                    "μ_s={mu_s}: jump {} at {t}",
                    (after - before).abs()
                );
                breakaways += 1;
            }
        }
        assert!(breakaways > 10, "expected break-aways, got {breakaways}");
    }
}

#[test]
fn static_friction_only_matters_where_the_body_sticks() {
    // On the shipped scene the body never sticks with μ_s = 0.62 or 0.4,
    // so μ_s is irrelevant there (bit-identical results).
    let (_, _, a) = steady("tripod.toml", &["friction.mu_s=0.4"]);
    let (_, _, b) = steady("tripod.toml", &[]);
    assert_eq!(a.stick_fraction, 0.0);
    assert_eq!(a.mean_velocity, b.mean_velocity);
    // At 60 Hz it sticks, and a higher μ_s makes it stick more.
    let (_, _, c) = steady("tripod.toml", &["drive.frequency=60", "friction.mu_s=0.4"]);
    let (_, _, d) = steady("tripod.toml", &["drive.frequency=60", "friction.mu_s=0.62"]);
    assert!(d.stick_fraction > c.stick_fraction);
}

#[test]
fn event_driven_agrees_with_fixed_step_at_dt_1e_7() {
    // Plain fixed-step integration is first-order in dt: at dt = 1e-7 s the
    // error in v̄ is O(dt/T) ~ 1e-5 (100 Hz), so 0.1 % is a safe bound.
    for sets in [
        vec![],
        vec!["drive.frequency=60"],
        vec!["drive.amplitude=120e-6", "track.tilt=0.05"],
    ] {
        let sc = scene("tripod.toml", &sets);
        let sys = stepper_system(&stepper_params(&sc));
        let (exact, v_ref) = mean_velocity_exact_and_fixed_step(&sys, 30, 1e-7);
        assert!(
            close(v_ref, exact, 1e-3),
            "{sets:?}: fixed-step {v_ref} vs event-driven {exact}"
        );
    }
}

#[test]
fn tilt_below_the_static_angle_holds_and_above_slides_at_the_kinetic_rate() {
    // No drive motion (tiny amplitude): a body on a track tilted below
    // atan μ_s stays stuck; above it, it accelerates at g (μ_k cos θ − sin θ)
    // (negative: downhill toward −y), exactly.
    let below = (0.62f64).atan() * 0.9;
    let above = (0.62f64).atan() * 1.1;
    for (tilt, moving) in [(below, false), (above, true)] {
        let sc = scene(
            "tripod.toml",
            &["drive.amplitude=1e-12", &format!("track.tilt={tilt}")],
        );
        let sys = stepper_system(&stepper_params(&sc));
        let tr = simulate(&sys, 0.0, 1.0, 0.0).unwrap();
        let end = tr.state(1.0);
        if moving {
            let expect = GRAVITY * (0.4 * tilt.cos() - tilt.sin());
            assert!(close(end.v, expect * 1.0, 1e-9), "{} vs {}", end.v, expect);
        } else {
            assert!(end.y.abs() < 1e-9, "crept {} m", end.y);
        }
    }
}

#[test]
fn uphill_is_slower_and_downhill_faster() {
    let (_, _, flat) = steady("tripod.toml", &[]);
    let (_, _, up) = steady("tripod.toml", &["track.tilt=0.02"]);
    let (_, _, down) = steady("tripod.toml", &["track.tilt=-0.02"]);
    assert!(up.mean_velocity < flat.mean_velocity && flat.mean_velocity < down.mean_velocity);
}
