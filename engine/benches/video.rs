//! Video decoding: a sequential pass over the real `demo.mp4` (VP9, 1768×994) and the cost of
//! exact random access `frame(n)`, from a key frame and from deep inside a group of pictures.
//!
//! Reads `../shared/data/videos/sports2d/demo.mp4`; without the shared data it benchmarks
//! nothing and says so.

#![allow(missing_docs)] // criterion's macros generate undocumented functions.

use std::hint::black_box;
use std::path::Path;

use criterion::{criterion_group, criterion_main, BatchSize, Criterion, Throughput};
use sagitta_engine::video;

fn demo_path() -> Option<std::path::PathBuf> {
    let p =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/videos/sports2d/demo.mp4");
    p.is_file().then_some(p)
}

fn decode(c: &mut Criterion) {
    let Some(path) = demo_path() else {
        eprintln!("skipped: no shared data");
        return;
    };
    let frame_count = video::open(&path, None)
        .map(|s| s.info().frame_count)
        .unwrap_or(0);
    let mut group = c.benchmark_group("demo_mp4");
    group.sample_size(10);
    group.throughput(Throughput::Elements(frame_count as u64));
    group.bench_function("sequential_all_frames", |b| {
        b.iter(|| {
            let mut source = video::open(&path, None).expect("open");
            for n in 0..frame_count {
                black_box(source.frame(n).expect("frame"));
            }
        });
    });
    group.finish();

    let mut group = c.benchmark_group("demo_mp4_random_access");
    group.sample_size(10);
    // Key frames of demo.mp4 are at 0, 60, 120, 180: frame 120 costs one decode after the
    // seek, frame 179 costs sixty.
    for n in [120usize, 150, 179] {
        group.bench_function(format!("frame_{n}_after_open"), |b| {
            // A freshly opened source has an empty cache, so frame(n) seeks and decodes.
            b.iter_batched(
                || video::open(&path, None).expect("open"),
                |mut source| black_box(source.frame(n).expect("frame")),
                BatchSize::PerIteration,
            );
        });
    }
    group.finish();
}

criterion_group!(benches, decode);
criterion_main!(benches);
