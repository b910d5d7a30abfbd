//! Position scanning: reversals at ±y_trans exactly, overscan and settling
//! within the bounds the reduced-order model's contraction sets.

mod common;
use common::plan_of;
use piezostep::plan::Plan;

use common::{scene, scene_path};
use piezostep::job::{run_rom, run_scan};

#[test]
fn scan_reverses_at_the_turning_points_and_settles_within_the_contraction_bound() {
    let sc = scene("studies/scanning.toml", &[]);
    let scan = run_scan(
        &plan_of(&sc, &scene_path("studies/scanning.toml")),
        &Plan::reversed(&sc, &scene_path("studies/scanning.toml")).unwrap(),
    )
    .unwrap();
    let y_trans = sc.scan.as_ref().unwrap().y_trans;
    assert_eq!(scan.legs.len(), 5);
    let rom = run_rom(&plan_of(&sc, &scene_path("studies/scanning.toml")), |_| {}).unwrap();
    let kappa_est = rom.settling_estimate.unwrap();
    let period = 1.0 / sc.drive.frequency;
    let v_max = scan.samples.iter().map(|s| s[2].abs()).fold(0.0, f64::max);
    for (i, leg) in scan.legs.iter().enumerate() {
        assert_eq!(leg.direction, if i % 2 == 0 { 1.0 } else { -1.0 });
        if i == 0 {
            assert_eq!(leg.start_position, 0.0);
            continue;
        }
        // Reversal where the position reaches the turning point (bisection
        // in time to 1e-15 s: ~1e-16 m at these speeds; 1e-12 m asserted).
        assert!(
            (leg.start_position + leg.direction * y_trans).abs() < 1e-12,
            "{leg:?}"
        );
        // The body arrives moving: it overshoots, but by no more than its
        // top speed over the cycles it takes to settle (plus one).
        let settle = leg.settle_cycles.expect("the reversed motion settles");
        assert!(leg.overscan > 0.0, "{leg:?}");
        assert!(
            leg.overscan <= v_max * (settle + 1) as f64 * period,
            "{leg:?}"
        );
        // The distance to the reversed steady cycle shrinks by at least γ*
        // per cycle: κ after a reversal is at most κ_est (MODEL §5).
        assert!(
            settle <= kappa_est,
            "settled after {settle} cycles, κ_est = {kappa_est}"
        );
        assert!((leg.overscan_fraction - leg.overscan / (2.0 * y_trans)).abs() < 1e-15);
    }
    // Between reversals the position stays inside the scan range plus the
    // overscans.
    let worst = scan.legs.iter().map(|l| l.overscan).fold(0.0, f64::max);
    assert!(scan
        .samples
        .iter()
        .all(|s| s[1].abs() <= y_trans + worst + 1e-12));
}

#[test]
fn scan_without_a_scan_section_is_an_input_error() {
    let o = common::piezostep(&[
        "scan",
        scene_path("tripod.toml").to_str().unwrap(),
        "--quiet",
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("scan.y_trans"));
}

#[test]
fn voltage_driven_legs_carry_their_state_through_cycles_and_reversals() {
    // The scan simulates cycle by cycle, each cycle starting from the tip
    // state the last one ended in. Chained, two cycles must equal one
    // two-cycle run to the integrator's tolerance (1e-10 relative per step;
    // 1e-8 of the peak tip speed asserted).
    let path = scene_path("tripod_voltage.toml");
    let sc = scene("tripod_voltage.toml", &[]);
    let (device, _) = piezostep::job::device(&plan_of(&sc, &path)).unwrap();
    let period = device.period();
    let whole = device.simulate(0.0, 2.0 * period, 0.0, None).unwrap();
    let first = device.simulate(0.0, period, 0.0, None).unwrap();
    let v1 = first.state(period).v;
    let second = device
        .simulate(period, 2.0 * period, v1, Some(&first))
        .unwrap();
    let scale = device.system().contacts[0].tip.peak_velocity();
    for k in 0..=100 {
        let t = period * (1.0 + k as f64 / 100.0);
        let (a, b) = (whole.state(t).v, second.state(t).v);
        assert!((a - b).abs() < 1e-8 * scale, "t {t}: {a} vs {b}");
    }
    // Starting the second cycle from rest tips instead differs visibly: the
    // chaining is what carries the state.
    let cold = device.simulate(period, 2.0 * period, v1, None).unwrap();
    let gap = (cold.state(2.0 * period).v - whole.state(2.0 * period).v).abs();
    assert!(gap > 1e-4 * scale, "cold restart {gap}");

    // The scan with voltage-driven legs reverses exactly at ±y_trans.
    let sets = ["scan.y_trans=1e-3", "scan.legs=3"];
    let sc = scene("tripod_voltage.toml", &sets);
    let scan = run_scan(&plan_of(&sc, &path), &Plan::reversed(&sc, &path).unwrap()).unwrap();
    assert_eq!(scan.legs.len(), 3);
    for leg in &scan.legs[1..] {
        assert!(
            (leg.start_position + leg.direction * 1e-3).abs() < 1e-12,
            "{leg:?}"
        );
        assert!(leg.overscan > 0.0, "{leg:?}");
    }
}
