//! The 3-D two-stack stage against model B, the groove's wedge, and wear.

mod common;
use common::{drive_waveform, plan, plan_of};

use common::{scene, scene_path};
use piezostep::job::engine::run_3d;
use piezostep::job::run_rom;
use piezostep::rom::GRAVITY;

#[test]
fn stage_matches_model_b_in_single_and_dual_mode() {
    // Tolerances from issue 12: v̄ within 1 % of model B at φ = 0 and 1/2,
    // and at φ = 1/2 the oscillation below 1 % of the φ = 0 value. Model B
    // is taken at the run's geometry (`rom_stage`, next tests). Measured at
    // 20 cycles: +0.04 % (φ = 0), +0.10 % (φ = 1/2), oscillation ratio
    // 0.22 %.
    let single = run_3d(
        &plan_of(
            &scene("stage.toml", &["drive.phase=0", "engine.cycles=20"]),
            &scene_path("stage.toml"),
        ),
        |_| {},
    )
    .unwrap();
    let dual = run_3d(
        &plan_of(
            &scene("stage.toml", &["engine.cycles=20"]),
            &scene_path("stage.toml"),
        ),
        |_| {},
    )
    .unwrap();
    for (name, r) in [("φ = 0", &single), ("φ = 1/2", &dual)] {
        let e = r.summary.relative_error["mean_velocity"];
        assert!(e.abs() < 0.01, "{name}: v̄ off by {:+.3} %", e * 100.0);
    }
    let ratio = dual.summary.core.p2p_velocity / single.summary.core.p2p_velocity;
    assert!(ratio < 0.01, "dual/single oscillation {ratio}");
    // Single mode: the p2p velocity itself agrees with model B (3 %).
    assert!(single.summary.relative_error["p2p_velocity"].abs() < 0.03);
    // Dual mode: what oscillation is left is the travel's load imbalance,
    // which model B at the run's geometry has too: within 3 % (measured
    // −1.29 %). Centred (no travel) model B's is rounding, < 1e-9 of the
    // peak tip speed.
    assert!(dual.summary.relative_error["p2p_velocity"].abs() < 0.03);
    let centred = run_rom(&plan("stage.toml", &[]), |_| {}).unwrap();
    let drive = drive_waveform(&scene("stage.toml", &[]));
    assert!(centred.metrics.p2p_velocity < 1e-9 * drive.peak_velocity());
}

#[test]
fn model_b_at_the_stages_geometry_follows_its_travel_and_its_wear() {
    // The 3-D stage's loads follow statics (tests below): its weight moves
    // onto the stack it travels toward (the lever rule over L = 12 mm),
    // and the friction's pitch moment, the contacts lying h = 4.5 mm below
    // the centre of mass, moves h F / L more. Model B with fixed loads has
    // neither; model B at the run's geometry (`rom_stage`: h from the
    // contacts, the mean travel over the last cycle) has both, and must
    // reproduce the 3-D v̄ where fixed loads cannot:
    // - dual mode after 30 and 90 cycles (17 and 52 µm of travel): within
    //   the 1 % (measured +0.08 %, +0.09 %), where fixed loads are
    //   −1.3 % and −4.2 % off and worsen with the travel;
    // - actuator 1 or actuator 2 worn (+50 % friction, 30 cycles): within
    //   3 % (measured +0.10 %, +0.54 %; the latter v̄ is a small difference,
    //   −0.08 mm/s against ~3 mm/s tip speeds), where fixed loads give
    //   +0.296 mm/s for both: the rear stack's wear speeds the stage, the
    //   front one's reverses it.
    let cases: [(&[&str], f64); 4] = [
        (&["engine.cycles=30"], 0.01),
        (&["engine.cycles=90"], 0.01),
        (&["engine.friction_scale=[1.5, 1.0]"], 0.03),
        (&["engine.friction_scale=[1.0, 1.5]"], 0.03),
    ];
    for (sets, tol) in cases {
        let mut all = vec!["engine.poincare=false"];
        all.extend_from_slice(sets);
        let p = plan("stage.toml", &all);
        let r = run_3d(&p, |_| {}).unwrap();
        let g = r
            .summary
            .rom_stage
            .expect("a kinematic stage run has a geometry");
        assert!(
            (g.com_height - 4.53e-3).abs() < 0.02e-3,
            "{sets:?}: h = {} m",
            g.com_height
        );
        let v3 = r.summary.core.mean_velocity;
        let at_geometry = r.summary.rom.as_ref().unwrap().mean_velocity;
        let fixed = run_rom(&p, |_| {}).unwrap().metrics.mean_velocity;
        assert!(
            (v3 - at_geometry).abs() < tol * at_geometry.abs(),
            "{sets:?}: 3-D v̄ {v3:e} vs model B at the geometry {at_geometry:e} (travel {:e} m)",
            g.travel
        );
        // Fixed loads miss by more than the geometry's tolerance.
        assert!(
            (v3 - fixed).abs() > tol * fixed.abs(),
            "{sets:?}: fixed loads {fixed:e} already agree with {v3:e}"
        );
    }
}

