//! The hybrid protocol's whole trial (`measure_hybrid_trial`) on rendered 640x480 walkers:
//! both legs, the arm over the underwear, a cluttered wall, noise, blur, JPEG-like blocks
//! and drifting light (`render::Scene::realistic`), 40 frames, background subtraction from
//! the empty scene included. Prints frames/s and the RMSD per angle once.

use std::hint::black_box;

use criterion::Criterion;
use sagitta_engine::geometry::WalkingDirection;
use sagitta_engine::hybrid::render::{
    render_poses, truth_thetas, walk_poses_from_curves, FigureDims, GaitCurves, RenderedWalk, Scene,
};
use sagitta_engine::hybrid::{
    measure_hybrid_trial, HybridParams, HybridRun, HybridSetup, StaticBackground,
};
use sagitta_engine::job::ignore_progress;
use sagitta_engine::kinematics::Angle;
use sagitta_engine::video::FrameSource;

const FRAMES: usize = 40;

fn walk() -> (RenderedWalk, HybridSetup) {
    let scene = Scene {
        width: 640,
        height: 480,
        ground_y_px: 460.0,
        ..Scene::realistic(WalkingDirection::LeftToRight)
    };
    let dims = FigureDims::default().scaled(4.0 / 3.0);
    let curves = GaitCurves::schwartz_free().expect("embedded normative data");
    let poses = walk_poses_from_curves(&scene, FRAMES, 40.0, false, &curves);
    let mm_per_px = 3.5 * 0.75;
    let setup = HybridSetup {
        direction: scene.direction,
        mm_per_px,
        m1_hip_to_condyle_mm: dims.thigh_px * mm_per_px,
        m2_condyle_to_sock_mm: dims.sock_cuff_from_knee_px * mm_per_px,
    };
    (render_poses(&scene, &dims, poses), setup)
}

fn run(walk: &mut RenderedWalk, setup: &HybridSetup) -> HybridRun {
    let mut fg = StaticBackground {
        background: walk.background.clone(),
        threshold: 30,
    };
    measure_hybrid_trial(
        &mut walk.source,
        &mut fg,
        setup,
        &HybridParams::default(),
        None,
        &mut ignore_progress,
    )
    .expect("trial runs")
}

fn hybrid(c: &mut Criterion) {
    let (mut walk, setup) = walk();
    let started = std::time::Instant::now();
    let result = run(&mut walk, &setup);
    let fps = FRAMES as f64 / started.elapsed().as_secs_f64();
    for angle in [
        Angle::HipFlexion,
        Angle::KneeFlexion,
        Angle::AnkleDorsiflexion,
    ] {
        let errors: Vec<f64> = result
            .frames
            .iter()
            .zip(&walk.poses)
            .filter_map(|(f, p)| {
                let truth = truth_thetas(p).angle_deg(angle)?;
                Some(f.measurement.thetas.angle_deg(angle)? - truth)
            })
            .collect();
        let n = errors.len().max(1) as f64;
        let mean = errors.iter().sum::<f64>() / n;
        let rmsd = (errors.iter().map(|e| (e - mean).powi(2)).sum::<f64>() / n).sqrt();
        eprintln!(
            "hybrid 640x480 {:26} rmsd {rmsd:.2} deg, delta {:.2} deg, coverage {}/{FRAMES}",
            angle.column(),
            mean.abs(),
            errors.len()
        );
    }
    eprintln!("hybrid 640x480: one untimed pass at {fps:.0} frames/s");
    // Wall and process CPU time per frame with 1 and 2 pool threads: on a shared machine
    // the CPU time is the steadier figure.
    for threads in [1, 2] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .expect("thread pool");
        let passes = 5;
        let (cpu0, wall0) = (process_cpu_s(), std::time::Instant::now());
        for _ in 0..passes {
            pool.install(|| black_box(run(&mut walk, &setup)));
        }
        let wall = wall0.elapsed().as_secs_f64();
        let frames = (passes * FRAMES) as f64;
        match (cpu0, process_cpu_s()) {
            (Some(a), Some(b)) => eprintln!(
                "hybrid 640x480, {threads} pool thread(s): {:.2} ms wall, {:.2} ms CPU per frame ({:.0} frames/s wall)",
                1000.0 * wall / frames,
                1000.0 * (b - a) / frames,
                frames / wall
            ),
            _ => eprintln!(
                "hybrid 640x480, {threads} pool thread(s): {:.2} ms wall per frame",
                1000.0 * wall / frames
            ),
        }
    }
    // The same frames as PNG files, for the peer's OpenCV pipeline (peer_bench.py DIR).
    if let Some(dir) = std::env::var_os("SAGITTA_HYBRID_FRAMES_DIR") {
        let dir = std::path::PathBuf::from(dir);
        std::fs::create_dir_all(&dir).expect("frames folder");
        for i in 0..FRAMES {
            let frame = walk.source.frame(i).expect("frame");
            frame
                .rgb
                .save(dir.join(format!("frame_{i:04}.png")))
                .expect("png");
        }
    }
    let mut group = c.benchmark_group("hybrid_640x480");
    group.sample_size(10);
    group.bench_function("measure_hybrid_trial_40_frames", |b| {
        b.iter(|| black_box(run(&mut walk, &setup)));
    });
    group.finish();
}

/// User + system CPU time of this process, seconds (Linux `/proc/self/stat`, 100 ticks/s).
fn process_cpu_s() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    let after = stat.rsplit_once(')')?.1;
    let fields: Vec<&str> = after.split_whitespace().collect();
    let utime: f64 = fields.get(11)?.parse().ok()?;
    let stime: f64 = fields.get(12)?.parse().ok()?;
    Some((utime + stime) / 100.0)
}

fn main() {
    let mut c = Criterion::default().configure_from_args();
    hybrid(&mut c);
    c.final_summary();
}
