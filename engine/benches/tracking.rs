//! Tracking and segmentation benchmarks on synthetic frames built in code.
//!
//! - `ncc_40x48`: the correlation coefficient of a 40x48 patch over a 120x120 search window
//!   and over a whole 1280x720 frame, numerator direct and by FFT;
//! - `search_40x48`: one patch's full search (translation ±16 px, rotation ±10° in 2° steps,
//!   refinement) in a 1280x720 frame;
//! - `mog_640x480`: one Mixture of Gaussians update with clean-up, grey and colour;
//! - `track_trial_640x480`: the whole tracker (4 patches of 40x48, knee angles) over 20
//!   frames, both template policies that cannot drift.
//!
//! Numbers and the machine are in `benches/README.md`.

use std::hint::black_box;
use std::sync::Arc;

use criterion::{BenchmarkId, Criterion};
use image::{GrayImage, RgbImage};
use sagitta_engine::geometry::{ImagePoint, WalkingDirection};
use sagitta_engine::job::ignore_progress;
use sagitta_engine::kinematics::{thetas_from_landmarks, Angle, Protocol, Segment};
use sagitta_engine::segmentation::{MogModel, MogParams};
use sagitta_engine::tracking::ncc::{
    ncc_map, IntegralImages, NccScratch, NumeratorMethod, Template,
};
use sagitta_engine::tracking::search::bilinear;
use sagitta_engine::tracking::search::{
    sample_patch, search_patch, Pose, SearchParams, SearchScratch,
};
use sagitta_engine::tracking::{
    track_trial, FloatImage, PatchRole, PatchSpec, TemplatePolicy, TrackerParams, TrialSetup,
};
use sagitta_engine::video::MemorySource;

/// Seeded noise, box-blurred twice: a smooth texture like skin and cloth under a lens.
fn texture(w: u32, h: u32, seed: u64) -> FloatImage {
    let mut state = seed.wrapping_mul(6364136223846793005).wrapping_add(1);
    let mut noise = FloatImage::from_fn(w, h, |_, _| {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        image::Luma([((state >> 33) % 256) as f32])
    });
    for _ in 0..2 {
        let src = noise.clone();
        noise = FloatImage::from_fn(w, h, |x, y| {
            let mut s = 0.0;
            let mut n = 0.0;
            for dy in -2i64..=2 {
                for dx in -2i64..=2 {
                    let (xx, yy) = (i64::from(x) + dx, i64::from(y) + dy);
                    if xx >= 0 && yy >= 0 && xx < i64::from(w) && yy < i64::from(h) {
                        s += src.get_pixel(xx as u32, yy as u32).0[0];
                        n += 1.0;
                    }
                }
            }
            image::Luma([s / n])
        });
    }
    noise
}

fn ncc(c: &mut Criterion) {
    let frame = texture(1280, 720, 1);
    let mut patch = FloatImage::new(1, 1);
    let pose = Pose {
        center: ImagePoint::new(640.0, 360.0),
        angle_deg: 0.0,
    };
    sample_patch(&frame, pose, 40, 48, &mut patch);
    let template = Template::new(&patch).expect("textured");
    let mut window = FloatImage::new(1, 1);
    sample_patch(&frame, pose, 120, 120, &mut window);
    // ±2 px (the rotation search's windows) and ±4 px: where the direct sum and the FFT are
    // closest.
    let mut tiny = FloatImage::new(1, 1);
    sample_patch(&frame, pose, 44, 52, &mut tiny);
    let mut small = FloatImage::new(1, 1);
    sample_patch(&frame, pose, 48, 56, &mut small);

    let mut group = c.benchmark_group("ncc_40x48");
    group.sample_size(10);
    for (name, image) in [
        ("window_44x52", &tiny),
        ("window_48x56", &small),
        ("window_120x120", &window),
        ("frame_1280x720", &frame),
    ] {
        let integral = IntegralImages::new(image);
        for method in [NumeratorMethod::Direct, NumeratorMethod::Fft] {
            let mut scratch = NccScratch::default();
            let mut dst = FloatImage::new(1, 1);
            group.bench_with_input(
                BenchmarkId::new(format!("{method:?}"), name),
                image,
                |b, image| {
                    b.iter(|| {
                        ncc_map(image, &integral, &template, method, &mut scratch, &mut dst)
                            .expect("fits");
                        black_box(&dst);
                    });
                },
            );
        }
        group.bench_with_input(
            BenchmarkId::new("integral_images", name),
            image,
            |b, image| {
                b.iter(|| black_box(IntegralImages::new(image)));
            },
        );
    }
    group.finish();
}