#[test]
fn groove_contact_angle_sets_the_wedge_factor() {
    // Four contacts, normal N = M g / (4 sin γ_c) each (MODEL §1B): the
    // friction available per actuator is 2 μ N = μ M g / (2 sin γ_c). This
    // holds while the spheres slide along the groove (dual mode: both
    // actuators slip all the time); at rest, static friction across the
    // flanks carries part of the weight and the split is indeterminate.
    // Mean over the last cycle, 1 %.
    for gamma in [0.5, 0.908, 1.4] {
        let sc = scene(
            "stage.toml",
            &["engine.cycles=4", &format!("stage.contact_angle={gamma}")],
        );
        let r = run_3d(&plan_of(&sc, &scene_path("stage.toml")), |_| {}).unwrap();
        let expect = 0.006 * GRAVITY / (4.0 * f64::sin(gamma));
        let spheres: Vec<f64> = r
            .summary
            .contacts
            .iter()
            .map(|c| c.mean_normal_force)
            .collect();
        assert_eq!(spheres.len(), 4, "{:?}", r.summary.contacts);
        for n in spheres {
            assert!(
                (n - expect).abs() < 0.01 * expect,
                "γ = {gamma}: N = {n} vs {expect}"
            );
        }
    }
}

#[test]
fn worn_actuator_pulls_the_stage_toward_its_tip_velocity() {
    // Wear raises the friction of actuator 2's spheres by 50 % (MODEL §1B:
    // worn spheres on one actuator pull the stage velocity toward that
    // actuator's tip velocity). In dual mode the stage's velocity
    // oscillation then follows ẏ₂ (positive covariance over the last cycle).
    // (v̄ is compared with model B at the run's geometry above: the pitch
    // load transfer biases it by which actuator is worn.)
    let sets = ["engine.cycles=20", "engine.friction_scale=[1.0, 1.5]"];
    let sc = scene("stage.toml", &sets);
    let r = run_3d(&plan_of(&sc, &scene_path("stage.toml")), |_| {}).unwrap();
    let drive = drive_waveform(&sc);
    let (tip1, tip2) = (drive, drive.with_phase(sc.drive.phase));
    let per = (1.0 / sc.drive.frequency / r.run.dt).round() as usize;
    let recs = &r.run.records[r.run.records.len() - per..];
    let mean_v = recs.iter().map(|s| s.velocity[1]).sum::<f64>() / recs.len() as f64;
    // Covariance of the stage's velocity oscillation with each tip velocity.
    let cov = |tip: &piezostep::waveform::Waveform| {
        recs.iter()
            .map(|s| (s.velocity[1] - mean_v) * tip.velocity(s.t))
            .sum::<f64>()
            / recs.len() as f64
    };
    let (c1, c2) = (cov(&tip1), cov(&tip2));
    // In phase with the worn actuator's tip, in antiphase with the other
    // (without wear both vanish: the dual-mode velocity is constant).
    assert!(
        c2 > 0.0 && c1 < 0.0,
        "cov with tip 2 {c2:e} vs tip 1 {c1:e}"
    );
    // And the wear brings the oscillation back (dual mode is no longer balanced).
    assert!(r.summary.core.p2p_velocity > 10.0 * 1e-5);
}

