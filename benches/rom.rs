//! Event-driven vs fixed-step integration of the reduced-order models, the
//! cost of their tip dynamics, and the voltage-driven `rom` job's steady
//! state (from rest to the tolerance against settled + shooting).
//!
//! Both integrators run the same 5 drive cycles from rest in the same process; the ratio
//! of their times is the speed-up (the fixed-step one at dt = 1e-7 s, the
//! step at which it agrees with the exact solution to 0.1 % in v̄).

use criterion::measurement::WallTime;
use criterion::{criterion_group, criterion_main, BenchmarkGroup, BenchmarkId, Criterion};
use piezostep::analysis::{steady_state, Approach};
use piezostep::job::{device, run_rom};
use piezostep::plan::Plan;
use piezostep::rom::reference::fixed_step;
use piezostep::rom::{simulate, FrictionSystem};
use piezostep::scene::{load_scene, Scene};
use std::hint::black_box;
use std::path::Path;

const CYCLES: usize = 5;

/// A validated scene resolved into its plan.
fn plan_of(scene: &Scene, path: &Path) -> Plan {
    Plan::resolve(scene, path).expect("scene resolves into a plan")
}

fn system(name: &str) -> FrictionSystem {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("scenes")
        .join(name);
    let scene = load_scene(&path, &[]).expect("shipped scene");
    // Model A or B as designed (the same system either way: no imperfections).
    plan_of(&scene, &path).device.nominal.mechanics.system()
}

/// The exact event-driven integration of `sys` from rest to `end`.
fn bench_event_driven(
    group: &mut BenchmarkGroup<'_, WallTime>,
    name: &str,
    sys: &FrictionSystem,
    end: f64,
) {
    group.bench_function(BenchmarkId::new(name, ""), |b| {
        b.iter(|| {
            let tr = simulate(black_box(sys), 0.0, end, 0.0).unwrap();
            black_box(tr.segments.len())
        })
    });
}

fn integrators(c: &mut Criterion) {
    for name in ["tripod.toml", "stage.toml"] {
        let sys = system(name);
        let end = CYCLES as f64 * sys.period();
        let mut group = c.benchmark_group(format!(
            "rom_{}_cycles/{}",
            CYCLES,
            name.trim_end_matches(".toml")
        ));
        group.sample_size(10);
        bench_event_driven(&mut group, "event_driven", &sys, end);
        group.bench_function(BenchmarkId::new("fixed_step_dt_1e-7", ""), |b| {
            b.iter(|| black_box(fixed_step(black_box(&sys), CYCLES, 1e-7).position[CYCLES]))
        });
        group.finish();
    }
}

/// The cost of tip dynamics in the reduced-order models: the shipped
/// voltage scenes' devices (modal tips, adaptive RK stopping at every DAC
/// sample) against the same plants with prescribed tips (event-driven),
/// 5 cycles from rest each, same process.
fn tip_dynamics(c: &mut Criterion) {
    for (voltage, prescribed) in [
        ("tripod_voltage.toml", "tripod.toml"),
        ("stage_voltage.toml", "stage.toml"),
    ] {
        let path = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("scenes")
            .join(voltage);
        let scene = load_scene(&path, &[]).expect("shipped scene");
        let (device, _) = device(&plan_of(&scene, &path)).expect("device builds");
        let sys = device.system().clone();
        let end = CYCLES as f64 * sys.period();
        let mut group = c.benchmark_group(format!(
            "rom_tips_{}_cycles/{}",
            CYCLES,
            prescribed.trim_end_matches(".toml")
        ));
        group.sample_size(10);
        bench_event_driven(&mut group, "prescribed", &sys, end);
        group.bench_function(BenchmarkId::new("voltage", ""), |b| {
            b.iter(|| black_box(device.simulate(0.0, end, 0.0, None).unwrap().segments.len()))
        });
        group.finish();
    }
}

/// The steady state the `rom` job needs on the voltage-driven scenes: the
/// whole run from rest to the steady tolerance (the baseline, what `rom`
/// ran before session 14) against the run from rest until it has settled
/// plus the orbit Newton shooting finds (`Approach::Settled`, what `rom`
/// runs), same process; and the whole `rom` job (maps, sensitivity).
fn rom_job(c: &mut Criterion) {
    for name in ["tripod_voltage.toml", "stage_voltage.toml"] {
        let path = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("scenes")
            .join(name);
        let scene = load_scene(&path, &[]).expect("shipped scene");
        let plan = plan_of(&scene, &path);
        let (device, _) = device(&plan).expect("device builds");
        let sim = &scene.simulation;
        let threshold = scene.analysis.settling_threshold;
        let mut group = c.benchmark_group(format!("rom_job/{}", name.trim_end_matches(".toml")));
        group.sample_size(10);
        for (label, approach) in [
            ("steady_from_rest", Approach::FromRest),
            ("steady_settled", Approach::Settled { threshold }),
        ] {
            group.bench_function(label, |b| {
                b.iter(|| {
                    let s = steady_state(
                        &device,
                        sim.max_cycles,
                        sim.steady_tolerance,
                        sim.samples_per_cycle,
                        approach,
                    )
                    .unwrap();
                    black_box(s.cycle_index)
                })
            });
        }
        group.bench_function("whole_job", |b| {
            b.iter(|| black_box(run_rom(&plan, |_| {}).unwrap().metrics.mean_velocity))
        });
        group.finish();
    }
}

criterion_group!(benches, integrators, tip_dynamics, rom_job);
criterion_main!(benches);
