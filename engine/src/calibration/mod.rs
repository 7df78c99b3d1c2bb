//! Camera calibration from photos of a checkerboard.
//!
//! - [`find_checkerboard`] finds a board's inner corners in a photo or video frame, to
//!   sub-pixel, in a fixed row-major order ([`BoardCorners`]).
//! - [`calibrate_plane`]: one view of a board lying in the walking plane gives the homography
//!   image → plane (mm) and `mm_per_px` at the board's centre ([`PlaneCalibration`]).
//! - [`calibrate_camera`]: several views give the intrinsics and the lens distortion (Zhang's
//!   method refined by Levenberg–Marquardt, [`CameraFit`]), so that points and frames can be
//!   undistorted ([`Intrinsics::undistort_point`], [`undistort_image`]).
//! - [`calibrate_from_images`] does all of it for image files, as `sagitta calibrate` needs,
//!   and returns a [`CalibrationReport`] whose [`CameraCalibration`] is what `calib.json`
//!   holds.

mod camera;
mod checkerboard;
mod homography;
mod linalg;

use std::ops::ControlFlow;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

pub use camera::{
    board_in_camera, calibrate_camera, calibrate_camera_robust, undistort_image, BoardPose,
    CameraFit, CameraParams, Intrinsics, RejectedView, RobustCameraFit,
};
pub use checkerboard::{find_checkerboard, refine_corners_subpix, BoardCorners, DetectParams};
pub use homography::{
    board_points_mm, calibrate_plane, fit_homography, Homography, PlaneCalibration,
};

use crate::job::{Progress, ProgressFn};

/// Fewest views of the board that determine the intrinsics.
pub const MIN_VIEWS: usize = 3;

/// What can go wrong calibrating. The path, where there is one, is given last.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum CalibError {
    /// The pattern size is too small to be a checkerboard.
    #[error("a checkerboard needs at least 2×2 inner corners, got {cols}×{rows}")]
    InvalidPattern {
        /// Inner corners per row asked for.
        cols: u32,
        /// Rows of inner corners asked for.
        rows: u32,
    },
    /// The square size is not a positive number.
    #[error("the square size must be a positive number of mm, got {square_mm}")]
    InvalidSquareSize {
        /// The size given.
        square_mm: f64,
    },
    /// No board of this size was found in the image.
    #[error("no checkerboard with {cols}×{rows} inner corners was found (is all of it in view, sharp and lit?)")]
    BoardNotFound {
        /// Inner corners per row asked for.
        cols: u32,
        /// Rows of inner corners asked for.
        rows: u32,
    },
    /// No board was found in the photo named as the board in the walking plane.
    #[error("no checkerboard with {cols}×{rows} inner corners was found in the walking-plane image: {path}")]
    PlaneBoardNotFound {
        /// Inner corners per row asked for.
        cols: u32,
        /// Rows of inner corners asked for.
        rows: u32,
        /// The walking-plane image.
        path: PathBuf,
    },
    /// Too few views of the board were usable to calibrate the camera.
    #[error(
        "only {usable} usable views of the checkerboard, {needed} needed{}",
        skipped_list(skipped)
    )]
    TooFewViews {
        /// Views where the board was found.
        usable: usize,
        /// Views needed.
        needed: usize,
        /// Images where the board was not found.
        skipped: Vec<PathBuf>,
    },
    /// The data do not determine the result (collinear points, parallel views...).
    #[error("cannot compute the {what}")]
    Degenerate {
        /// What could not be computed, and why where known.
        what: &'static str,
    },
    /// Views of one calibration differ in size.
    #[error("image {width}x{height} differs from the first image's {expected_width}x{expected_height}: {path}")]
    ImageSizeMismatch {
        /// Width of this image.
        width: u32,
        /// Height of this image.
        height: u32,
        /// Width of the first image.
        expected_width: u32,
        /// Height of the first image.
        expected_height: u32,
        /// The odd image.
        path: PathBuf,
    },
    /// An image file could not be read or decoded.
    #[error("cannot read image ({reason}): {path}")]
    ReadImage {
        /// What the decoder said.
        reason: String,
        /// The image.
        path: PathBuf,
    },
    /// A calibration file could not be read or written.
    #[error("cannot {action} calibration file ({reason}): {path}")]
    CalibrationFile {
        /// `read` or `write`.
        action: &'static str,
        /// What went wrong.
        reason: String,
        /// The file.
        path: PathBuf,
    },
    /// The caller asked the job to stop.
    #[error("calibration cancelled")]
    Cancelled,
}

fn skipped_list(skipped: &[PathBuf]) -> String {
    if skipped.is_empty() {
        return String::new();
    }
    let names: Vec<String> = skipped.iter().map(|p| p.display().to_string()).collect();
    format!(" (board not found in {})", names.join(", "))
}

