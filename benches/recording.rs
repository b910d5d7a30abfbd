//! Recording overhead: `piezostep run`'s work (3-D engine + reduced-order
//! job) with and without writing the Rerun recording, at each shipped
//! scene's own decimation (`engine.log_every`). The ratio of the two medians
//! is the figure (same process, same scene).

use criterion::{criterion_group, criterion_main, Criterion};
use piezostep::job::engine::run_3d;
use piezostep::plan::Plan;
use piezostep::record::rerun_log::{self, layout, Destination};
use piezostep::scene::{load_scene, Scene};
use std::hint::black_box;
use std::path::Path;

/// A validated scene resolved into its plan.
fn plan_of(scene: &Scene, path: &Path) -> Plan {
    Plan::resolve(scene, path).expect("scene resolves into a plan")
}

fn recording(c: &mut Criterion) {
    let dir = tempfile::tempdir().unwrap();
    for (name, cycles) in [("tripod.toml", 4), ("stage.toml", 2)] {
        let path = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("scenes")
            .join(name);
        let scene = load_scene(&path, &[format!("engine.cycles={cycles}")]).unwrap();
        let short = name.trim_end_matches(".toml");
        let dest = Destination {
            file: Some(dir.path().join(format!("{short}.rrd"))),
            ..Destination::default()
        };
        let mut group = c.benchmark_group(format!("run/{short}"));
        group.sample_size(10);
        group.bench_function("no_recording", |b| {
            b.iter(|| {
                black_box(
                    run_3d(&plan_of(&scene, &path), |_| {})
                        .unwrap()
                        .run
                        .frames
                        .len(),
                )
            })
        });
        group.bench_function("with_rrd", |b| {
            b.iter(|| {
                let report = run_3d(&plan_of(&scene, &path), |_| {}).unwrap();
                let rec = rerun_log::open(&dest, short, layout::engine_layout(false))
                    .unwrap()
                    .unwrap();
                rerun_log::log_engine_report(&rec, &report).unwrap();
                rerun_log::close(rec).unwrap();
                black_box(report.run.frames.len())
            })
        });
        group.finish();
    }
}

criterion_group!(benches, recording);
criterion_main!(benches);
