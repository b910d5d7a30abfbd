//! Cost of calibration on the lab tripod (MODEL §7A): three keys of the
//! voltage-driven reduced-order model fitted to the three measured
//! velocities, against the unit it is made of — one evaluation of the
//! model at the three amplitudes — in the same process.
//!
//! `cargo bench --bench calibrate` (each calibration takes tens of seconds:
//! ten samples are several minutes).

use criterion::{criterion_group, criterion_main, Criterion};
use piezostep::experiment::{EngineKind, Experiment};
use piezostep::job::lab::{predict, Readings};
use piezostep::study::calibrate::{calibrate, CalibrationOptions, FitKey};
use std::path::Path;

fn experiment() -> Experiment {
    Experiment::load(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("experiments/tripod_velocity.toml"),
    )
    .expect("shipped experiment loads")
}

fn bench(c: &mut Criterion) {
    let exp = experiment();
    let mut group = c.benchmark_group("calibrate");
    group.sample_size(10);
    group.bench_function("one evaluation (3 amplitudes)", |b| {
        b.iter(|| {
            predict(
                &exp,
                EngineKind::Rom,
                &exp.scene_path,
                &[],
                &|_| {},
                Readings::Expected,
            )
            .unwrap()
        })
    });
    let opts = CalibrationOptions {
        fits: [
            "friction.mu_k=0.2:0.6",
            "friction.mu_s=0.3:0.9",
            "imperfections.omega_scale[0]=0.9:1.1",
        ]
        .iter()
        .map(|f| FitKey::parse(f).unwrap())
        .collect(),
        engine: EngineKind::Rom,
        starts: 4,
        iterations: 60,
        sets: Vec::new(),
        jacobian_step: 1e-3,
    };
    group.bench_function("calibrate 3 keys, 4 starts", |b| {
        b.iter(|| calibrate(&exp, &opts).unwrap())
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
