//! The 3-D tripod (Rapier + contact hooks) against model A and statics.

mod common;
use common::plan_of;

use common::{scene, scene_path};
use piezostep::engine::build::build_world;
use piezostep::engine::run_engine;
use piezostep::job::engine::{engine_setup, run_3d};
use piezostep::rom::GRAVITY;

#[test]
fn tripod_matches_model_a_at_three_amplitudes() {
    // Same drive, friction and mass as the ROM. Tolerances from the issue:
    // v̄ within 1 %, peak-to-peak velocity within 3 %. Measured at the
    // shipped event-located steps: v̄ +0.51, −0.001, +0.001 % and p2p
    // −0.26, −0.015, −0.018 % at 150, 200 and 250 µm (the 150 µm drive
    // sticks for 1.1 % of the cycle, which the exact ROM has at 0.3 %
    // more v̄).
    for amp in ["150e-6", "200e-6", "250e-6"] {
        let set = format!("drive.amplitude={amp}");
        let sc = scene("tripod.toml", &[&set]);
        let r = run_3d(&plan_of(&sc, &scene_path("tripod.toml")), |_| {}).unwrap();
        let e = &r.summary.relative_error;
        assert!(
            e["mean_velocity"].abs() < 0.01,
            "{amp}: v̄ off by {:+.3} %",
            e["mean_velocity"] * 100.0
        );
        assert!(
            e["p2p_velocity"].abs() < 0.03,
            "{amp}: p2p off by {:+.3} %",
            e["p2p_velocity"] * 100.0
        );
        // Static friction is on: μ_s = 0.62 ≠ μ_k.
        assert!(sc.friction.mu_s > sc.friction.mu_k);
    }
}

#[test]
fn level_tripod_shares_its_weight_equally_and_barely_sinks() {
    // The model puts the centre of mass over the tip triangle's centroid:
    // N = M_t g / 3 per leg (MODEL §1A). Sinking: contact springs at 3 kHz
    // give g/ω² = 0.028 µm; well below 1 µm (the stroke is 200 µm).
    let sc = scene("tripod.toml", &["engine.cycles=2", "drive.amplitude=1e-12"]);
    let r = run_3d(&plan_of(&sc, &scene_path("tripod.toml")), |_| {}).unwrap();
    let weight = 0.0276 * GRAVITY;
    assert_eq!(r.summary.contacts.len(), 3);
    for c in &r.summary.contacts {
        assert!(
            (c.mean_normal_force - weight / 3.0).abs() < 0.01 * weight / 3.0,
            "{}: {}",
            c.name,
            c.mean_normal_force
        );
    }
    assert!(
        r.summary.effects.sinking.abs() < 1e-6,
        "sank {} m",
        r.summary.effects.sinking
    );
}

#[test]
fn off_centre_payload_loads_the_legs_as_statics_says() {
    // A 5 g payload 10 mm toward +x and 5 mm toward +y of the centre of
    // mass: the three normal forces solve ΣN = W, Σ N x = W x_c, Σ N y = W y_c
    // (rigid body on three points). Tolerance 1 %: the device rests during
    // settling; only contact-spring rounding remains.
    let sc = scene(
        "tripod.toml",
        &[
            "engine.cycles=2",
            "drive.amplitude=1e-12",
            "engine.payload_mass=0.005",
            "engine.payload_offset=[0.010, 0.005, 0.0]",
        ],
    );
    let setup = engine_setup(&plan_of(&sc, &scene_path("tripod.toml"))).unwrap();
    let world = build_world(&setup).unwrap();
    let run = run_engine(&setup, 1, |_| {}).unwrap();
    let last = &run.frames.last().unwrap().contacts;
    // Statics from the tip positions and the loaded centre of mass.
    let tips: Vec<[f64; 3]> = last.iter().map(|s| s.point).collect();
    let com = run.records.last().unwrap().position;
    let mass = 0.0276 + 0.005;
    let w = mass * GRAVITY;
    let a = nalgebra::Matrix3::from_fn(|r, c| match r {
        0 => 1.0,
        1 => tips[c][0],
        _ => tips[c][1],
    });
    let b = nalgebra::Vector3::new(w, w * com[0], w * com[1]);
    let n = a.lu().solve(&b).unwrap();
    for (i, s) in last.iter().enumerate() {
        assert!(
            (s.normal_force - n[i]).abs() < 0.01 * w / 3.0,
            "leg {i}: {} vs statics {}",
            s.normal_force,
            n[i]
        );
    }
    // And the loads are unequal (the test would be empty otherwise).
    assert!((n[0] - n[1]).abs() > 0.05 * w);
    assert!(
        world.bodies.iter().all(|(_, b)| b.locked_axes().is_empty()),
        "no body may have locked axes"
    );
}

