//! 3-D engine steps per second on both shipped scenes, with the event-driven
//! reduced-order model of the same cycles as the in-process baseline.

use criterion::{criterion_group, criterion_main, Criterion};
use piezostep::engine::run_engine;
use piezostep::engine::EngineSetup;
use piezostep::job::engine::engine_setup;
use piezostep::job::scene_device;
use piezostep::scene::{load_scene, Scene};
use std::hint::black_box;
use std::path::{Path, PathBuf};

/// A shipped scene set up for one driven cycle without settling (the
/// figure is the cost per step).
fn one_cycle(name: &str) -> (Scene, PathBuf, EngineSetup) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("scenes")
        .join(name);
    let scene = load_scene(
        &path,
        &["engine.settle_time=0".into(), "engine.cycles=2".into()],
    )
    .unwrap();
    let mut setup = engine_setup(&scene, &path).unwrap();
    setup.duration = 1.0 / scene.drive.frequency;
    (scene, path, setup)
}

fn engine(c: &mut Criterion) {
    for name in ["tripod.toml", "stage.toml"] {
        let (scene, path, setup) = one_cycle(name);
        let steps = (setup.duration / setup.solver.dt).round();
        let (device, _) = scene_device(&scene, &path).unwrap();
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
                        .simulate(0.0, setup.duration, 0.0, None)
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
/// with kinematic tips and with voltage-driven ones (same dt, same model),
/// in the same process.
fn tips(c: &mut Criterion) {
    for (device, kinematic, voltage) in [
        ("tripod", "tripod.toml", "tripod_voltage.toml"),
        ("stage", "stage.toml", "stage_voltage.toml"),
    ] {
        let mut group = c.benchmark_group(format!("tips/{device}"));
        group.sample_size(10);
        for (label, name) in [("kinematic", kinematic), ("voltage", voltage)] {
            let (_, _, setup) = one_cycle(name);
            group.bench_function(label, |b| {
                b.iter(|| black_box(run_engine(&setup, 1000, |_| {}).unwrap().records.len()))
            });
        }
        group.finish();
    }
}

criterion_group!(benches, engine, tips);
criterion_main!(benches);
