//! Sweep throughput (points per second): the same ROM sweep on one worker
//! thread and on one per core, in the same process; the ratio of the two is
//! the parallel speed-up.

use criterion::{criterion_group, criterion_main, BatchSize, Criterion, Throughput};
use piezostep::study::{run_sweep, EngineChoice, Shard, SweepOptions};
use std::hint::black_box;
use std::path::Path;

fn sweep(c: &mut Criterion) {
    let points = 16;
    let scene = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/stage.toml");
    let mut group = c.benchmark_group("sweep/stage_phase_rom");
    group.sample_size(10);
    group.throughput(Throughput::Elements(points));
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    for (label, threads) in [("one_thread", Some(1)), ("all_cores", None)] {
        group.bench_function(
            format!("{label} ({} threads)", threads.unwrap_or(cores)),
            |b| {
                b.iter_batched(
                    // A fresh directory per run: an existing sweep would resume.
                    || tempfile::tempdir().unwrap(),
                    |dir| {
                        let opts = SweepOptions {
                            scene: scene.clone(),
                            sets: vec![],
                            varies: vec![format!("drive.phase=0:1:{points}")],
                            engine: EngineChoice::Rom,
                            shard: Shard::ALL,
                            out: dir.path().to_path_buf(),
                            threads,
                        };
                        black_box(run_sweep(&opts, |_, _| {}).unwrap().computed)
                    },
                    BatchSize::PerIteration,
                )
            },
        );
    }
    group.finish();
}

criterion_group!(benches, sweep);
criterion_main!(benches);
