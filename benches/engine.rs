//! 3-D engine steps per second on both shipped scenes, with the event-driven
//! reduced-order model of the same cycles as the in-process baseline; the
//! engine's own Poincaré maps against the ROM's.

use criterion::{criterion_group, criterion_main, Criterion};
use piezostep::analysis::shifted_maps;
use piezostep::engine::poincare::{engine_maps, MapRequest};
use piezostep::engine::run_engine;
use piezostep::engine::EngineSetup;
use piezostep::job::engine::{engine_setup, run_3d};
use piezostep::job::{device, run_rom};
use piezostep::plan::Plan;
use piezostep::scene::{load_scene, Scene};
use std::hint::black_box;
use std::path::{Path, PathBuf};

/// A shipped scene set up for one driven cycle without settling (the
/// figure is the cost per step).
/// A validated scene resolved into its plan.
fn plan_of(scene: &Scene, path: &Path) -> Plan {
    Plan::resolve(scene, path).expect("scene resolves into a plan")
}

fn one_cycle(name: &str) -> (Scene, PathBuf, EngineSetup) {
    one_cycle_with(name, &[])
}

/// [`one_cycle`] with extra `--set` overrides.
fn one_cycle_with(name: &str, overrides: &[&str]) -> (Scene, PathBuf, EngineSetup) {
    let path = scene_path(name);
    let mut sets = vec!["engine.settle_time=0".to_string(), "engine.cycles=2".into()];
    sets.extend(overrides.iter().map(|s| s.to_string()));
    let scene = load_scene(&path, &sets).unwrap();
    let mut setup = engine_setup(&plan_of(&scene, &path)).unwrap();
    setup.world.duration = 1.0 / scene.drive.frequency;
    (scene, path, setup)
}

fn scene_path(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("scenes")
        .join(name)
}

/// Engine settings compared per simulated second, per scene: the fixed
/// step of the engine before this work with Rapier's own contact
/// prediction distance (2 cm: the baseline), the same fixed step with the
/// engine's 0.1 mm, one solver iteration, event location at the shipped
/// base step (ten times the fixed one on the tripod, twenty on the stage),
/// and event location with two and with one iteration; on the stage also
/// its event location before the step's mean friction (base step 1e-5 s,
/// floor 2e-7 s: the crossings needed it).
fn settings(name: &str) -> Vec<(&'static str, Vec<&'static str>)> {
    let (fixed, located) = match name {
        "tripod.toml" => (
            vec!["engine.dt=1e-5", "engine.min_dt=0"],
            vec!["engine.dt=1e-4", "engine.min_dt=1e-6"],
        ),
        _ => (
            vec!["engine.dt=1e-6", "engine.min_dt=0"],
            vec!["engine.dt=2e-5", "engine.min_dt=1e-7"],
        ),
    };
    let with = |a: &[&'static str], b: &[&'static str]| [a, b].concat();
    let mut all = vec![
        (
            "before_fixed_rapier_prediction",
            with(&fixed, &["engine.prediction_distance=0.02"]),
        ),
        ("fixed", fixed.clone()),
        (
            "fixed_one_iteration",
            with(&fixed, &["engine.solver_iterations=1"]),
        ),
        (
            "event_located",
            with(&located, &["engine.solver_iterations=4"]),
        ),
        (
            "event_located_two_iterations",
            with(&located, &["engine.solver_iterations=2"]),
        ),
        (
            "event_located_one_iteration",
            with(&located, &["engine.solver_iterations=1"]),
        ),
    ];
    if name == "stage.toml" {
        all.push((
            "event_located_half_base_step",
            vec![
                "engine.dt=1e-5",
                "engine.min_dt=2e-7",
                "engine.solver_iterations=4",
            ],
        ));
    }
    all
}

/// Cost of one simulated second of each shipped scene under each of
/// [`settings`] (criterion times one drive cycle; × frequency = per
/// simulated second), with each setting's accuracy against the ROM from a
/// full run of the scene printed beside it.
fn speed(c: &mut Criterion) {
    for name in ["tripod.toml", "stage.toml"] {
        let mut group = c.benchmark_group(format!("speed/{}", name.trim_end_matches(".toml")));
        group.sample_size(10);
        for (label, overrides) in settings(name) {
            print_accuracy(name, label, &overrides);
            let (scene, _, setup) = one_cycle_with(name, &overrides);
            group.throughput(criterion::Throughput::Elements(
                scene.drive.frequency as u64,
            ));
            group.bench_function(label, |b| {
                b.iter(|| black_box(run_engine(&setup, 1000, |_| {}).unwrap().records.len()))
            });
        }
        group.finish();
    }
}