#[test]
fn below_the_static_angle_it_holds_above_it_slides_at_the_kinetic_rate() {
    // No drive. tan θ < μ_s: static friction holds; drift < 1 µm over 1 s
    // (the bar; measured ~1e-9 m). tan θ > μ_s: it slides downhill
    // with a = g (sin θ − μ_k cos θ), within 1 %. If friction were lost (a
    // locked axis did that in rapier 0.36.1) the slide would be g sin θ,
    // 2.4× faster.
    let hold = 0.9 * 0.62f64.atan();
    let slide = 1.15 * 0.62f64.atan();
    for (tilt, cycles) in [(hold, "100"), (slide, "10")] {
        let sc = scene(
            "tripod.toml",
            &[
                "drive.amplitude=1e-12",
                &format!("track.tilt={tilt}"),
                &format!("engine.cycles={cycles}"),
            ],
        );
        let setup = engine_setup(&plan_of(&sc, &scene_path("tripod.toml"))).unwrap();
        let run = run_engine(&setup, 100, |_| {}).unwrap();
        let first = run.records[0];
        let last = run.records[run.records.len() - 1];
        if tilt == hold {
            let drift = ((last.position[1] - first.position[1]).powi(2)
                + (last.position[0] - first.position[0]).powi(2))
            .sqrt();
            assert!(drift < 1e-6, "crept {drift} m in 1 s");
            // Sticking: after the step in which the downhill pull is switched
            // on (a one-step velocity error of g sin θ dt ≈ 5e-5 m/s), the
            // tip sliding speed stays at solver tolerance.
            let max_slide = run
                .frames
                .iter()
                .skip(10)
                .flat_map(|f| {
                    f.contacts
                        .iter()
                        .map(|c| (c.sliding[0].powi(2) + c.sliding[1].powi(2)).sqrt())
                })
                .fold(0.0, f64::max);
            // Measured 2.9e-8 m/s: 1e-7 keeps any creep below 0.1 µm/s, a
            // tenth of the drift bar, and far below v_tol = 2e-5 m/s.
            assert!(max_slide < 1e-7, "sliding {max_slide} m/s while sticking");
            // Sticking throughout but for the step the pull is switched on.
            assert!(
                run.stick_fractions().iter().all(|&f| f >= 0.9999),
                "{:?}",
                run.stick_fractions()
            );
        } else {
            let duration = last.t - first.t;
            // Downhill is −y: the +y end is raised.
            let a = (last.velocity[1] - first.velocity[1]) / duration;
            let expect = -GRAVITY * (tilt.sin() - 0.4 * tilt.cos());
            assert!(
                (a - expect).abs() < 0.01 * expect.abs(),
                "a = {a} vs {expect}"
            );
        }
    }
}

#[test]
fn engine_runs_are_bit_identical() {
    let sc = scene("tripod.toml", &["engine.cycles=3"]);
    let a = run_3d(&plan_of(&sc, &scene_path("tripod.toml")), |_| {}).unwrap();
    let b = run_3d(&plan_of(&sc, &scene_path("tripod.toml")), |_| {}).unwrap();
    assert!(a.run.records == b.run.records);
}

#[test]
fn the_reach_filter_changes_nothing() {
    // Pairs whose bounding boxes are farther apart than the prediction
    // distance skip the narrow phase (engine::hooks): Rapier would have
    // made no contact point for them, so both shipped scenes, event
    // location and all, must give bit-identical records, contacts and
    // switches with the filter on and off.
    for name in ["tripod.toml", "stage.toml"] {
        let sc = scene(name, &["engine.cycles=3"]);
        let mut setup = engine_setup(&plan_of(&sc, &scene_path(name))).unwrap();
        let on = run_engine(&setup, 1, |_| {}).unwrap();
        setup.world.solver.filter_pairs = false;
        let off = run_engine(&setup, 1, |_| {}).unwrap();
        assert!(on.records == off.records, "{name}: records differ");
        assert!(on.switches == off.switches, "{name}: switches differ");
        assert_eq!(on.steps, off.steps, "{name}");
        let contacts = |r: &piezostep::engine::EngineRun| -> Vec<_> {
            r.frames.iter().map(|f| f.contacts.clone()).collect()
        };
        assert!(contacts(&on) == contacts(&off), "{name}: contacts differ");
    }
}

