//! Event-located step control of the 3-D engine (`engine.min_dt`): base
//! steps ten (tripod) and twenty (stage) times longer than the fixed-step
//! settings, every stick/slip switch and reversal located by rollback and
//! a predicted instant, the friction over a step, the drive's
//! turning points stepped onto, the velocity's extremes read at the
//! pieces' ends.

mod common;
use common::plan_of;

use common::{close, scene, scene_path, steady};
use piezostep::job::engine::{run_3d, EngineReport};
use piezostep::rom::GRAVITY;

// The shipped settings, spelled out (the engine's maps are not needed here).
const TRIPOD_EVENTS: [&str; 3] = [
    "engine.dt=1e-4",
    "engine.min_dt=1e-6",
    "engine.poincare=false",
];
const STAGE_EVENTS: [&str; 3] = [
    "engine.dt=2e-5",
    "engine.min_dt=1e-7",
    "engine.poincare=false",
];

fn run(name: &str, sets: &[&str]) -> EngineReport {
    run_3d(&plan_of(&scene(name, sets), &scene_path(name)), |_| {}).expect("engine runs")
}

/// `a` within `rel` of the reference `b`, else a failure naming `what`.
fn assert_close(what: &str, a: f64, b: f64, rel: f64) {
    assert!(close(a, b, rel), "{what} {a} against {b} (allowed {rel:e})");
}

/// Times within the cycle (s, in [0, T)) at which the ROM's steady cycle
/// changes a contact's state.
fn rom_switch_phases(name: &str) -> Vec<f64> {
    let (_, s, _) = steady(name, &[]);
    s.trajectory
        .segments
        .windows(2)
        .filter(|w| w[1].t0 >= s.cycle_start && w[1].t0 < s.cycle_start + s.period)
        .filter(|w| w[0].states != w[1].states)
        .map(|w| (w[1].t0 - s.cycle_start).rem_euclid(s.period))
        .collect()
}

/// Times within the cycle of the engine's switches in its last cycle.
fn engine_switch_phases(r: &EngineReport, period: f64) -> Vec<f64> {
    let last = r.setup.world.duration - period;
    r.run
        .switches
        .iter()
        .filter(|s| s.t >= last - 1e-12)
        .map(|s| (s.t - last).rem_euclid(period))
        .collect()
}

/// Each ROM switch has an engine switch within `tol` (on the circle of
/// one period); returns the worst distance.
fn worst_switch_distance(rom: &[f64], engine: &[f64], period: f64) -> f64 {
    assert!(
        !rom.is_empty() && !engine.is_empty(),
        "no switches to compare"
    );
    rom.iter()
        .map(|&r| {
            engine
                .iter()
                .map(|&e| {
                    let d = (e - r).rem_euclid(period);
                    d.min(period - d)
                })
                .fold(f64::INFINITY, f64::min)
        })
        .fold(0.0, f64::max)
}

#[test]
fn tripod_at_a_hundred_steps_per_period_matches_the_rom() {
    // Issue target: v̄ within 0.3 % of the ROM at a base step of 1e-4 s (the
    // fixed-step setting needs 1e-5 s for 0.14 %). The p2p velocity counts
    // the velocity at the end of every piece a base step was cut into, so
    // its extremes (at switches) are read where they were located: each
    // within 1.5 min_dt, where the body accelerates at most μ_k g, so the
    // bound is 2 × 1.5 μ_k g min_dt over the p2p (6e-4; measured 1.5e-4,
    // where the base grid alone under-read it by 0.54 %).
    let r = run("tripod.toml", &TRIPOD_EVENTS);
    let rom = r.summary.rom.as_ref().expect("ROM steady state");
    let err = |k: &str| r.summary.relative_error[k];
    assert!(
        err("mean_velocity").abs() <= 3e-3,
        "v̄ off by {:e}",
        err("mean_velocity")
    );
    let sc = scene("tripod.toml", &TRIPOD_EVENTS);
    let located = 2.0 * 1.5 * sc.friction.mu_k * GRAVITY * 1e-6 / rom.p2p_velocity;
    assert!(
        err("p2p_velocity").abs() <= located,
        "p2p off by {:e} > {located:e}",
        err("p2p_velocity")
    );
    // Switches were located: steps were rejected and refined, none slipped
    // past the snapshot guard, and the whole run took far fewer steps than
    // the fixed 1e-5 s grid (20 000).
    let n = r.summary.step_counts;
    assert!(n.rejected > 0 && n.refined > 0 && n.unlocated == 0, "{n:?}");
    assert!(n.taken + n.rejected < 20_000 / 5, "{n:?}");
}