/// v̄ and p2p velocity of a full run of the scene against its ROM.
fn print_accuracy(name: &str, label: &str, overrides: &[&str]) {
    let path = scene_path(name);
    let mut sets: Vec<String> = overrides.iter().map(|s| s.to_string()).collect();
    sets.push("engine.poincare=false".into());
    let scene = load_scene(&path, &sets).unwrap();
    let report = run_3d(&plan_of(&scene, &path), |_| {}).unwrap();
    let err = |k: &str| {
        report
            .summary
            .relative_error
            .get(k)
            .copied()
            .unwrap_or(f64::NAN)
    };
    eprintln!(
        "accuracy {name} {label}: v̄ {:+.3} % p2p velocity {:+.3} % against the ROM (per cycle: {} steps)",
        100.0 * err("mean_velocity"),
        100.0 * err("p2p_velocity"),
        (report.setup.world.duration / report.setup.world.solver.dt).round() as usize
            / scene.engine.as_ref().map_or(1, |e| e.cycles)
    );
}

fn engine(c: &mut Criterion) {
    for name in ["tripod.toml", "stage.toml"] {
        let (scene, path, setup) = one_cycle(name);
        let steps = (setup.world.duration / setup.world.solver.dt).round();
        let (device, _) = device(&plan_of(&scene, &path)).unwrap();
        let mut group = c.benchmark_group(format!("one_cycle/{}", name.trim_end_matches(".toml")));
        group.sample_size(10);
        group.throughput(criterion::Throughput::Elements(steps as u64));
        group.bench_function("engine_3d", |b| {
            b.iter(|| black_box(run_engine(&setup, 1000, |_| {}).unwrap().records.len()))
        });
        group.bench_function("rom_event_driven", |b| {
            b.iter(|| {
                black_box(
                    device
                        .simulate(0.0, setup.world.duration, 0.0, None)
                        .unwrap()
                        .segments
                        .len(),
                )
            })
        });
        group.finish();
    }
}

/// The cost of co-simulating voltage-driven tips: one cycle of each device
/// with kinematic tips and with voltage-driven ones (same fixed dt — the
/// voltage scenes' —, same model), in the same process.
fn tips(c: &mut Criterion) {
    for (device, kinematic, voltage, fixed) in [
        (
            "tripod",
            "tripod.toml",
            "tripod_voltage.toml",
            ["engine.dt=1e-5", "engine.min_dt=0"],
        ),
        (
            "stage",
            "stage.toml",
            "stage_voltage.toml",
            ["engine.dt=1e-6", "engine.min_dt=0"],
        ),
    ] {
        let mut group = c.benchmark_group(format!("tips/{device}"));
        group.sample_size(10);
        for (label, name) in [("kinematic", kinematic), ("voltage", voltage)] {
            let (_, _, setup) = one_cycle_with(name, &fixed);
            group.bench_function(label, |b| {
                b.iter(|| black_box(run_engine(&setup, 1000, |_| {}).unwrap().records.len()))
            });
        }
        group.finish();
    }
}

/// The engine's own Poincaré maps of each shipped scene (its 41 samples ×
/// 10 offsets and the fixed points, one simulated period each) against the
/// ROM's maps of the same scene over the same region, in the same process.
fn poincare(c: &mut Criterion) {
    for name in ["tripod.toml", "stage.toml"] {
        let path = scene_path(name);
        let scene = load_scene(&path, &[]).unwrap();
        let setup = engine_setup(&plan_of(&scene, &path)).unwrap();
        let (device, _) = device(&plan_of(&scene, &path)).unwrap();
        let rom = run_rom(&plan_of(&scene, &path), |_| {}).unwrap();
        let a = &scene.analysis;
        let period = 1.0 / scene.drive.frequency;
        let request = MapRequest::evenly(period, a.poincare_shifts, rom.region, a.poincare_points);
        let mut group = c.benchmark_group(format!("poincare/{}", name.trim_end_matches(".toml")));
        group.sample_size(10);
        group.bench_function("engine_3d", |b| {
            b.iter(|| black_box(engine_maps(&setup, &request, || {}).unwrap().len()))
        });
        group.bench_function("rom", |b| {
            b.iter(|| {
                black_box(
                    shifted_maps(
                        &device,
                        None,
                        a.poincare_shifts,
                        rom.region,
                        a.poincare_points,
                        || {},
                    )
                    .unwrap()
                    .len(),
                )
            })
        });
        group.finish();
    }
}

/// One drive cycle of each shipped scene at its shipped (event-located)
/// settings with the reach filter on and off (engine::hooks; the results
/// are bit-identical, tests/engine_tripod.rs): what skipping the narrow
/// phase for far pairs saves, in the same process.
fn pairs(c: &mut Criterion) {
    for name in ["tripod.toml", "stage.toml"] {
        let (scene, _, filtered) = one_cycle(name);
        let mut all = filtered.clone();
        all.world.solver.filter_pairs = false;
        let mut group = c.benchmark_group(format!("pairs/{}", name.trim_end_matches(".toml")));
        group.sample_size(20);
        group.throughput(criterion::Throughput::Elements(
            scene.drive.frequency as u64,
        ));
        for (label, setup) in [("all_pairs", &all), ("reach_filtered", &filtered)] {
            group.bench_function(label, |b| {
                b.iter(|| black_box(run_engine(setup, 1000, |_| {}).unwrap().records.len()))
            });
        }
        group.finish();
    }
}

criterion_group!(benches, speed, engine, tips, poincare, pairs);
criterion_main!(benches);