#[test]
fn pitch_load_transfer_follows_the_moment_balance() {
    // Friction acts at the contacts, a height h below the stage's centre of
    // mass, so accelerating the stage along +y loads the rear actuator
    // (stack 1, y = −L/2) and unloads the front one: with no pitch
    // acceleration, (N₁ − N₂) L/2 = M a h for the vertical loads. A 1-D model
    // has no such term; it is why wear on the rear or the front actuator
    // biases v̄ differently in 3-D. Single mode (large accelerations);
    // least-squares slope of N₁ − N₂ against a, within 10 % (the pitch
    // mode of the contact springs adds a small dynamic part).
    let sc = scene(
        "stage.toml",
        &["drive.phase=0", "engine.cycles=6", "engine.log_every=1"],
    );
    let r = run_3d(&plan_of(&sc, &scene_path("stage.toml")), |_| {}).unwrap();
    let run = &r.run;
    let gamma = sc.stage.contact_angle;
    let start = run.frames.len() / 3;
    let (mut sxx, mut sxy, mut sx, mut sy, mut n) = (0.0, 0.0, 0.0, 0.0, 0.0);
    let mut h_sum = 0.0;
    for f in &run.frames[start..] {
        let (k, samples) = (f.step, &f.contacts);
        let a = (run.records[k].velocity[1] - run.records[k - 1].velocity[1]) / run.dt;
        let vertical = |act: usize| -> f64 {
            samples
                .iter()
                .zip(&run.contact_actuators)
                .zip(&run.contact_touched)
                .filter(|((_, a), t)| **a == act && **t)
                .map(|((s, _), _)| s.normal_force * gamma.sin())
                .sum()
        };
        let d = vertical(0) - vertical(1);
        sxx += a * a;
        sxy += a * d;
        sx += a;
        sy += d;
        n += 1.0;
        let contact_z = samples
            .iter()
            .zip(&run.contact_touched)
            .filter(|(_, t)| **t)
            .map(|(s, _)| s.point[2])
            .sum::<f64>()
            / 4.0;
        h_sum += run.records[k].position[2] - contact_z;
    }
    let slope = (n * sxy - sx * sy) / (n * sxx - sx * sx);
    let h = h_sum / n;
    let half_l = 6e-3;
    let expect = 0.006 * h / half_l;
    assert!(
        (slope - expect).abs() < 0.1 * expect,
        "dN/da = {slope:e} vs M h/(L/2) = {expect:e} (h = {h:e} m)"
    );
}

#[test]
fn worn_down_spheres_tip_the_stage_by_the_groove_geometry() {
    // Actuator 2's spheres worn to 90 % of their radius r: each flank must
    // again be r' away from its sphere centre, so the stage end above
    // actuator 2 drops by δ / sin γ_c (δ = 0.1 r) and the stage rotates
    // about x by −atan(δ / (L sin γ_c)), L = 12 mm between the actuators.
    // Driven in dual mode, so that the spheres slide along y and no static
    // friction across the flanks can jam the stage part-way (at rest it
    // stops at 80 % of the drop: the wedge is then indeterminate). Mean over
    // the last cycle, 5 %.
    let sc = scene(
        "stage.toml",
        &["engine.cycles=4", "engine.radius_scale=[1.0, 0.9]"],
    );
    let r = run_3d(&plan_of(&sc, &scene_path("stage.toml")), |_| {}).unwrap();
    let gamma = sc.stage.contact_angle;
    let expect = -(0.1e-3 / (12e-3 * gamma.sin())).atan();
    let about_x = r.summary.effects.roll;
    assert!(
        (about_x - expect).abs() < 0.05 * expect.abs(),
        "rotation about x {about_x} vs {expect}"
    );
    assert_eq!(r.summary.contacts.len(), 4, "all four spheres still touch");
}

#[test]
fn preload_springs_set_each_actuators_normal_load() {
    // stage.preload = [P₁, P₂] is the vertical load on each actuator (model
    // B); in 3-D the stage's weight supplies half its weight each and a
    // spring the rest. Each sphere then carries P_i / (2 sin γ_c). Driven
    // (dual mode), mean over the last cycle, 1 %.
    let sc = scene(
        "stage.toml",
        &["engine.cycles=4", "stage.preload=[0.05, 0.03]"],
    );
    let r = run_3d(&plan_of(&sc, &scene_path("stage.toml")), |_| {}).unwrap();
    let s = sc.stage.contact_angle.sin();
    for c in &r.summary.contacts {
        let p = if c.actuator == "stack_1_extension" {
            0.05
        } else {
            0.03
        };
        let expect = p / (2.0 * s);
        assert!(
            (c.mean_normal_force - expect).abs() < 0.01 * expect,
            "{}: {} vs {expect}",
            c.name,
            c.mean_normal_force
        );
    }
}