/// A camera calibration as saved in `calib.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CameraCalibration {
    /// Focal length along `x`, pixels.
    pub fx_px: f64,
    /// Focal length along `y`, pixels.
    pub fy_px: f64,
    /// Principal point, column, pixels.
    pub cx_px: f64,
    /// Principal point, row, pixels.
    pub cy_px: f64,
    /// Lens distortion `[k1, k2, p1, p2, k3]` (OpenCV's model and order).
    pub distortion: [f64; 5],
    /// RMS reprojection error over all corners of the views used, pixels.
    pub rms_px: f64,
    /// How many views the intrinsics come from.
    pub views_used: usize,
    /// Size of the calibrated images, `[width, height]` pixels.
    pub image_size_px: [u32; 2],
    /// The board: inner corners `[per row, rows]`.
    pub inner_corners: [u32; 2],
    /// The board's square size, mm.
    pub square_mm: f64,
    /// For a board in the walking plane: scale at the board's centre, mm per pixel of the
    /// undistorted image.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mm_per_px: Option<f64>,
    /// For a board in the walking plane: undistorted image pixels → plane mm, 3×3 row-major
    /// (plane origin at the board's corner 0, `x` along its rows, `y` down its columns).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub plane_from_image: Option<Homography>,
}

impl CameraCalibration {
    /// The camera model of this calibration.
    pub fn intrinsics(&self) -> Intrinsics {
        Intrinsics {
            fx_px: self.fx_px,
            fy_px: self.fy_px,
            cx_px: self.cx_px,
            cy_px: self.cy_px,
            distortion: self.distortion,
        }
    }

    /// Writes the calibration as pretty JSON to `path`.
    ///
    /// # Errors
    /// [`CalibError::CalibrationFile`] when the file cannot be written.
    pub fn save(&self, path: &Path) -> Result<(), CalibError> {
        let fail = |reason: String| CalibError::CalibrationFile {
            action: "write",
            reason,
            path: path.to_path_buf(),
        };
        let text = serde_json::to_string_pretty(self).map_err(|e| fail(e.to_string()))?;
        std::fs::write(path, text + "\n").map_err(|e| fail(e.to_string()))
    }

    /// Reads a calibration written by [`CameraCalibration::save`].
    ///
    /// # Errors
    /// [`CalibError::CalibrationFile`] when the file cannot be read or parsed.
    pub fn load(path: &Path) -> Result<Self, CalibError> {
        let fail = |reason: String| CalibError::CalibrationFile {
            action: "read",
            reason,
            path: path.to_path_buf(),
        };
        let text = std::fs::read_to_string(path).map_err(|e| fail(e.to_string()))?;
        serde_json::from_str(&text).map_err(|e| fail(e.to_string()))
    }
}

/// How one image took part in a calibration.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ViewReport {
    /// The image.
    pub path: PathBuf,
    /// RMS reprojection error of its corners, pixels.
    pub rms_px: f64,
}

/// An image left out of a calibration, and why.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SkippedView {
    /// The image.
    pub path: PathBuf,
    /// Why it was left out (for the user).
    pub reason: String,
}

/// The result of [`calibrate_from_images`].
#[derive(Clone, Debug, PartialEq)]
pub struct CalibrationReport {
    /// What `calib.json` holds.
    pub calibration: CameraCalibration,
    /// The views used, in the order given.
    pub views: Vec<ViewReport>,
    /// The images left out: board not found, or corners that disagree with the other views.
    pub skipped: Vec<SkippedView>,
    /// The image that gave `mm_per_px` and the homography, if any (see
    /// [`CalibrationSetup::plane_image`]).
    pub plane_view: Option<PathBuf>,
}

/// What a calibration from image files needs to know.
#[derive(Clone, Debug, PartialEq)]
pub struct CalibrationSetup {
    /// The board's inner corners, `(per row, rows)`, e.g. `(9, 6)`.
    pub inner_corners: (u32, u32),
    /// The board's square size, mm.
    pub square_mm: f64,
    /// Corner detection settings.
    pub detect: DetectParams,
    /// Camera model settings.
    pub camera: CameraParams,
    /// The photo of the board lying in the walking plane, which gives `mm_per_px` and the
    /// homography: one of the calibration images or another photo of the same size from the
    /// same camera. `None`: the first calibration image, when its board is found and used.
    pub plane_image: Option<PathBuf>,
}

impl CalibrationSetup {
    /// A setup for a board with `inner_corners = (per row, rows)` and squares of `square_mm`,
    /// with default detection and camera settings.
    pub fn new(inner_corners: (u32, u32), square_mm: f64) -> Self {
        Self {
            inner_corners,
            square_mm,
            detect: DetectParams::default(),
            camera: CameraParams::default(),
            plane_image: None,
        }
    }
}