fn search(c: &mut Criterion) {
    let reference = texture(1280, 720, 2);
    let start = Pose {
        center: ImagePoint::new(640.0, 360.0),
        angle_deg: 0.0,
    };
    let mut patch = FloatImage::new(1, 1);
    sample_patch(&reference, start, 40, 48, &mut patch);
    let template = Template::new(&patch).expect("textured");
    // The frame: the reference turned by 4° and moved by (3.3, -2.6) px about the patch.
    let (s, co) = 4f64.to_radians().sin_cos();
    let frame = FloatImage::from_fn(1280, 720, |x, y| {
        let (dx, dy) = (f64::from(x) - 643.3, f64::from(y) - 357.4);
        let (u, v) = (co * dx + s * dy + 640.0, -s * dx + co * dy + 360.0);
        image::Luma([bilinear(&reference, u, v)])
    });
    let mut group = c.benchmark_group("search_40x48");
    group.sample_size(20);
    let params = SearchParams::default();
    let mut scratch = SearchScratch::default();
    group.bench_function("translation_16px_rotation_10deg_refine", |b| {
        b.iter(|| {
            black_box(search_patch(
                &frame,
                &template,
                start,
                &params,
                &mut scratch,
            ))
        });
    });
    let translation_only = SearchParams {
        rotation_range_deg: 0.0,
        refine_iterations: 0,
        ..SearchParams::default()
    };
    let no_refine = SearchParams {
        refine_iterations: 0,
        ..SearchParams::default()
    };
    group.bench_function("translation_16px_rotation_10deg_no_refine", |b| {
        b.iter(|| {
            black_box(search_patch(
                &frame,
                &template,
                start,
                &no_refine,
                &mut scratch,
            ))
        });
    });
    group.bench_function("translation_16px_only", |b| {
        b.iter(|| {
            black_box(search_patch(
                &frame,
                &template,
                start,
                &translation_only,
                &mut scratch,
            ))
        });
    });
    group.finish();
}

fn mog(c: &mut Criterion) {
    let background = texture(640, 480, 3);
    let frames: Vec<RgbImage> = (0..8)
        .map(|k| {
            RgbImage::from_fn(640, 480, |x, y| {
                let inside = (200 + 20 * k..300 + 20 * k).contains(&x) && (100..400).contains(&y);
                let v = if inside {
                    230
                } else {
                    background.get_pixel(x, y).0[0] as u8
                };
                image::Rgb([v, v.saturating_add(5), v.saturating_sub(5)])
            })
        })
        .collect();
    let grays: Vec<GrayImage> = frames
        .iter()
        .map(sagitta_engine::video::gray_from_rgb)
        .collect();
    let mut group = c.benchmark_group("mog_640x480");
    group.sample_size(20);
    let mut mask = GrayImage::new(1, 1);
    let mut model = MogModel::new_gray(640, 480, MogParams::default()).expect("params");
    let mut k = 0;
    group.bench_function("gray_update_and_cleanup", |b| {
        b.iter(|| {
            k = (k + 1) % grays.len();
            model.apply_gray(&grays[k], &mut mask).expect("size");
            black_box(&mask);
        });
    });
    let mut model = MogModel::new_rgb(640, 480, MogParams::default()).expect("params");
    group.bench_function("rgb_update_and_cleanup", |b| {
        b.iter(|| {
            k = (k + 1) % frames.len();
            model.apply_rgb(&frames[k], &mut mask).expect("size");
            black_box(&mask);
        });
    });
    let no_cleanup = MogParams {
        min_blob_area_px: 0,
        max_hole_area_px: 0,
        ..MogParams::default()
    };
    let mut model = MogModel::new_gray(640, 480, no_cleanup).expect("params");
    group.bench_function("gray_update_only", |b| {
        b.iter(|| {
            k = (k + 1) % grays.len();
            model.apply_gray(&grays[k], &mut mask).expect("size");
            black_box(&mask);
        });
    });
    group.finish();
}