#[test]
fn kinetic_friction_is_mu_k_n_opposite_to_the_sliding() {
    // While every tip slips (the 100 Hz tripod almost always does), Coulomb
    // friction is μ_k ΣN, opposite to the sliding: the body's deceleration
    // along y is μ_k g and the per-contact friction read back equals M a.
    // Rapier's own friction solve, capped in magnitude but not direction,
    // gave 0.878 μ_k here (the hook's K_t ŝ target fixes it). 0.5 %. Fixed
    // steps of 1e-5 s: each record's velocity change is then one solve of
    // the friction read back (event location would split it).
    let sc = scene(
        "tripod.toml",
        &[
            "engine.cycles=3",
            "engine.log_every=1",
            "engine.dt=1e-5",
            "engine.min_dt=0",
        ],
    );
    let setup = engine_setup(&plan_of(&sc, &scene_path("tripod.toml"))).unwrap();
    let run = run_engine(&setup, 1, |_| {}).unwrap();
    let mass = 0.0276;
    let mut checked = 0;
    let c = &run.frames;
    for w in 1000..c.len() - 2 {
        let (k, samples) = (c[w].step, &c[w].contacts);
        // Skip the steps within two of a reversal or a stick: there the
        // sliding crosses zero within the step and the friction acts for
        // part of it, and the loads are still settling after the friction
        // flipped. A reversal between frames w − 3 and w − 2 is two steps
        // back, so the signs are compared from w − 3 on, for every leg.
        let signs = |s: &[piezostep::engine::contacts::ContactSample]| -> Vec<f64> {
            s.iter().map(|x| x.sliding[1].signum()).collect()
        };
        if c[w - 2..=w + 2]
            .iter()
            .any(|f| f.contacts.iter().any(|x| x.stick))
            || c[w - 3..=w + 2]
                .iter()
                .any(|f| signs(&f.contacts) != signs(samples))
        {
            continue;
        }
        let a = (run.records[k].velocity[1] - run.records[k - 1].velocity[1]) / run.dt;
        let friction_y: f64 = samples.iter().map(|s| s.friction[1]).sum();
        let normal: f64 = samples.iter().map(|s| s.normal_force).sum();
        assert!(
            (friction_y - mass * a).abs() < 0.005 * mass * a.abs(),
            "friction {friction_y} vs M a {}",
            mass * a
        );
        assert!(
            (friction_y.abs() - 0.4 * normal).abs() < 0.005 * 0.4 * normal,
            "|F| {} vs μ_k N {}",
            friction_y.abs(),
            0.4 * normal
        );
        checked += 1;
    }
    assert!(checked > 1500, "only {checked} all-slip steps");
}

#[test]
fn a_run_too_short_to_settle_is_flagged_not_steady() {
    // At 250 µm and 140 Hz the tripod needs more than 10 cycles to reach its
    // 50 mm/s: with 10 the last cycle is ~15 % short of model A and is
    // flagged; with the shipped 20 it is steady and within 1 % (issue 3).
    let path = scene_path("tripod.toml");
    let fast = ["drive.amplitude=250e-6", "drive.frequency=140"];
    let short = run_3d(
        &plan_of(
            &scene("tripod.toml", &[fast[0], fast[1], "engine.cycles=10"]),
            &path,
        ),
        |_| {},
    )
    .unwrap()
    .summary;
    assert!(!short.steady);
    assert!(
        short.relative_error["mean_velocity"] < -0.05,
        "{:?}",
        short.relative_error
    );
    let long = run_3d(&plan_of(&scene("tripod.toml", &fast), &path), |_| {})
        .unwrap()
        .summary;
    assert!(long.steady);
    assert!(long.relative_error["mean_velocity"].abs() < 0.01);
}