fn load_gray(path: &Path) -> Result<image::GrayImage, CalibError> {
    image::open(path)
        .map(|img| img.to_luma8())
        .map_err(|e| CalibError::ReadImage {
            reason: e.to_string(),
            path: path.to_path_buf(),
        })
}

/// Calibrates the camera from photos of a checkerboard, with default settings: see
/// [`calibrate_from_images_with`].
///
/// # Errors
/// As [`calibrate_from_images_with`].
pub fn calibrate_from_images(
    paths: &[PathBuf],
    inner_corners: (u32, u32),
    square_mm: f64,
) -> Result<CalibrationReport, CalibError> {
    let setup = CalibrationSetup::new(inner_corners, square_mm);
    calibrate_from_images_with(paths, &setup, &mut crate::job::ignore_progress)
}

/// Calibrates the camera from photos of a checkerboard (`sagitta calibrate`).
///
/// The board is looked for in every image; images where it is not found are skipped and
/// named in the report. The intrinsics and distortion come from all usable views
/// ([`calibrate_camera_robust`]: a view whose corners disagree with the others is skipped
/// and named too). The board in the walking plane ([`CalibrationSetup::plane_image`], by
/// default the first image) has its corners undistorted, and they give `mm_per_px` and
/// `plane_from_image` ([`calibrate_plane`]).
///
/// `on_progress` is told after each image (`done` of `total` images, then once more when the
/// fit is done); returning `Break` stops with [`CalibError::Cancelled`].
///
/// # Errors
/// [`CalibError::InvalidPattern`], [`CalibError::InvalidSquareSize`] for a bad setup;
/// [`CalibError::ReadImage`] for an image that cannot be decoded;
/// [`CalibError::ImageSizeMismatch`] when images differ in size;
/// [`CalibError::TooFewViews`] when the board is found in fewer than [`MIN_VIEWS`] images;
/// [`CalibError::PlaneBoardNotFound`] when a `plane_image` named in the setup has no board;
/// [`CalibError::Degenerate`] when the views do not determine the camera.
pub fn calibrate_from_images_with(
    paths: &[PathBuf],
    setup: &CalibrationSetup,
    on_progress: &mut ProgressFn<'_>,
) -> Result<CalibrationReport, CalibError> {
    let (cols, rows) = setup.inner_corners;
    if cols < 2 || rows < 2 {
        return Err(CalibError::InvalidPattern { cols, rows });
    }
    if !(setup.square_mm > 0.0 && setup.square_mm.is_finite()) {
        return Err(CalibError::InvalidSquareSize {
            square_mm: setup.square_mm,
        });
    }
    let total = Some(paths.len() as u64 + 1);
    let mut size: Option<(u32, u32)> = None;
    let mut found: Vec<(PathBuf, BoardCorners)> = Vec::new();
    let mut skipped = Vec::new();
    for (done, path) in paths.iter().enumerate() {
        let image = load_gray(path)?;
        let dims = image.dimensions();
        match size {
            None => size = Some(dims),
            Some((ew, eh)) if (ew, eh) != dims => {
                return Err(CalibError::ImageSizeMismatch {
                    width: dims.0,
                    height: dims.1,
                    expected_width: ew,
                    expected_height: eh,
                    path: path.clone(),
                })
            }
            Some(_) => {}
        }
        match find_checkerboard(&image, setup.inner_corners, &setup.detect) {
            Ok(corners) => found.push((path.clone(), corners)),
            Err(e) => skipped.push(SkippedView {
                path: path.clone(),
                reason: e.to_string(),
            }),
        }
        let progress = Progress {
            done: done as u64 + 1,
            total,
        };
        if on_progress(progress).is_break() {
            return Err(CalibError::Cancelled);
        }
    }
    if found.len() < MIN_VIEWS {
        return Err(CalibError::TooFewViews {
            usable: found.len(),
            needed: MIN_VIEWS,
            skipped: skipped.into_iter().map(|s| s.path).collect(),
        });
    }
    let image_size = size.unwrap_or((0, 0));
    let board = board_points_mm(cols, rows, setup.square_mm);
    let views: Vec<Vec<crate::geometry::ImagePoint>> =
        found.iter().map(|(_, c)| c.corners.clone()).collect();
    let robust = calibrate_camera_robust(&views, &board, image_size, &setup.camera)?;
    for r in &robust.rejected {
        skipped.push(SkippedView {
            path: found[r.index].0.clone(),
            reason: format!(
                "its corners disagree with the other views (reprojection error {:.2} px, median {:.2} px)",
                r.rms_px, r.median_rms_px
            ),
        });
    }
    let fit = robust.fit;
    let used: Vec<(PathBuf, BoardCorners)> =
        robust.used.iter().map(|&i| found[i].clone()).collect();

    let plane_view: Option<(PathBuf, BoardCorners)> = match &setup.plane_image {
        Some(path) => match found.iter().find(|(p, _)| p == path) {
            Some(view) => Some(view.clone()),
            None => {
                let image = load_gray(path)?;
                let dims = image.dimensions();
                if dims != image_size {
                    return Err(CalibError::ImageSizeMismatch {
                        width: dims.0,
                        height: dims.1,
                        expected_width: image_size.0,
                        expected_height: image_size.1,
                        path: path.clone(),
                    });
                }
                let corners = find_checkerboard(&image, setup.inner_corners, &setup.detect)
                    .map_err(|_| CalibError::PlaneBoardNotFound {
                        cols,
                        rows,
                        path: path.clone(),
                    })?;
                Some((path.clone(), corners))
            }
        },
        None => used
            .first()
            .filter(|(p, _)| Some(p) == paths.first())
            .cloned(),
    };
    let found = used;
    let plane = match &plane_view {
        Some((_, corners)) => {
            let undistorted = BoardCorners {
                cols,
                rows,
                corners: fit.intrinsics.undistort_points(&corners.corners).ok_or(
                    CalibError::Degenerate {
                        what: "undistorted corners (the lens model cannot be inverted there)",
                    },
                )?,
            };
            Some(calibrate_plane(&undistorted, setup.square_mm)?)
        }
        None => None,
    };
    if let ControlFlow::Break(()) = on_progress(Progress {
        done: paths.len() as u64 + 1,
        total,
    }) {
        return Err(CalibError::Cancelled);
    }
    let k = fit.intrinsics;
    Ok(CalibrationReport {
        calibration: CameraCalibration {
            fx_px: k.fx_px,
            fy_px: k.fy_px,
            cx_px: k.cx_px,
            cy_px: k.cy_px,
            distortion: k.distortion,
            rms_px: fit.rms_px,
            views_used: found.len(),
            image_size_px: [image_size.0, image_size.1],
            inner_corners: [cols, rows],
            square_mm: setup.square_mm,
            mm_per_px: plane.map(|p| p.mm_per_px),
            plane_from_image: plane.map(|p| p.plane_from_image),
        },
        views: found
            .iter()
            .zip(&fit.poses)
            .map(|((path, _), pose)| ViewReport {
                path: path.clone(),
                rms_px: pose.rms_px,
            })
            .collect(),
        skipped,
        plane_view: plane_view.map(|(p, _)| p),
    })
}

