//! Voltage-driven tips co-simulated with the 3-D engine (MODEL §3–4)
//! against model A with tip dynamics, and the stage in dual and single mode.

mod common;
use common::plan_of;

use common::{scene, scene_path};
use piezostep::job::engine::run_3d;
use piezostep::job::modes::run_modes;

fn run(name: &str, sets: &[&str]) -> piezostep::job::engine::EngineReport {
    run_3d(&plan_of(&scene(name, sets), &scene_path(name)), |_| {}).expect("3-D run")
}

#[test]
fn voltage_legs_in_3d_agree_with_model_a_with_tip_dynamics() {
    // The shipped scene (V_piezo + V_friction, 200 kHz DAC) sticks 59 % of
    // the cycle, and V_piezo alone slips throughout: both regimes, v̄ within
    // the 2 %. Measured: −0.05 % (stick 0.590 vs 0.590) and −0.35 %
    // (stick 0.681 vs 0.680: the slipping legs re-stick under V_piezo).
    // p2p within 3 % and the stick fraction within 0.02 (the 3-D switches
    // land on steps of 1e-5 s, 1/1000 of the period).
    for input in ["inverse+friction", "inverse"] {
        let set = format!("tripod.input={input}");
        let r = run("tripod_voltage.toml", &[&set]);
        let s = &r.summary;
        let rom = s.rom.as_ref().expect("model A with tip dynamics");
        assert!(s.steady, "{input}: not steady");
        assert!(
            s.relative_error["mean_velocity"].abs() < 0.02,
            "{input}: v̄ {} vs {}",
            s.core.mean_velocity,
            rom.mean_velocity
        );
        assert!(
            s.relative_error["p2p_velocity"].abs() < 0.03,
            "{input}: p2p {:?}",
            s.relative_error
        );
        assert!(
            (s.core.stick_fraction - rom.stick_fraction).abs() < 0.02,
            "{input}: stick {} vs {}",
            s.core.stick_fraction,
            rom.stick_fraction
        );
        assert!(s.rom_note.is_none());
    }
}

#[test]
fn decoupled_voltage_legs_move_the_body_like_kinematic_tips() {
    // K₁ = K₂ = 0: the legs do not feel the body, V_piezo makes them follow
    // the waveform to the DAC error (< 1e-4 of the stroke), so the 3-D body
    // must move as with kinematic tips. Both runs are within the engine's
    // 1 % of model A; what separates them is the handling of the slip
    // reversals (the voltage legs' group stick rule and backward step at a
    // switch move a reversal by a step of 1/1000 period): measured v̄
    // +0.27 %, p2p +0.9 %. Allowed: 0.6 % and 1.5 %.
    let v = run(
        "tripod_voltage.toml",
        &["tripod.leg.k1=0", "tripod.leg.k2=0", "tripod.input=inverse"],
    );
    let k = run("tripod.toml", &[]);
    let rel = |a: f64, b: f64| (a - b).abs() / b.abs();
    let (vm, km) = (v.summary.core.mean_velocity, k.summary.core.mean_velocity);
    let (vp, kp) = (v.summary.core.p2p_velocity, k.summary.core.p2p_velocity);
    assert!(rel(vm, km) < 6e-3, "v̄ {vm} vs {km}");
    assert!(rel(vp, kp) < 1.5e-2, "p2p {vp} vs {kp}");
}

#[test]
fn voltage_runs_are_bit_identical() {
    let a = run("tripod_voltage.toml", &["engine.cycles=3"]);
    let b = run("tripod_voltage.toml", &["engine.cycles=3"]);
    assert!(a.run.records == b.run.records);
}