#[test]
fn located_switches_fall_where_the_rom_switches() {
    // A fixed step can put a switch anywhere in its step; located switches
    // must lie within a tenth of the base step of the exact (event-driven)
    // ROM's, on the tripod (dt 1e-4 s: within 1e-5 s; measured 4.5e-7 s)
    // and on the stage (dt 2e-5 s: within 2e-6 s; measured 5.1e-7 s
    // against the centred model B, whose v̄ the stage's travel moves by
    // 1.3 %).
    for (name, sets, period) in [
        ("tripod.toml", TRIPOD_EVENTS, 0.01),
        ("stage.toml", STAGE_EVENTS, 0.002),
    ] {
        let r = run(name, &sets);
        let dt = r.setup.world.solver.dt;
        let worst = worst_switch_distance(
            &rom_switch_phases(name),
            &engine_switch_phases(&r, period),
            period,
        );
        assert!(
            worst <= 0.1 * dt,
            "{name}: a switch is {worst:e} s from the ROM's"
        );
    }
}

#[test]
fn stage_at_its_base_step_reproduces_the_fine_fixed_step() {
    // Fixed steps of 1e-6 s (the stage's setting before event location);
    // event-located steps of 2e-5 s must give its v̄ and its dual-mode p2p
    // velocity within the 0.3 % (measured −0.023 % and −0.004 %).
    // The p2p is a cancellation residual (3 % of v̄) set at the crossings;
    // with the step's mean friction there (docs/engine.md, "Crossings") the
    // fixed step's own p2p converged (8.549, 8.546 and 8.548 µm/s at 1e-6,
    // 5e-7 and 2e-6 s, measured; before it was 8.57 and 8.92 at the first
    // two, and this test held event location to 1 % of it).
    let fixed = run(
        "stage.toml",
        &["engine.dt=1e-6", "engine.min_dt=0", "engine.poincare=false"],
    );
    let located = run("stage.toml", &STAGE_EVENTS);
    let (f, l) = (&fixed.summary.core, &located.summary.core);
    assert_close("v̄", l.mean_velocity, f.mean_velocity, 3e-3);
    assert_close("p2p", l.p2p_velocity, f.p2p_velocity, 3e-3);
    // Stick fraction: the stage's crossings slide through (model B: it
    // never sticks); fixed steps still count a step of stick at some of
    // them. Held to the 0.3 % as a share of the cycle (a relative
    // 0.3 % of a 0.05 % fraction would be 3 ns per cycle, below any step);
    // measured 0 against 0.05 %.
    assert!(
        (l.stick_fraction - f.stick_fraction).abs() <= 3e-3,
        "stick fraction {} located vs {} fixed",
        l.stick_fraction,
        f.stick_fraction
    );
    let n = located.summary.step_counts;
    assert!(n.rejected > 0 && n.refined > 0 && n.unlocated == 0, "{n:?}");
}

#[test]
fn stage_p2p_converges_with_the_floor() {
    // The dual-mode p2p velocity is set at the crossings: both stacks' tips
    // pass the stage's velocity within ~0.1 µs, and between the two
    // reversals all four contacts push the stage one way (≈ 2.5 m/s²). Were
    // the friction held one way through the floor step that holds a
    // crossing, the p2p would move by up to 2 × 2.5 m/s² × min_dt with where
    // the crossing falls in it (1.2e-6 m/s, 15 % of it, at 5e-7 s); the
    // hook takes the step's mean friction instead (the sliding's mean
    // direction over the step, `ContactTracker::slip_friction`), which
    // removes that first-order term. Across floors 5e-8 … 5e-7 s and base
    // steps 1e-5 and 2e-5 s the p2p must then agree to the 0.3 %
    // and v̄ to 0.1 % (measured spread 0.07 % and 0.036 %). Before, a
    // crossing was a stick that broke away at once: at 1e-5 s the floors
    // 2e-7, 3e-7 and 1e-7 s gave 8.59, 9.40 and 8.64 µm/s (9 %).
    let settings = [
        ["engine.dt=1e-5", "engine.min_dt=3e-7"],
        ["engine.dt=1e-5", "engine.min_dt=2e-7"],
        ["engine.dt=1e-5", "engine.min_dt=5e-8"],
        ["engine.dt=2e-5", "engine.min_dt=1e-7"],
        ["engine.dt=2e-5", "engine.min_dt=5e-7"],
    ];
    let results: Vec<_> = settings
        .iter()
        .map(|s| {
            run("stage.toml", &[s[0], s[1], "engine.poincare=false"])
                .summary
                .core
        })
        .collect();
    let spread = |f: &dyn Fn(&piezostep::record::CoreSummary) -> f64| {
        let v: Vec<f64> = results.iter().map(f).collect();
        let (lo, hi) = v
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| {
                (a.min(x), b.max(x))
            });
        (hi - lo) / lo
    };
    let p2p = spread(&|c| c.p2p_velocity);
    let mean = spread(&|c| c.mean_velocity);
    assert!(p2p <= 3e-3, "p2p spread {p2p:e} over floors and base steps");
    assert!(mean <= 1e-3, "v̄ spread {mean:e} over floors and base steps");
}

