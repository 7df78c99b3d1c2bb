//! `sagitta calibrate IMAGE... --inner-corners 9x6 --square-mm 25 --out calib.json`.

use anyhow::Context as _;
use sagitta_engine::calibration::{calibrate_from_images_with, CalibrationSetup};
use sagitta_engine::job::Progress;

use super::progress::FrameBar;
use super::CalibrateArgs;

/// Finds the board in every image, calibrates, prints a summary and writes the file.
///
/// # Errors
/// Fewer than three usable views (the skipped ones are named), unreadable images, or a
/// file that cannot be written.
pub fn calibrate(args: &CalibrateArgs) -> anyhow::Result<()> {
    let mut setup = CalibrationSetup::new(args.inner_corners, args.square_mm);
    setup.plane_image.clone_from(&args.plane_image);
    let bar = FrameBar::new("calibrate", args.images.len() as u64);
    let result = calibrate_from_images_with(&args.images, &setup, &mut |p: Progress| bar.update(p));
    bar.abandon();
    let report = result.context("calibration failed")?;
    for skipped in &report.skipped {
        eprintln!("skipped {}: {}", skipped.path.display(), skipped.reason);
    }
    let c = &report.calibration;
    eprintln!(
        "views used: {} of {}; rms reprojection error {:.3} px",
        c.views_used,
        args.images.len(),
        c.rms_px
    );
    eprintln!(
        "fx {:.2} px, fy {:.2} px, cx {:.2} px, cy {:.2} px; distortion {:?}",
        c.fx_px, c.fy_px, c.cx_px, c.cy_px, c.distortion
    );
    if let Some(mm_per_px) = c.mm_per_px {
        eprintln!("walking plane: {mm_per_px:.4} mm/px");
    }
    c.save(&args.out)
        .with_context(|| format!("cannot write {}", args.out.display()))?;
    eprintln!("wrote {}", args.out.display());
    Ok(())
}