/// A dual-mode run (both actuators slide all the time, so the loads are
/// determinate): each sphere's mean normal force over the last cycle in
/// the model's order (1L, 1R, 2L, 2R), N, and the stage's final record.
fn sphere_loads(sets: &[&str]) -> (Vec<f64>, piezostep::engine::StepRecord) {
    let mut all = vec!["engine.cycles=4"];
    all.extend_from_slice(sets);
    let sc = scene("stage.toml", &all);
    let r = run_3d(&plan_of(&sc, &scene_path("stage.toml")), |_| {}).unwrap();
    let c = &r.summary.contacts;
    assert_eq!(c.len(), 4, "{c:?}");
    let loads = [
        "tip_1_sphere_left",
        "tip_1_sphere_right",
        "tip_2_sphere_left",
        "tip_2_sphere_right",
    ]
    .iter()
    .map(|n| c.iter().find(|c| c.name == *n).unwrap().mean_normal_force)
    .collect();
    (loads, *r.run.records.last().unwrap())
}

#[test]
fn centre_of_mass_offset_shares_the_weight_by_the_lever_rule() {
    // The centre of mass 2 mm toward stack 2 over the 12 mm spacing: a
    // rigid stage on two supports puts 1/2 + 2/12 of its weight on stack 2
    // (statics), which is what model B's lever_loads gives; the 3-D stage
    // finds it from its own contacts. 1.5 % of the weight allowed: the
    // groove test's 1 % for the contact springs plus the pitch moment of
    // the (dual-mode, nearly constant) friction at the contacts.
    let gamma = 0.908f64;
    let (n, _) = sphere_loads(&["imperfections.com_offset=[0.0, 0.002]"]);
    let weight = 0.006 * GRAVITY;
    let expect = piezostep::rom::stage::lever_loads(None, weight, 0.002, 0.012);
    assert!((expect[1] / weight - (0.5 + 2.0 / 12.0)).abs() < 1e-12);
    for i in 0..2 {
        // Each stack's two flank normals carry its vertical load / sin γ_c.
        let vertical = (n[2 * i] + n[2 * i + 1]) * gamma.sin();
        assert!(
            (vertical - expect[i]).abs() < 0.015 * weight,
            "stack {}: {vertical} N vs lever rule {} N",
            i + 1,
            expect[i]
        );
    }
}

#[test]
fn sphere_height_errors_move_the_stage_not_its_stack_loads() {
    // Four sphere contacts on the groove's two flanks constrain four of
    // the stage's six degrees of freedom independently (a kinematic
    // coupling, not four vertical supports): height errors are taken up by
    // a rigid motion of the stage. One sphere 20 µm taller: each stack
    // still carries half the load (1 %, the groove test's allowance), so
    // model B's friction capacity is unchanged; only the split between a
    // stack's two flanks moves (the stage rolls, its centre of mass shifts
    // over the groove: measured ±0.65 %). Both of stack 1's spheres 20 µm
    // taller: the stage pitches by −δ/s about x (the −y end up) and its
    // centre rises δ/2, 5 %.
    let (_, base_end) = sphere_loads(&[]);
    let (one, _) = sphere_loads(&["imperfections.sphere_height=[2e-5, 0.0, 0.0, 0.0]"]);
    let total: f64 = one.iter().sum();
    for i in 0..2 {
        let share = (one[2 * i] + one[2 * i + 1]) / total;
        assert!((share - 0.5).abs() < 0.01, "stack {}: share {share}", i + 1);
    }
    let (delta, s) = (2e-5, 0.012);
    let (_, end) = sphere_loads(&["imperfections.sphere_height=[2e-5, 2e-5, 0.0, 0.0]"]);
    let pitch = end.attitude[2] - base_end.attitude[2];
    assert!(
        (pitch + delta / s).abs() < 0.05 * delta / s,
        "rotation about x {pitch} rad vs {}",
        -delta / s
    );
    let rise = end.position[2] - base_end.position[2];
    assert!(
        (rise - delta / 2.0).abs() < 0.05 * delta / 2.0,
        "rise {rise} m vs {}",
        delta / 2.0
    );
}
#[test]
fn sphere_height_list_must_name_every_tip_sphere() {
    let sc = scene("stage.toml", &["imperfections.sphere_height=[1e-5, 0.0]"]);
    let Err(err) = run_3d(&plan_of(&sc, &scene_path("stage.toml")), |_| {}) else {
        panic!("a 2-entry sphere_height on a 4-sphere stage was accepted")
    };
    let err = err.to_string();
    assert!(
        err.contains("imperfections.sphere_height") && err.contains("4 tip spheres"),
        "{err}"
    );
}