#[test]
fn a_switch_that_vanishes_on_retaking_ends_its_location() {
    // A rejected step is retaken in pieces toward the predicted switch; the
    // retaken motion may not switch at all (it differs from the rejected
    // one). Once past the rejected step's end without a switch there is
    // nothing left to locate: the rest of the base step is taken whole.
    // Each rejection then costs at most three accepted pieces shorter than
    // the base step (the approach, the floor piece that switches, the rest
    // of the base step), so refined ≤ 3 × rejected. Before the fix, the
    // stage at dt 2e-5 s, min_dt 5e-8 s crept to every base step's end in
    // floor steps: 11 663 refined for 769 rejected (15×); measured now 1.5×.
    let n = run(
        "stage.toml",
        &[
            "engine.dt=2e-5",
            "engine.min_dt=5e-8",
            "engine.poincare=false",
        ],
    )
    .summary
    .step_counts;
    assert!(n.rejected > 0 && n.refined <= 3 * n.rejected, "{n:?}");
}

#[test]
fn a_rolled_stage_follows_its_turning_friction_at_the_base_step() {
    // Rolled 2° and tilted 2°, the stage drifts sideways while the tips
    // reverse along y: the contacts slide in two dimensions and never
    // stick, and each contact's sliding direction turns through ~π at every
    // crossing. The hook holds a slipping contact's friction direction
    // through a step, so steps that turn it by more than TURN_MAX (0.3 rad)
    // are retaken shorter, and the friction is held against the sliding's
    // mean direction over the step. At the shipped 2e-5 s base step, v̄
    // must then be within the 0.3 % of fixed 1e-6 s steps
    // (measured 0.0006 %; with the turn control alone 0.52 %; at 1e-5 s
    // before the mean direction 0.08 %, and 0.53 % without either).
    let tilted = ["track.roll=0.0349", "track.tilt=0.0349", "engine.cycles=20"];
    let with = |extra: &[&'static str]| [&tilted[..], extra].concat();
    let located = run("stage.toml", &with(&STAGE_EVENTS));
    let fixed = run(
        "stage.toml",
        &with(&["engine.dt=1e-6", "engine.min_dt=0", "engine.poincare=false"]),
    );
    let (l, f) = (&located.summary.core, &fixed.summary.core);
    assert_close("v̄", l.mean_velocity, f.mean_velocity, 3e-3);
    let n = located.summary.step_counts;
    assert!(n.rejected > 0 && n.refined > 0, "{n:?}");
}

#[test]
fn stage_single_mode_matches_the_exact_rom_at_the_base_step() {
    // In single mode (φ = 0) one stack's contact grazes. Located, at twenty
    // times the fixed step, the switch falls within 1.5 min_dt of where it
    // happens: v̄ within 0.3 % of the event-driven ROM (measured 0.044 %).
    // (Fixed 1e-6 s steps caught it a step late, v̄ 0.82 % under the ROM,
    // until the step's mean friction took the crossing inside the step:
    // −0.003 % now.)
    let mut sets = STAGE_EVENTS.to_vec();
    sets.push("drive.phase=0");
    let r = run("stage.toml", &sets);
    let err = r.summary.relative_error["mean_velocity"];
    assert!(err.abs() <= 3e-3, "v̄ off the ROM by {err:e}");
}

#[test]
fn a_floor_step_after_a_long_one_keeps_its_loads() {
    // Rapier warm-starts each contact with the previous step's impulse
    // whatever that step's length; event location goes from a 2e-5 s step
    // to a 1e-7 s floor in one go, so without rescaling the floor step
    // started from up to 200 × the impulse its substeps need. In single
    // mode at a steep contact angle (γ_c = 1.1 rad) that kicked the stage
    // sideways at crossings (loads jumping threefold within a floor step)
    // and put v̄ 2.4 % under model B at the run's geometry (the old
    // handling of crossings: +0.65 %). With the first substep of a
    // shrinking step warm-started at the ratio of the substep lengths, v̄
    // must be within the 0.3 % of the ROM (measured 0.0002 %, as at
    // a 1e-5 s base step).
    let mut sets = STAGE_EVENTS.to_vec();
    sets.extend([
        "drive.phase=0",
        "stage.contact_angle=1.1",
        "engine.cycles=20",
    ]);
    let r = run("stage.toml", &sets);
    let err = r.summary.relative_error["mean_velocity"];
    assert!(err.abs() <= 3e-3, "v̄ off the ROM by {err:e}");
}

#[test]
fn rollback_is_deterministic() {
    // Restored snapshots must leave no trace: two runs are bit-identical.
    let sets = [
        "engine.dt=1e-4",
        "engine.min_dt=1e-6",
        "engine.cycles=4",
        "engine.poincare=false",
    ];
    let a = run("tripod.toml", &sets);
    let b = run("tripod.toml", &sets);
    assert_eq!(a.run.records, b.run.records);
    assert_eq!(a.run.switches, b.run.switches);
    assert_eq!(a.summary.step_counts, b.summary.step_counts);
}

#[test]
fn min_dt_is_validated() {
    for (value, dt) in [
        ("-1e-6", "1e-4"),
        ("1e-4", "1e-4"),
        ("1e-9", "1e-4"),
        ("nan", "1e-4"),
    ] {
        let path = scene_path("tripod.toml");
        let sets = vec![format!("engine.dt={dt}"), format!("engine.min_dt={value}")];
        let e = piezostep::scene::load_scene(&path, &sets).expect_err(value);
        let msg = e.to_string();
        assert!(
            msg.contains("engine.min_dt") && msg.contains("tripod.toml"),
            "{msg}"
        );
    }
    // Without event location (0 turns it off) the base step stays at most T/200.
    let sets = vec!["engine.dt=1e-4".to_string(), "engine.min_dt=0".into()];
    let e = piezostep::scene::load_scene(&scene_path("tripod.toml"), &sets).unwrap_err();
    assert!(e.to_string().contains("engine.dt"), "{e}");
}

#[test]
fn stick_fraction_is_time_weighted_and_converges_with_the_floor() {
    // The tripod at 100 µm sticks once per cycle (ROM: 6.05 % of it). With
    // event location the stick fraction counts each sub-step's time, so a
    // contact sticking for part of a base step counts for that part: the
    // two ends of the stick interval are each located to 1.5 min_dt, and
    // halving the floor twice moves the fraction by at most
    // 2 × 1.5 × 1e-6 s / T = 3e-4 (measured 7e-5). A fixed step counts a
    // whole step per state at its end: at 1e-5 s it reads 7.8 %, further
    // from the ROM than the time-weighted 6.3 %.
    let amp = "drive.amplitude=100e-6";
    let located = |floor: &str| {
        let sets = [amp, "engine.dt=1e-4", floor, "engine.poincare=false"];
        run("tripod.toml", &sets).summary
    };
    let (coarse, fine) = (
        located("engine.min_dt=1e-6"),
        located("engine.min_dt=2.5e-7"),
    );
    let (a, b) = (coarse.core.stick_fraction, fine.core.stick_fraction);
    assert!(
        a > 0.0 && (a - b).abs() <= 2.0 * 1.5 * 1e-6 / 0.01,
        "{a} vs {b}"
    );
    let fixed = run(
        "tripod.toml",
        &[
            amp,
            "engine.dt=1e-5",
            "engine.min_dt=0",
            "engine.poincare=false",
        ],
    )
    .summary;
    let rom = coarse.rom.as_ref().unwrap().stick_fraction;
    assert!(
        (a - rom).abs() < (fixed.core.stick_fraction - rom).abs(),
        "located {a}, fixed {}, ROM {rom}",
        fixed.core.stick_fraction
    );
}
