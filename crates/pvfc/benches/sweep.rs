//! Study throughput: 128 runs of a passivity-law study of paper-sim (1 s runs under random
//! camera-calibration errors and noise seeds), on a pool of 1 and of 2 threads. The ratio of the
//! two is the sweep's scaling with the cores (the runs are independent; the pool hands out
//! chunks of 256 runs, the rows are written in run order).
//!
//! `taskset -c 0,1 cargo bench -p pvfc --bench sweep` on an otherwise idle machine.

use criterion::{criterion_group, criterion_main, Criterion};
use pvfc::study::sweep::{run_indices, Study};
use std::hint::black_box;
use std::time::Duration;

const STUDY: &str = r#"
name = "throughput"
scenario = "paper-sim"
controllers = ["passivity"]
seed = 1
samples = 128
[set]
duration = 1.0
[[random]]
field = "plant.camera_position_error"
distribution = "normal"
sigma = 0.005
size = 3
[[random]]
field = "seed"
distribution = "seed"
"#;

fn bench(c: &mut Criterion) {
    let study = Study::from_toml(STUDY, "throughput", None).expect("a valid study");
    let indices: Vec<usize> = (0..study.runs()).collect();
    let mut g = c.benchmark_group("sweep");
    g.sample_size(10).measurement_time(Duration::from_secs(30));
    for threads in [1, 2] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .expect("a pool");
        g.bench_function(format!("passivity_128_runs/threads_{threads}"), |b| {
            b.iter(|| {
                pool.install(|| {
                    let mut rows = 0usize;
                    run_indices(&study, &indices, None, &|_| {}, |chunk| {
                        rows += chunk.len();
                        Ok(())
                    })
                    .expect("runs");
                    black_box(rows)
                })
            })
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
