//! Cost of the friction laws beyond Coulomb against Coulomb's exact
//! event-driven path, in the same process: 5 drive cycles from rest of the
//! tripod and the stage (kinematic tips), Coulomb (event-driven, closed
//! form between switches), Stribeck (switch-located Dormand–Prince on the
//! modal model) and the three bristle laws (Rosenbrock steps, default
//! tolerance 1e-7). The ratio of each law's time to Coulomb's is the price
//! of the law per period.
//!
//! `cargo bench --bench friction_laws`

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use piezostep::job::device;
use piezostep::plan::Plan;
use piezostep::rom::Device;
use piezostep::scene::load_scene;
use std::hint::black_box;
use std::path::Path;

const CYCLES: usize = 5;
const LAWS: [&str; 5] = ["coulomb", "stribeck", "dahl", "lugre", "elastoplastic"];

/// The device of a shipped scene under `law`.
fn device_under(name: &str, law: &str) -> Device {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("scenes")
        .join(name);
    let set = format!("friction.law=\"{law}\"");
    let scene = load_scene(&path, &[set]).expect("shipped scene");
    let plan = Plan::resolve(&scene, &path).expect("scene resolves");
    device(&plan).expect("device builds").0
}

fn laws(c: &mut Criterion) {
    for name in ["tripod.toml", "stage.toml"] {
        let mut group = c.benchmark_group(format!(
            "friction_laws_{}_cycles/{}",
            CYCLES,
            name.trim_end_matches(".toml")
        ));
        group.sample_size(10);
        for law in LAWS {
            let dev = device_under(name, law);
            let end = CYCLES as f64 * dev.period();
            group.bench_function(BenchmarkId::new(law, ""), |b| {
                b.iter(|| {
                    let tr = dev.simulate(0.0, black_box(end), 0.0, None).unwrap();
                    black_box(tr.segments.len())
                })
            });
        }
        group.finish();
    }
}

criterion_group!(benches, laws);
criterion_main!(benches);
