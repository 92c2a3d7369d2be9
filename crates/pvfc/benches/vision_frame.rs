//! One camera frame of the pixels-mode visual loop on paper-sim's view of the target
//! (640 × 480, dots ≈ 8 px in radius, 1 m away): render, detect, match against `f̄` — the work
//! `simulate` does per frame — and each stage alone.

use criterion::{criterion_group, criterion_main, Criterion};
use pvfc::scenario::Scenario;
use pvfc::vision::{detect_blobs, render_frame, DetectSettings, FeatureTracker, RenderSettings};
use rand::rngs::StdRng;
use rand::SeedableRng;
use std::hint::black_box;
use std::time::Duration;

fn bench(c: &mut Criterion) {
    let s = Scenario::load("paper-sim").expect("embedded scenario");
    let w = s.world().expect("valid");
    let g_co = w.g_wc.inverse() * w.g_wo0;
    let f_bar = w.camera.project(&w.g_co_bar0, &w.target).expect("visible");
    let detect = DetectSettings::default();
    let mut g = c.benchmark_group("vision_frame");
    g.measurement_time(Duration::from_secs(4)).sample_size(40);
    for (name, noise_sigma) in [("noise_free", 0.0), ("sensor_noise_2", 2.0)] {
        let render = RenderSettings {
            noise_sigma,
            ..RenderSettings::default()
        };
        let mut rng = StdRng::seed_from_u64(1);
        let mut tracker = FeatureTracker::new(Default::default());
        g.bench_function(format!("render_detect_match/{name}"), |b| {
            b.iter(|| {
                let img =
                    render_frame(&w.camera, &g_co, &w.target, &render, &mut rng).expect("renders");
                let det = detect_blobs(&img, &detect);
                black_box(
                    tracker
                        .assign(&det.blobs, Some(&f_bar), &w.camera, &w.target)
                        .expect("four dots"),
                )
            })
        });
        g.bench_function(format!("render/{name}"), |b| {
            b.iter(|| {
                black_box(
                    render_frame(&w.camera, &g_co, &w.target, &render, &mut rng).expect("renders"),
                )
            })
        });
        let img = render_frame(&w.camera, &g_co, &w.target, &render, &mut rng).expect("renders");
        assert_eq!(detect_blobs(&img, &detect).blobs.len(), 4);
        g.bench_function(format!("detect/{name}"), |b| {
            b.iter(|| black_box(detect_blobs(black_box(&img), &detect)))
        });
        let blobs = detect_blobs(&img, &detect).blobs;
        g.bench_function(format!("match/{name}"), |b| {
            b.iter(|| {
                black_box(
                    tracker
                        .assign(black_box(&blobs), Some(&f_bar), &w.camera, &w.target)
                        .expect("four dots"),
                )
            })
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
