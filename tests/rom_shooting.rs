//! Newton shooting on the period map (analysis::shooting) against the run
//! from rest: the same steady cycle, and a monodromy whose spectral radius
//! is the decay the run from rest shows.

mod common;
use common::plan_of;
use piezostep::job::device;

use piezostep::analysis::steady::cycle_distance;
use piezostep::analysis::{cycle_metrics, settling, steady_state, Approach, SteadyState};
use piezostep::rom::Device;

/// The device of a shipped scene (with `sets`), its scene, and its steady
/// state by each approach asked for.
fn steady_by(
    name: &str,
    sets: &[&str],
    approaches: &[Approach],
) -> (Device, piezostep::scene::Scene, Vec<SteadyState>) {
    let sc = common::scene(name, sets);
    let (device, _) = device(&plan_of(&sc, &common::scene_path(name))).unwrap();
    let sim = &sc.simulation;
    let runs = approaches
        .iter()
        .map(|&a| {
            steady_state(
                &device,
                sim.max_cycles,
                sim.steady_tolerance,
                sim.samples_per_cycle,
                a,
            )
            .unwrap()
        })
        .collect();
    (device, sc, runs)
}

fn both(amplitude: f64) -> (Device, SteadyState, SteadyState, f64) {
    let set = format!("drive.amplitude={amplitude}");
    let (device, sc, mut runs) = steady_by(
        "lab/tripod_rig.toml",
        &[&set],
        &[Approach::FromRest, Approach::Shooting],
    );
    let shot = runs.pop().unwrap();
    let rest = runs.pop().unwrap();
    (device, rest, shot, sc.simulation.steady_tolerance)
}

/// The velocity scale of the steady criterion: the tip-velocity range.
fn scale(device: &Device) -> f64 {
    let (lo, hi) = device.system().tip_velocity_range();
    hi - lo
}

#[test]
fn shooting_finds_the_cycle_the_run_from_rest_settles_on() {
    for amplitude in [125e-6, 225e-6] {
        let (device, rest, shot, tol) = both(amplitude);
        assert!(rest.converged && shot.converged);
        let orbit = shot
            .shooting
            .as_ref()
            .expect("shooting succeeds near the orbit");
        let rho = orbit.spectral_radius;
        assert!(rho < 1.0 && orbit.iterations <= 4, "{amplitude}: {orbit:?}");
        // The run from rest stops when two cycles differ by ≤ tol·scale; a
        // geometric approach at rate ρ is then within ρ/(1 − ρ) of that of
        // the orbit, and the shot orbit repeats to 0.1 tol/(1 − ρ). Twice
        // the sum allows for the oscillating (complex-pair) approach.
        let bound = 2.0 * tol * scale(&device) * (rho + 0.1) / (1.0 - rho);
        let sup = (0..=500)
            .map(|k| {
                let s = rest.period * k as f64 / 500.0;
                (rest.velocity(s) - shot.velocity(s)).abs()
            })
            .fold(0.0, f64::max);
        assert!(
            sup <= bound,
            "{amplitude}: cycles differ by {sup:e} > {bound:e} m/s"
        );
        let m_rest = cycle_metrics(&rest.trajectory, rest.cycle_start, rest.period);
        let m_shot = cycle_metrics(&shot.trajectory, shot.cycle_start, shot.period);
        let dv = (m_rest.mean_velocity - m_shot.mean_velocity).abs();
        assert!(
            dv <= bound,
            "{amplitude}: v̄ differs by {dv:e} > {bound:e} m/s"
        );
        // Fewer cycles: the point of shooting.
        assert!(
            shot.cycle_index < rest.cycle_index,
            "{amplitude}: shot at cycle {}, from rest {}",
            shot.cycle_index,
            rest.cycle_index
        );
    }
}

#[test]
fn the_monodromy_radius_is_the_decay_of_the_run_from_rest() {
    let (_, rest, shot, _) = both(125e-6);
    let rho = shot.shooting.unwrap().spectral_radius;
    // Cycle-to-cycle distances of the run from rest over its last ten
    // cycles before steady: their mean ratio is the slowest decay rate.
    let p = rest.period;
    let k = rest.cycle_index;
    let d = |j: usize| {
        cycle_distance(
            &rest.trajectory,
            (j - 2) as f64 * p,
            (j - 1) as f64 * p,
            p,
            500,
        )
    };
    let observed = (d(k) / d(k - 10)).powf(0.1);
    assert!(
        (observed - rho).abs() <= 0.02,
        "decay per cycle {observed:.4} from rest, spectral radius {rho:.4}"
    );
}

/// `Approach::Settled` (what `rom` runs): the run from rest is the same up
/// to where it stops, it stops only after settling, κ is the run from
/// rest's, and the steady cycle appended is the one the run from rest
/// settles on (the bound of the test above).
#[test]
fn settled_keeps_the_settling_transient_and_shoots_the_rest() {
    // The shipped threshold (2 %).
    let threshold = common::scene("tripod_voltage.toml", &[])
        .analysis
        .settling_threshold;
    let (device, sc, mut runs) = steady_by(
        "tripod_voltage.toml",
        &[],
        &[Approach::FromRest, Approach::Settled { threshold }],
    );
    let sim = &sc.simulation;
    let settled = runs.pop().unwrap();
    let rest = runs.pop().unwrap();
    let rho = settled
        .shooting
        .as_ref()
        .expect("the settled run ends in the shot orbit")
        .spectral_radius;
    let samples = sim.samples_per_cycle;
    let kappa_rest = settling(&rest, threshold, samples).cycles.unwrap();
    let kappa = settling(&settled, threshold, samples).cycles.unwrap();
    assert_eq!(kappa, kappa_rest, "κ");
    let from_rest_cycles = settled.cycle_index - 1;
    assert!(
        kappa <= from_rest_cycles && settled.cycle_index < rest.cycle_index,
        "κ {kappa}, settled run from rest {from_rest_cycles} cycles, full run {}",
        rest.cycle_index
    );
    // The same integration up to where the settled run stops from rest
    // (at that instant the orbit begins).
    let p = rest.period;
    for k in 0..1000 {
        let t = from_rest_cycles as f64 * p * k as f64 / 1000.0;
        assert_eq!(
            rest.trajectory.state(t).v,
            settled.trajectory.state(t).v,
            "t {t}"
        );
    }
    let tol = sim.steady_tolerance;
    let bound = 2.0 * tol * scale(&device) * (rho + 0.1) / (1.0 - rho);
    let sup = (0..=500)
        .map(|k| {
            let s = p * k as f64 / 500.0;
            (rest.velocity(s) - settled.velocity(s)).abs()
        })
        .fold(0.0, f64::max);
    assert!(sup <= bound, "cycles differ by {sup:e} > {bound:e} m/s");
}
