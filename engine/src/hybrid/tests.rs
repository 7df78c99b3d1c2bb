//! Known-answer tests of the hybrid pipeline on rendered walkers.

use super::render::{render_walk, FigureDims, Scene};
use super::*;
use crate::job::ignore_progress;

fn setup_for(dims: &FigureDims, direction: WalkingDirection) -> HybridSetup {
    let mm_per_px = 3.5;
    HybridSetup {
        direction,
        mm_per_px,
        m1_hip_to_condyle_mm: dims.thigh_px * mm_per_px,
        m2_condyle_to_sock_mm: dims.sock_cuff_from_knee_px * mm_per_px,
    }
}

/// RMSD after removing each curve's mean, |difference of means|, and coverage.
#[derive(Debug)]
struct Score {
    rmsd_deg: f64,
    delta_deg: f64,
    max_abs_deg: f64,
    coverage: f64,
}

fn score(measured: &[Option<f64>], truth: &[f64]) -> Score {
    let pairs: Vec<(f64, f64)> = measured
        .iter()
        .zip(truth)
        .filter_map(|(m, t)| m.map(|m| (m, *t)))
        .collect();
    let n = pairs.len() as f64;
    let mm = pairs.iter().map(|p| p.0).sum::<f64>() / n;
    let mt = pairs.iter().map(|p| p.1).sum::<f64>() / n;
    let rmsd = (pairs
        .iter()
        .map(|p| ((p.0 - mm) - (p.1 - mt)).powi(2))
        .sum::<f64>()
        / n)
        .sqrt();
    let max_abs = pairs.iter().map(|p| (p.0 - p.1).abs()).fold(0.0, f64::max);
    Score {
        rmsd_deg: rmsd,
        delta_deg: (mm - mt).abs(),
        max_abs_deg: max_abs,
        coverage: n / truth.len() as f64,
    }
}

fn run_case(name: &str, scene: &Scene, frames: usize, crouch: bool) -> [Score; 3] {
    let dims = FigureDims::default();
    let mut walk = render_walk(scene, &dims, frames, 40.0, crouch);
    let setup = setup_for(&dims, scene.direction);
    let mut fg = StaticBackground {
        background: walk.background.clone(),
        threshold: 30,
    };
    let run = measure_hybrid_trial(
        &mut walk.source,
        &mut fg,
        &setup,
        &HybridParams::default(),
        None,
        &mut ignore_progress,
    )
    .expect("trial runs");
    let truths: Vec<SegmentThetas> = walk.poses.iter().map(render::truth_thetas).collect();
    let mut out = Vec::new();
    for angle in [
        Angle::HipFlexion,
        Angle::KneeFlexion,
        Angle::AnkleDorsiflexion,
    ] {
        let measured: Vec<Option<f64>> = run
            .frames
            .iter()
            .map(|f| f.measurement.thetas.angle_deg(angle))
            .collect();
        let truth: Vec<f64> = truths
            .iter()
            .map(|t| t.angle_deg(angle).expect("truth"))
            .collect();
        let s = score(&measured, &truth);
        eprintln!(
            "{name:28} {:26} rmsd {:5.2} deg  delta {:5.2} deg  max|err| {:5.2} deg  coverage {:5.1} %",
            angle.column(),
            s.rmsd_deg,
            s.delta_deg,
            s.max_abs_deg,
            100.0 * s.coverage
        );
        out.push(s);
    }
    eprintln!(
        "{name:28} sock visibility {:.2}, sock tracks {}",
        run.sock_visibility, run.sock_tracks
    );
    out.try_into().expect("three scores")
}

#[test]
fn single_leg_plain_background() {
    let scene = Scene {
        far_leg: false,
        ..Scene::default()
    };
    let scores = run_case("single leg, plain", &scene, 40, false);
    for s in &scores {
        assert!(s.coverage >= 0.95 && s.rmsd_deg < 3.0, "{s:?}");
    }
}