#[test]
fn dual_mode_with_voltage_stacks_and_optimal_inputs_cancels_the_oscillation() {
    // MODEL §4: at φ = ½ the two friction forces cancel and the stage moves
    // at constant velocity; with prescribed tips model B's ratio dual/single
    // is 0 (rounding). The voltage-driven stacks track the waveform to
    // ~5e-5 of the stroke under the optimal inverse, so the residual
    // oscillation must stay below 2 % of single mode's, in 3-D (measured
    // 0.79 %; kinematic tips in 3-D: 0.34 %) and in model B with the same
    // stack dynamics (0.40 %). Single mode is a stepper with both stacks
    // together: its p2p is set by friction, within 1 % of the kinematic 3-D
    // value (2.49 mm/s) and of model B with stack dynamics (0.14 %).
    let path = scene_path("stage_voltage.toml");
    let sc = scene("stage_voltage.toml", &[]);
    let single = piezostep::plan::Plan::single_mode(&sc, &path).unwrap();
    let m = run_modes(&plan_of(&sc, &path), &single, |_| {}).unwrap();
    let s = &m.summary;
    assert!(s.p2p_ratio < 0.02, "ratio {}", s.p2p_ratio);
    let rom_ratio = s.rom_p2p_ratio.unwrap();
    assert!(
        rom_ratio < 0.02 && rom_ratio > 1e-4,
        "ROM ratio {rom_ratio}"
    );
    assert!(s.dual.steady && s.single.steady);
    let kinematic = run("stage.toml", &["drive.phase=0"]);
    let k = kinematic.summary.core.p2p_velocity;
    let single = s.single.p2p_velocity;
    assert!((single - k).abs() < 0.01 * k, "{single} vs {k}");
    let rom_single = s.single.rom_p2p_velocity.unwrap();
    assert!(
        (single - rom_single).abs() < 0.01 * rom_single,
        "{single} vs ROM {rom_single}"
    );
    // The same stacks, inputs and coupling in 3-D and model B: v̄ within 1 %
    // in single mode (measured −0.18 %) and 2 % in dual mode (−1.1 %). Model
    // B with prescribed tips misses single mode by 5.5 %: the friction load
    // (K₁ = 1e3 /kg) pushes the stacks off the waveform, which the ROM now
    // carries too. Model B takes the scene's tips as they are; its note
    // says only that, with voltage-driven stacks, it keeps fixed loads.
    for (report, tol) in [(&m.single, 0.01), (&m.dual, 0.02)] {
        let e = report.summary.relative_error["mean_velocity"];
        assert!(e.abs() < tol, "3-D vs model B {e:+.4}");
        assert_fixed_load_note(&report.summary);
    }
    let e = m.single.summary.relative_error["mean_velocity"];
    let prescribed = kinematic.rom.as_ref().unwrap().metrics.mean_velocity;
    let off = s.single.mean_velocity / prescribed - 1.0;
    assert!(
        off.abs() > 3.0 * e.abs(),
        "prescribed model B {off:+.4} vs {e:+.4}"
    );
}

#[test]
fn model_b_follows_the_stage_tips_per_stack() {
    // One voltage-driven stack, one kinematic (`engine.tips`): model B takes
    // the same mix, so the comparison needs no note on the tips (only the
    // fixed loads') and v̄ agrees within the dual-mode 2 % (measured −0.81 %).
    let r = run(
        "stage_voltage.toml",
        &["engine.tips=[\"voltage\", \"kinematic\"]"],
    );
    let s = &r.summary;
    assert_fixed_load_note(s);
    let e = s.relative_error["mean_velocity"];
    assert!(e.abs() < 0.02, "3-D vs model B {e:+.4}");
    let rom = r.rom.as_ref().unwrap();
    let modal = match &rom.device {
        piezostep::rom::Device::Voltage(m) => m
            .tips()
            .iter()
            .map(|t| matches!(t, piezostep::rom::dynamic::ContactTip::Modal(_)))
            .collect::<Vec<_>>(),
        _ => panic!("model B should have tip dynamics"),
    };
    assert_eq!(modal, [true, false]);
}

#[test]
fn modes_and_per_actuator_tips_reject_what_they_cannot_do() {
    let out = common::piezostep(&[
        "modes",
        scene_path("tripod.toml").to_str().unwrap(),
        "--quiet",
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("drive.phase") && err.contains("tripod.toml"),
        "{err}"
    );
    let out = common::piezostep(&[
        "run",
        scene_path("stage_voltage.toml").to_str().unwrap(),
        "--quiet",
        "--no-rrd",
        "--set",
        "engine.tips=[\"voltage\"]",
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("engine.tips") && err.contains("per actuator (2)"),
        "{err}"
    );
}

/// The one note a voltage-driven stage run carries: model B keeps fixed
/// loads there (not the stage's travel and pitch moment), nothing on tips.
fn assert_fixed_load_note(s: &piezostep::job::engine::EngineSummary) {
    let note = s.rom_note.as_deref().unwrap_or_default();
    assert!(
        note.contains("takes fixed loads") && !note.contains("tips differ"),
        "{note:?}"
    );
    assert!(s.rom_stage.is_none());
}