/// The plane calibration from one photo of a board lying in the walking plane (the
/// session's `calibration` of kind `checkerboard`). With `intrinsics` (from an earlier
/// [`calibrate_from_images`], e.g. read back from `calib.json`) the corners are undistorted
/// first, and the homography then applies to undistorted pixels; without, lens distortion is
/// ignored.
///
/// # Errors
/// [`CalibError::ReadImage`], [`CalibError::BoardNotFound`], [`CalibError::InvalidPattern`],
/// [`CalibError::InvalidSquareSize`], [`CalibError::Degenerate`].
pub fn calibrate_plane_from_image(
    path: &Path,
    inner_corners: (u32, u32),
    square_mm: f64,
    intrinsics: Option<&Intrinsics>,
) -> Result<PlaneCalibration, CalibError> {
    let image = load_gray(path)?;
    let mut corners = find_checkerboard(&image, inner_corners, &DetectParams::default())?;
    if let Some(k) = intrinsics {
        corners.corners = k
            .undistort_points(&corners.corners)
            .ok_or(CalibError::Degenerate {
                what: "undistorted corners (the lens model cannot be inverted there)",
            })?;
    }
    calibrate_plane(&corners, square_mm)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample_dir() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../shared/data/calibration/opencv_samples_left")
    }

    fn sample_images() -> Option<Vec<PathBuf>> {
        let dir = sample_dir();
        let mut paths: Vec<PathBuf> = std::fs::read_dir(&dir)
            .ok()?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x == "jpg"))
            .collect();
        paths.sort();
        (!paths.is_empty()).then_some(paths)
    }

    /// Reads `name: !!opencv-matrix ... data: [ ... ]` from an OpenCV YAML file.
    fn yaml_matrix(text: &str, name: &str) -> Vec<f64> {
        let start = text.find(&format!("{name}:")).expect("matrix present");
        let rest = &text[start..];
        let open = rest.find('[').expect("data");
        let close = rest.find(']').expect("data end");
        rest[open + 1..close]
            .split(',')
            .map(|v| v.trim().parse().expect("number"))
            .collect()
    }

    #[test]
    fn opencv_left_samples_match_the_reference_intrinsics() {
        let Some(paths) = sample_images() else {
            println!("skipped: no shared data");
            return;
        };
        let text =
            std::fs::read_to_string(sample_dir().join("left_intrinsics.yml")).expect("reference");
        let k = yaml_matrix(&text, "camera_matrix");
        let (fx, fy, cx, cy) = (k[0], k[4], k[2], k[5]);
        let report = calibrate_from_images(&paths, (9, 6), 25.0).expect("calibrates");
        let c = &report.calibration;
        println!(
            "opencv left: fx {:.2} (ref {fx:.2}), fy {:.2} (ref {fy:.2}), cx {:.2} (ref {cx:.2}), cy {:.2} (ref {cy:.2}), \
             distortion {:?}, rms {:.3} px, views used {}, skipped {:?}",
            c.fx_px,
            c.fy_px,
            c.cx_px,
            c.cy_px,
            c.distortion,
            c.rms_px,
            c.views_used,
            report.skipped
        );
        for v in &report.views {
            println!("  {}: {:.3} px", v.path.display(), v.rms_px);
        }
        assert!((c.fx_px / fx - 1.0).abs() < 0.01, "fx {} vs {fx}", c.fx_px);
        assert!((c.fy_px / fy - 1.0).abs() < 0.01, "fy {} vs {fy}", c.fy_px);
        assert!((c.cx_px - cx).abs() < 5.0, "cx {} vs {cx}", c.cx_px);
        assert!((c.cy_px - cy).abs() < 5.0, "cy {} vs {cy}", c.cy_px);
        assert!(c.views_used >= 10);
        assert!(c.mm_per_px.is_some_and(|s| s > 0.0));
    }

    /// Reads `name="value"` from the first `<intrinsic .../>` element after `serial="cam"`.
    fn qca_attribute(text: &str, cam: &str, name: &str) -> f64 {
        let camera = text
            .find(&format!("serial=\"{cam}\""))
            .expect("camera present");
        let intrinsic = camera + text[camera..].find("<intrinsic").expect("intrinsics");
        let key = format!(" {name}=\"");
        let start = intrinsic + text[intrinsic..].find(&key).expect("attribute") + key.len();
        let end = start + text[start..].find('"').expect("closing quote");
        text[start..end].parse().expect("number")
    }

    #[test]
    fn pose2sim_photos_match_the_lab_focal_length() {
        // Real photos of a hand-held 4×7, 60 mm board, 1088×1920: the focal length must agree
        // with the lab's own (Qualisys) calibration of the same camera within 1 %. The
        // principal point is printed, not checked: over the four cameras OpenCV's calibration
        // of these photos gives cx 538–565 and cy 928–938 px against Qualisys' 513–540 and
        // 948–964 (shared/data/PROVENANCE.md); six views of a board held near the centre do
        // not pin it down to 5 px.
        let dir = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../shared/data/calibration/pose2sim_intrinsics");
        let Ok(entries) = std::fs::read_dir(dir.join("cam01")) else {
            println!("skipped: no shared data");
            return;
        };
        let mut paths: Vec<PathBuf> = entries
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x == "jpg"))
            .collect();
        paths.sort();
        let qca = std::fs::read_to_string(dir.join("Calib.qca.txt")).expect("reference");
        // Qualisys stores these in 1/64 pixel.
        let reference = |name| qca_attribute(&qca, "cam01", name) / 64.0;
        let (fx, fy) = (reference("focalLengthU"), reference("focalLengthV"));
        let (cx, cy) = (reference("centerPointU"), reference("centerPointV"));
        let report = calibrate_from_images(&paths, (4, 7), 60.0).expect("calibrates");
        let c = &report.calibration;
        let skipped: Vec<String> = report
            .skipped
            .iter()
            .map(|s| s.path.display().to_string())
            .collect();
        println!(
            "pose2sim cam01: fx {:.1} (ref {fx:.1}), fy {:.1} (ref {fy:.1}), cx {:.1} (ref {cx:.1}), cy {:.1} (ref {cy:.1}), \
             rms {:.3} px, views used {}, skipped {skipped:?}",
            c.fx_px, c.fy_px, c.cx_px, c.cy_px, c.rms_px, c.views_used
        );
        assert!((c.fx_px / fx - 1.0).abs() < 0.01, "fx {} vs {fx}", c.fx_px);
        assert!((c.fy_px / fy - 1.0).abs() < 0.01, "fy {} vs {fy}", c.fy_px);
        assert!(c.views_used >= 6, "{} views", c.views_used);
        assert!(c.rms_px < 0.5);
    }

    #[test]
    fn calibration_file_round_trips() {
        let calib = CameraCalibration {
            fx_px: 535.9,
            fy_px: 536.1,
            cx_px: 342.3,
            cy_px: 235.6,
            distortion: [-0.27, -0.04, 0.0018, -0.0003, 0.24],
            rms_px: 0.39,
            views_used: 13,
            image_size_px: [640, 480],
            inner_corners: [9, 6],
            square_mm: 25.0,
            mm_per_px: Some(0.5),
            plane_from_image: Some(Homography::new([
                [0.5, 0.0, -10.0],
                [0.0, 0.5, -20.0],
                [0.0, 0.0, 1.0],
            ])),
        };
        let dir = tempfile::tempdir().expect("temp dir");
        let path = dir.path().join("calib.json");
        calib.save(&path).expect("saved");
        let text = std::fs::read_to_string(&path).expect("written");
        for key in [
            "fx_px",
            "fy_px",
            "cx_px",
            "cy_px",
            "distortion",
            "rms_px",
            "views_used",
            "mm_per_px",
            "plane_from_image",
        ] {
            assert!(text.contains(key), "{key} missing from {text}");
        }
        assert_eq!(CameraCalibration::load(&path).expect("loaded"), calib);
    }

    #[test]
    fn too_few_views_names_the_skipped_images() {
        let dir = tempfile::tempdir().expect("temp dir");
        let mut paths = Vec::new();
        for i in 0..3 {
            let path = dir.path().join(format!("blank{i}.png"));
            image::GrayImage::from_pixel(64, 48, image::Luma([200]))
                .save(&path)
                .expect("saved");
            paths.push(path);
        }
        let err = calibrate_from_images(&paths, (9, 6), 25.0).expect_err("no board anywhere");
        assert!(matches!(
            err,
            CalibError::TooFewViews {
                usable: 0,
                needed: 3,
                ..
            }
        ));
        assert!(err.to_string().contains("blank1.png"), "{err}");
    }

    /// Renders the board seen by a distorting camera at `pose`: each pixel centre is
    /// undistorted by Newton's method (warm-started from its left neighbour), its `ss`×`ss`
    /// sub-samples through the local inverse Jacobian of the distortion.
    fn render_distorted(
        camera: &Intrinsics,
        pose: &BoardPose,
        cols: u32,
        rows: u32,
        square_mm: f64,
        ss: u32,
    ) -> image::GrayImage {
        use checkerboard::tests::board_shade;
        let rot = linalg::rotation_from_vector(pose.rotation_rad);
        let t = pose.translation_mm;
        // Ideal normalised image from board plane: [r1 r2 t].
        let g = Homography::new([
            [rot[0][0], rot[0][1], t[0]],
            [rot[1][0], rot[1][1], t[1]],
            [rot[2][0], rot[2][1], t[2]],
        ]);
        let board_from_ideal = g.inverse().expect("invertible");
        let (w, h) = (640u32, 480u32);
        let mut img = image::GrayImage::new(w, h);
        for v in 0..h {
            let yd = (f64::from(v) - camera.cy_px) / camera.fy_px;
            let mut guess = [(0.0 - camera.cx_px) / camera.fx_px, yd];
            for u in 0..w {
                let xd = (f64::from(u) - camera.cx_px) / camera.fx_px;
                // Newton from the previous pixel's solution.
                let mut q = guess;
                let jac = |q: [f64; 2]| {
                    let e = 1e-7;
                    let a = camera.distort_normalized(q[0] + e, q[1]);
                    let b = camera.distort_normalized(q[0] - e, q[1]);
                    let c = camera.distort_normalized(q[0], q[1] + e);
                    let d = camera.distort_normalized(q[0], q[1] - e);
                    [
                        [(a[0] - b[0]) / (2.0 * e), (c[0] - d[0]) / (2.0 * e)],
                        [(a[1] - b[1]) / (2.0 * e), (c[1] - d[1]) / (2.0 * e)],
                    ]
                };
                let inv = |j: [[f64; 2]; 2], r: [f64; 2]| {
                    let det = j[0][0] * j[1][1] - j[0][1] * j[1][0];
                    [
                        (j[1][1] * r[0] - j[0][1] * r[1]) / det,
                        (j[0][0] * r[1] - j[1][0] * r[0]) / det,
                    ]
                };
                for _ in 0..20 {
                    let d = camera.distort_normalized(q[0], q[1]);
                    let r = [d[0] - xd, d[1] - yd];
                    if r[0].abs() < 1e-13 && r[1].abs() < 1e-13 {
                        break;
                    }
                    let step = inv(jac(q), r);
                    q = [q[0] - step[0], q[1] - step[1]];
                }
                guess = q;
                let j = jac(q);
                let mut acc = 0.0;
                for sy in 0..ss {
                    for sx in 0..ss {
                        let du = (f64::from(sx) + 0.5) / f64::from(ss) - 0.5;
                        let dv = (f64::from(sy) + 0.5) / f64::from(ss) - 0.5;
                        let dq = inv(j, [du / camera.fx_px, dv / camera.fy_px]);
                        acc += board_from_ideal
                            .apply([q[0] + dq[0], q[1] + dq[1]])
                            .map_or(110.0, |p| board_shade(p, cols, rows, square_mm));
                    }
                }
                img.put_pixel(
                    u,
                    v,
                    image::Luma([(acc / f64::from(ss * ss)).round() as u8]),
                );
            }
        }
        img
    }

    #[test]
    fn rendered_views_through_a_distorting_lens_give_back_the_camera() {
        let camera = Intrinsics {
            fx_px: 610.0,
            fy_px: 600.0,
            cx_px: 325.0,
            cy_px: 236.0,
            distortion: [-0.22, 0.06, 0.0008, -0.0005, 0.0],
        };
        let rotations = [
            [0.25, 0.3, 0.05],
            [-0.3, 0.2, -0.1],
            [0.1, -0.35, 0.15],
            [-0.25, -0.3, -0.05],
            [0.35, -0.1, 0.25],
            [0.0, 0.1, -0.3],
        ];
        let dir = tempfile::tempdir().expect("temp dir");
        let mut paths = Vec::new();
        for (i, r) in rotations.iter().enumerate() {
            // Board centre roughly on the optical axis, 480–560 mm away.
            let rot = linalg::rotation_from_vector(*r);
            let centre = linalg::mul3_vec(&rot, [100.0, 62.5, 0.0]);
            let z = 480.0 + 16.0 * i as f64;
            let shift = [-40.0 + 16.0 * i as f64, 25.0 - 10.0 * i as f64];
            let pose = BoardPose {
                rotation_rad: *r,
                translation_mm: [shift[0] - centre[0], shift[1] - centre[1], z - centre[2]],
                rms_px: 0.0,
            };
            let img = render_distorted(&camera, &pose, 9, 6, 25.0, 2);
            let path = dir.path().join(format!("view{i}.png"));
            img.save(&path).expect("saved");
            paths.push(path);
        }
        // The walking plane: a board square to the optical axis, 520 mm away, centred on it.
        let plane_pose = BoardPose {
            rotation_rad: [0.0, 0.0, 0.0],
            translation_mm: [-100.0, -62.5, 520.0],
            rms_px: 0.0,
        };
        let plane_path = dir.path().join("walking_plane.png");
        render_distorted(&camera, &plane_pose, 9, 6, 25.0, 2)
            .save(&plane_path)
            .expect("saved");
        let setup = CalibrationSetup {
            plane_image: Some(plane_path.clone()),
            ..CalibrationSetup::new((9, 6), 25.0)
        };
        let report = calibrate_from_images_with(&paths, &setup, &mut crate::job::ignore_progress)
            .expect("calibrates");
        assert_eq!(report.plane_view.as_ref(), Some(&plane_path));
        // In undistorted pixels a square-on board at Z mm has Z / f mm per px.
        let expected = 520.0 / (camera.fx_px * camera.fy_px).sqrt();
        let mm_per_px = report.calibration.mm_per_px.expect("plane calibrated");
        println!("walking plane: {mm_per_px:.5} mm/px (expected {expected:.5})");
        assert!(
            (mm_per_px / expected - 1.0).abs() < 0.005,
            "{mm_per_px} vs {expected}"
        );
        let c = &report.calibration;
        println!(
            "rendered, distorted: fx {:.2} fy {:.2} cx {:.2} cy {:.2} distortion {:?} rms {:.3} px, {} views",
            c.fx_px, c.fy_px, c.cx_px, c.cy_px, c.distortion, c.rms_px, c.views_used
        );
        assert_eq!(c.views_used, rotations.len());
        assert!(c.rms_px < 0.1, "rms {}", c.rms_px);
        assert!(
            (c.fx_px / camera.fx_px - 1.0).abs() < 0.005
                && (c.fy_px / camera.fy_px - 1.0).abs() < 0.005
        );
        assert!((c.cx_px - camera.cx_px).abs() < 2.0 && (c.cy_px - camera.cy_px).abs() < 2.0);
        // What matters for measuring: undistortion agrees with the true lens where the boards
        // were seen (about x 170–470, y 150–330 px here). Outside that region k2 and k3 are
        // extrapolated and can be far off: the views must cover the part of the image used.
        let k = c.intrinsics();
        for &(u, v) in &[
            (170.0, 150.0),
            (470.0, 150.0),
            (320.0, 240.0),
            (170.0, 330.0),
            (470.0, 330.0),
        ] {
            let p = crate::geometry::ImagePoint::new(u, v);
            let a = k.undistort_point(p).expect("invertible");
            let b = camera.undistort_point(p).expect("invertible");
            // Both in their own ideal pixels; compare as normalised directions times fx.
            let da = ((a.x - k.cx_px) / k.fx_px, (a.y - k.cy_px) / k.fy_px);
            let db = (
                (b.x - camera.cx_px) / camera.fx_px,
                (b.y - camera.cy_px) / camera.fy_px,
            );
            let err_px = camera.fx_px * (da.0 - db.0).hypot(da.1 - db.1);
            println!("  ray through ({u}, {v}) off by {err_px:.3} px");
            assert!(err_px < 1.0, "ray through ({u}, {v}) off by {err_px} px");
        }
    }

    #[test]
    fn a_board_in_the_walking_plane_gives_its_scale() {
        // Fronto-parallel, 2.5 px per mm: 0.4 mm per px, board corner 0 at (150, 120).
        let hom = Homography::new([[2.5, 0.0, 150.0], [0.0, 2.5, 120.0], [0.0, 0.0, 1.0]]);
        let img = checkerboard::tests::render_board(640, 480, 9, 6, 20.0, &hom, 4);
        let dir = tempfile::tempdir().expect("temp dir");
        let path = dir.path().join("calib.png");
        img.save(&path).expect("saved");
        let plane = calibrate_plane_from_image(&path, (9, 6), 20.0, None).expect("calibrates");
        println!(
            "walking plane: {:.5} mm/px, rms {:.3} px",
            plane.mm_per_px, plane.rms_px
        );
        assert!(
            (plane.mm_per_px - 0.4).abs() < 0.4e-3,
            "{}",
            plane.mm_per_px
        );
        let corner = plane
            .plane_from_image
            .apply([150.0 + 2.5 * 160.0, 120.0 + 2.5 * 100.0])
            .expect("finite");
        assert!(
            (corner[0] - 160.0).abs() < 0.05 && (corner[1] - 100.0).abs() < 0.05,
            "{corner:?}"
        );
    }

    #[test]
    fn undistorting_a_frame_straightens_the_board() {
        // A board filling much of a frame seen through strong barrel distortion: its corners
        // fit a homography only after the frame is undistorted.
        let camera = Intrinsics {
            fx_px: 600.0,
            fy_px: 600.0,
            cx_px: 320.0,
            cy_px: 240.0,
            distortion: [-0.3, 0.08, 0.0, 0.0, 0.0],
        };
        let r = [0.15, -0.2, 0.05];
        let rot = linalg::rotation_from_vector(r);
        let centre = linalg::mul3_vec(&rot, [100.0, 62.5, 0.0]);
        let pose = BoardPose {
            rotation_rad: r,
            translation_mm: [-centre[0], -centre[1], 340.0 - centre[2]],
            rms_px: 0.0,
        };
        let distorted = render_distorted(&camera, &pose, 9, 6, 25.0, 4);
        let straight = undistort_image(&distorted, &camera);
        let params = DetectParams::default();
        let bent = find_checkerboard(&distorted, (9, 6), &params).expect("board found");
        let fixed = find_checkerboard(&straight, (9, 6), &params).expect("board found");
        let bent_rms = calibrate_plane(&bent, 25.0).expect("fits").rms_px;
        let fixed_rms = calibrate_plane(&fixed, 25.0).expect("fits").rms_px;
        let moved = BoardCorners {
            cols: 9,
            rows: 6,
            corners: camera.undistort_points(&bent.corners).expect("invertible"),
        };
        let moved_rms = calibrate_plane(&moved, 25.0).expect("fits").rms_px;
        println!(
            "homography residual: distorted {bent_rms:.3} px, undistorted frame {fixed_rms:.3} px, \
             undistorted corners {moved_rms:.3} px"
        );
        assert!(bent_rms > 1.0, "{bent_rms}");
        // The undistorted frame is resampled (bilinear, 8 bits), its corners a little less sharp.
        assert!(fixed_rms < 0.15, "{fixed_rms}");
        assert!(moved_rms < 0.1, "{moved_rms}");
        // Undistorting the corners agrees with undistorting the frame.
        for (a, b) in moved.corners.iter().zip(&fixed.corners) {
            assert!((a.x - b.x).hypot(a.y - b.y) < 0.3, "{a:?} vs {b:?}");
        }
    }
}
