//! `explain`: candidate explanations of a measured number, sized by the
//! model, with the spectrum that tells them apart.

mod common;

use common::{piezostep, scene_path};
use piezostep::experiment::Experiment;
use piezostep::study::explain::{explain, spectrum, ExplainOptions};
use std::f64::consts::PI;
use std::path::Path;

#[test]
fn spectrum_puts_each_harmonic_where_it_belongs() {
    // 30 periods of 500 Hz at 50 kHz: a sine at f is all odd harmonic, one
    // at 2f all even, one at 1.5 f (between harmonics) all broadband; the
    // split of a mix follows the powers (amplitudes² 1 : 4 : 0.25), to
    // rounding (1e-9).
    let (f, rate, n) = (500.0, 50e3, 3000);
    let t: Vec<f64> = (0..=n).map(|k| k as f64 / rate).collect();
    let at = |g: &dyn Fn(f64) -> f64| -> Vec<f64> { t.iter().map(|&s| g(s)).collect() };
    let s = spectrum(&t, &at(&|s| (2.0 * PI * f * s).sin() + 7.0), 1.0 / f);
    assert!((s.odd_harmonics - 1.0).abs() < 1e-9, "{s:?}");
    let s = spectrum(&t, &at(&|s| (4.0 * PI * f * s).cos()), 1.0 / f);
    assert!((s.even_harmonics - 1.0).abs() < 1e-9, "{s:?}");
    let s = spectrum(&t, &at(&|s| (3.0 * PI * f * s).sin()), 1.0 / f);
    assert!((s.broadband - 1.0).abs() < 1e-9, "{s:?}");
    let mix = at(&|s| {
        (6.0 * PI * f * s).sin() + 2.0 * (8.0 * PI * f * s).sin() + 0.5 * (PI * f * s / 3.0).cos()
    });
    let s = spectrum(&t, &mix, 1.0 / f);
    let total = 1.0 + 4.0 + 0.25;
    assert!((s.odd_harmonics - 1.0 / total).abs() < 1e-9, "{s:?}");
    assert!((s.even_harmonics - 4.0 / total).abs() < 1e-9, "{s:?}");
    assert!((s.broadband - 0.25 / total).abs() < 1e-9, "{s:?}");
}

/// The kinematic stage (model B, both contacts always slipping in dual
/// mode) seen through the lab's chain, with a dual-mode p2p of 0.5 mm/s
/// to explain by a timing error (asymmetric) or a tilt (symmetric).
fn experiment(dir: &Path) -> Experiment {
    let base = scene_path("stage.toml");
    std::fs::write(
        dir.join("scene.toml"),
        format!(
            "extends = {:?}\n[instrument]\nseed = 1\nrecord_periods = 30\nwarmup_periods = 2\n[instrument.sensor]\ngain = 2.012e5\nrange = [-50e-6, 50e-6]\nnoise = 0.0\namplifier = 1.0\n[instrument.adc]\nbits = 16\nrange = [-10.0, 10.0]\nrate = 50e3\n[instrument.velocity]\nmethod = \"lowpass\"\ncutoff = 100e3\n",
            base.to_str().unwrap()
        ),
    )
    .unwrap();
    let text = r#"
name = "synthetic_modes"
scene = "scene.toml"
instrument = "the lab's chain"
[[point]]
label = "single"
set = { "drive.phase" = 0.0 }
measured = [{ quantity = "p2p_velocity", value = 2e-3, sigma = 1e-4 }]
[[point]]
label = "dual"
set = { "drive.phase" = 0.5 }
measured = [{ quantity = "p2p_velocity", value = 5e-4, sigma = 1e-4 }]
[explain]
point = "dual"
reference = "single"
from_calibrated = false
[[explain.candidate]]
name = "tilt"
family = "tilt"
keys = ["track.tilt"]
nominal = 0.0
range = [0.0, 0.05]
plausible = 0.01
plausible_note = "assumed"
measure = "a level"
[[explain.candidate]]
name = "timing"
family = "phase error"
keys = ["imperfections.phase_error"]
nominal = 0.0
range = [0.0, 0.2]
plausible = 0.0025
plausible_note = "one DAC sample"
measure = "a scope"
"#;
    std::fs::write(dir.join("exp.toml"), text).unwrap();
    Experiment::load(&dir.join("exp.toml")).unwrap()
}

#[test]
fn a_timing_error_explains_the_dual_mode_oscillation_and_a_tilt_reverses_the_stage() {
    // φ = ½ with ideal actuators is symmetric under a half-period shift
    // (it swaps the two tips), so the dual-mode velocity holds only even
    // harmonics, and a tilt's constant force keeps that symmetry: if it
    // brings the oscillation to 0.5 mm/s at all, that oscillation is at
    // even harmonics (> 99 % of the power) — measured: at 0.037 rad, with
    // the stage sliding backwards. A timing error breaks the symmetry:
    // its oscillation is at odd harmonics (> 99 %) and the stage moves
    // forward in both modes, so it ranks first although its size is the
    // larger multiple of its plausible one. Re-running the model at the
    // size found reads the target within 3 % (6 bisections of a 1/8-range
    // bracket and a secant step).
    let dir = tempfile::tempdir().unwrap();
    let exp = experiment(dir.path());
    let x = explain(&exp, &ExplainOptions::default()).unwrap();
    assert!(
        x.baseline_ideal.value < 0.05 * 5e-4,
        "ideal rig reads {}",
        x.baseline_ideal.value
    );
    let [timing, tilt] = [&x.candidates[0], &x.candidates[1]];
    assert_eq!(timing.name, "timing");
    assert_eq!(tilt.name, "tilt");
    if tilt.size.is_some() {
        assert!(
            tilt.point.spectrum.even_harmonics > 0.99,
            "{:?}",
            tilt.point.spectrum
        );
        assert!(!tilt.forward_in_both);
    }
    let size = timing.size.expect("a timing error reaches the target");
    assert!(size > 0.0 && size < 0.2);
    assert!(
        (timing.point.value - 5e-4).abs() < 0.03 * 5e-4,
        "{}",
        timing.point.value
    );
    assert!(
        timing.point.spectrum.odd_harmonics > 0.99,
        "{:?}",
        timing.point.spectrum
    );
    assert!(timing.forward_in_both);
    assert!((timing.ratio.unwrap() - size / 0.0025).abs() < 1e-12);
}

#[test]
fn explain_without_a_section_or_with_a_bad_label_fails_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    experiment(dir.path());
    let path = dir.path().join("exp.toml");
    let text = std::fs::read_to_string(&path).unwrap();
    std::fs::write(
        &path,
        text.replace("point = \"dual\"", "point = \"triple\""),
    )
    .unwrap();
    let o = piezostep(&["explain", path.to_str().unwrap(), "--quiet"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("exp.toml") && err.contains("explain.point") && err.contains("triple"),
        "{err}"
    );
    let none = dir.path().join("none.toml");
    let cut = text[..text.find("[explain]").unwrap()].to_string();
    std::fs::write(&none, cut).unwrap();
    let o = piezostep(&["explain", none.to_str().unwrap(), "--quiet"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("none.toml") && err.contains("[explain]"),
        "{err}"
    );
}