/// A textured thigh and shank swinging over a textured background of `w x h` (at least
/// 640x480), 20 frames; the knee protocol with two 40x48 patches per segment.
fn leg_trial(w: u32, h: u32) -> (MemorySource, TrialSetup, Vec<f64>) {
    let n = 20usize;
    let background = texture(w, h, 4);
    let thigh = texture(120, 240, 5);
    let shank = texture(120, 240, 6);
    let motion = |k: usize| {
        let k = k as f64;
        (
            ImagePoint::new(250.0 + 3.0 * k, 40.0),
            -12.0 + 1.5 * k,
            -14.0 + 2.5 * k,
        )
    };
    let pose = |c: ImagePoint, a: f64| Pose {
        center: c,
        angle_deg: a,
    };
    let local = |p: ImagePoint, o: ImagePoint, a: f64| {
        let (s, c) = f64::to_radians(a).sin_cos();
        let (dx, dy) = (p.x - o.x, p.y - o.y);
        (c * dx + s * dy, -s * dx + c * dy)
    };
    let frames = (0..n)
        .map(|k| {
            let (hip, ta, sa) = motion(k);
            let knee = pose(hip, ta).point_at(0.0, 200.0);
            Arc::new(RgbImage::from_fn(w, h, |x, y| {
                let p = ImagePoint::new(f64::from(x), f64::from(y));
                let (u, v) = local(p, knee, sa);
                let value = if u.abs() <= 35.0 && (0.0..=190.0).contains(&v) {
                    bilinear(&shank, u + 60.0, v + 20.0)
                } else {
                    let (u, v) = local(p, hip, ta);
                    if u.abs() <= 40.0 && (0.0..=200.0).contains(&v) {
                        bilinear(&thigh, u + 60.0, v + 20.0)
                    } else {
                        background.get_pixel(x, y).0[0]
                    }
                };
                let v = value.round().clamp(0.0, 255.0) as u8;
                image::Rgb([v, v, v])
            }))
        })
        .collect::<Vec<_>>();
    let truth =
        (0..n)
            .map(|k| {
                let (hip, ta, sa) = motion(k);
                let knee = pose(hip, ta).point_at(0.0, 200.0);
                let ankle = pose(knee, sa).point_at(0.0, 190.0);
                thetas_from_landmarks(Protocol::Knee, WalkingDirection::LeftToRight, |name| {
                    match name {
                        "GT" => Some(hip),
                        "LE" | "HF" => Some(knee),
                        "LM" => Some(ankle),
                        _ => None,
                    }
                })
                .angle_deg(Angle::KneeFlexion)
                .expect("landmarks")
            })
            .collect();
    let reference = n / 2;
    let (hip, ta, sa) = motion(reference);
    let knee = pose(hip, ta).point_at(0.0, 200.0);
    let landmarks = [
        ("GT", hip),
        ("LE", knee),
        ("HF", pose(knee, sa).point_at(0.0, 10.0)),
        ("LM", pose(knee, sa).point_at(0.0, 190.0)),
    ]
    .into_iter()
    .map(|(name, p)| (name.to_string(), p))
    .collect();
    let patch = |segment, role, center| PatchSpec {
        segment,
        role,
        center,
        size_px: [40, 48],
        angle_deg: 0.0,
        backup: false,
        late: false,
    };
    let setup = TrialSetup {
        protocol: Protocol::Knee,
        direction: WalkingDirection::LeftToRight,
        reference_frame: reference,
        frame_range: (0, n - 1),
        landmarks,
        patches: vec![
            patch(
                Segment::Thigh,
                PatchRole::Front,
                pose(hip, ta).point_at(15.0, 60.0),
            ),
            patch(
                Segment::Thigh,
                PatchRole::Rear,
                pose(hip, ta).point_at(-15.0, 130.0),
            ),
            patch(
                Segment::Shank,
                PatchRole::Front,
                pose(knee, sa).point_at(12.0, 60.0),
            ),
            patch(
                Segment::Shank,
                PatchRole::Rear,
                pose(knee, sa).point_at(-12.0, 130.0),
            ),
        ],
    };
    let source = MemorySource::from_shared(frames, 60.0);
    (source, setup, truth)
}

fn pipeline(c: &mut Criterion) {
    for (w, h) in [(640, 480), (800, 600)] {
        pipeline_at(c, w, h);
    }
}

fn pipeline_at(c: &mut Criterion, w: u32, h: u32) {
    let (mut source, setup, truth) = leg_trial(w, h);
    let mut group = c.benchmark_group(format!("track_trial_{w}x{h}"));
    group.sample_size(10);
    for (name, policy) in [
        (
            "drift_corrected_20_frames_4_patches",
            TrackerParams::default().template_policy,
        ),
        ("reference_20_frames_4_patches", TemplatePolicy::Reference),
    ] {
        let params = TrackerParams {
            template_policy: policy,
            ..TrackerParams::default()
        };
        let run = track_trial(&mut source, &setup, &params, &mut ignore_progress).expect("tracks");
        let worst = run
            .frames
            .iter()
            .zip(&truth)
            .map(|(f, t)| {
                f.angles[0]
                    .value_deg
                    .map_or(f64::INFINITY, |v| (v - t).abs())
            })
            .fold(0.0, f64::max);
        eprintln!(
            "{w}x{h} {name}: largest knee angle error {worst:.3} deg over {} frames",
            truth.len()
        );
        group.bench_function(name, |b| {
            b.iter(|| {
                black_box(
                    track_trial(&mut source, &setup, &params, &mut ignore_progress)
                        .expect("tracks"),
                )
            });
        });
    }
    group.finish();
}

fn main() {
    let mut c = Criterion::default().configure_from_args();
    ncc(&mut c);
    search(&mut c);
    mog(&mut c);
    pipeline(&mut c);
    c.final_summary();
}