#[test]
fn the_weight_follows_the_stage_over_its_stacks() {
    // The stacks stay where they are while the stage's centre of mass
    // travels along y, so statics moves the weight onto the stack it moves
    // toward: the vertical load split (N₂ − N₁)/(N₁ + N₂) changes by 2Δy/L
    // (L = 12 mm between the stacks). In dual mode a load split leaves a
    // net friction force alternating each half period, which the pitch
    // transfer (2 h/L ≈ 0.75 per unit of force at h = 4.5 mm, times μ_k)
    // feeds back on: the split may grow by up to ~μ_k · 2h/L more. Cycles
    // 10 and 29 of the shipped dual-mode run (measured: 0.195 % over
    // 11.3 µm, statics 0.188 %: ratio 1.04): within [0.9, 1.4]. This drift is
    // what takes the dual-mode v̄ away from model B as the stage travels
    // (docs/engine.md, "the stage's travel").
    let sc = scene("stage.toml", &["engine.poincare=false"]);
    let r = run_3d(&plan_of(&sc, &scene_path("stage.toml")), |_| {}).unwrap();
    let run = &r.run;
    let period = 1.0 / sc.drive.frequency;
    let steps = (period / run.dt).round() as usize;
    // Mean vertical load of each stack, contact y of each, and the stage's
    // y over frames in cycle `c`.
    let cycle = |c: usize| -> ([f64; 2], [f64; 2], f64) {
        let frames: Vec<_> = run
            .frames
            .iter()
            .filter(|f| f.step > c * steps && f.step <= (c + 1) * steps)
            .collect();
        let (mut load, mut y_contact, mut count) = ([0.0; 2], [0.0; 2], [0.0; 2]);
        for f in &frames {
            for ((s, &a), &t) in f
                .contacts
                .iter()
                .zip(&run.contact_actuators)
                .zip(&run.contact_touched)
            {
                if t {
                    load[a] += s.normal_force * sc.stage.contact_angle.sin();
                    y_contact[a] += s.point[1];
                    count[a] += 1.0;
                }
            }
        }
        let y = frames
            .iter()
            .map(|f| run.records[f.step].position[1])
            .sum::<f64>()
            / frames.len() as f64;
        (load, [y_contact[0] / count[0], y_contact[1] / count[1]], y)
    };
    let split = |l: [f64; 2]| (l[1] - l[0]) / (l[0] + l[1]);
    let ((l10, yc, y10), (l29, _, y29)) = (cycle(10), cycle(29));
    let spacing = yc[1] - yc[0];
    let statics = 2.0 * (y29 - y10) / spacing;
    let measured = split(l29) - split(l10);
    assert!(
        spacing > 0.0 && statics > 0.0,
        "stack 2 lies ahead: {yc:?}, travel {}",
        y29 - y10
    );
    let ratio = measured / statics;
    assert!(
        (0.9..=1.4).contains(&ratio),
        "load split moved {measured:e}, statics {statics:e} (ratio {ratio})"
    );
}

#[test]
fn a_geometry_beyond_model_b_is_compared_with_fixed_loads_and_said() {
    // The centre of mass 5.5 mm toward stack 2 (of 6): stack 1 keeps 4 %
    // of the weight, and the largest static friction's pitch moment
    // (h/L · μ_s W / sin γ_c = 14 % of it) would unload it, which model B
    // cannot follow. The run is compared with fixed loads and says why; at
    // 1 mm the geometry is used.
    for (offset, used) in [(5.5e-3, false), (1e-3, true)] {
        let com = format!("imperfections.com_offset=[0.0, {offset}]");
        let p = plan(
            "stage.toml",
            &[&com, "engine.cycles=4", "engine.poincare=false"],
        );
        let s = run_3d(&p, |_| {}).unwrap().summary;
        assert_eq!(s.rom_stage.is_some(), used, "{offset}: {:?}", s.rom_stage);
        let note = s.rom_note.unwrap_or_default();
        assert_eq!(note.contains("unloads a stack"), !used, "{offset}: {note}");
    }
}
