//! The headless command line: argument parsing and one module per subcommand.
//!
//! Every subcommand prints progress to stderr and returns an error that `main` prints on one
//! line before exiting non-zero.

mod calibrate;
mod export;
mod mb_angles;
mod overlay;
mod probe;
mod progress;
mod report;
mod run;

use std::path::PathBuf;

/// Markerless sagittal gait analysis from one side-view camera.
///
/// Without a subcommand, opens the desktop application.
#[derive(Debug, clap::Parser)]
#[command(name = "sagitta", version, about)]
pub struct Cli {
    /// What to do; the GUI opens when none is given.
    #[command(subcommand)]
    pub command: Option<Command>,
}

/// The headless subcommands.
#[derive(Debug, clap::Subcommand)]
pub enum Command {
    /// Measure every trial of a session (or one) and write the result tables.
    Run(RunArgs),
    /// Calibrate the camera from checkerboard photos and write `calib.json`.
    Calibrate(CalibrateArgs),
    /// Write the clinical report (PDF) from a session and the results of `sagitta run`.
    Report(ReportArgs),
    /// Sagittal angles from a marker-based C3D trial, as a reference CSV.
    MbAngles(MbAnglesArgs),
    /// Export the results of `sagitta run` as CSV, XLSX, C3D, the session file and overlay
    /// videos.
    Export(ExportArgs),
    /// Print a video's frame count, rate, size, codec and whether its frame rate varies.
    Probe(ProbeArgs),
}

/// Arguments of `sagitta run`.
#[derive(Debug, clap::Args)]
pub struct RunArgs {
    /// The session file (`*.sagitta.json`).
    pub session: PathBuf,
    /// Folder for the results: `DIR/<trial>/angles.csv`, `tracking.csv`, `events.json` and,
    /// with a reference, `metrics.json`, `reference_angles.csv`; `DIR/metrics_summary.json`.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Only this trial.
    #[arg(long, value_name = "NAME")]
    pub trial: Option<String>,
    /// Cutoff of the zero-lag Butterworth filter (2nd order, two passes) applied to both
    /// systems before comparing with a reference, Hz.
    #[arg(long, value_name = "HZ", default_value_t = 6.0)]
    pub filter_hz: f64,
    /// Compare with the reference unfiltered.
    #[arg(long, conflicts_with = "filter_hz")]
    pub no_filter: bool,
}

/// Arguments of `sagitta calibrate`.
#[derive(Debug, clap::Args)]
pub struct CalibrateArgs {
    /// Photos (or video frames saved as images) of the board, at least three views.
    #[arg(required = true)]
    pub images: Vec<PathBuf>,
    /// Inner corners of the board, COLUMNSxROWS (e.g. 9x6).
    #[arg(long, value_name = "COLSxROWS", value_parser = parse_corners)]
    pub inner_corners: (u32, u32),
    /// Side of one square, millimetres.
    #[arg(long)]
    pub square_mm: f64,
    /// The view whose board lies in the walking plane (default: the first image).
    #[arg(long, value_name = "IMAGE")]
    pub plane_image: Option<PathBuf>,
    /// Where to write the calibration.
    #[arg(long, value_name = "FILE")]
    pub out: PathBuf,
}

fn parse_corners(text: &str) -> Result<(u32, u32), String> {
    let (c, r) = text
        .split_once(['x', 'X'])
        .ok_or_else(|| format!("expected COLUMNSxROWS such as 9x6, got {text:?}"))?;
    let parse = |v: &str| {
        v.trim()
            .parse::<u32>()
            .map_err(|_| format!("expected COLUMNSxROWS such as 9x6, got {text:?}"))
    };
    Ok((parse(c)?, parse(r)?))
}

/// Arguments of `sagitta report`.
#[derive(Debug, clap::Args)]
pub struct ReportArgs {
    /// The session file (`*.sagitta.json`).
    pub session: PathBuf,
    /// The `--out` folder of `sagitta run` (`<trial>/angles.csv`, `metrics.json`).
    #[arg(long, value_name = "DIR")]
    pub results: PathBuf,
    /// Where to write the PDF.
    #[arg(long, value_name = "FILE")]
    pub out: PathBuf,
    /// Laboratory name for the header (default: "Gait laboratory").
    #[arg(long, value_name = "NAME")]
    pub lab: Option<String>,
    /// Leave the subject's ID and notes out of the file.
    #[arg(long)]
    pub pseudonymise: bool,
    /// Name to print instead of the ID when pseudonymising.
    #[arg(long, requires = "pseudonymise")]
    pub pseudonym: Option<String>,
    /// Normative speed class: very-slow, slow, free, fast, very-fast (default: from the
    /// subject's walking speed when known, else free).
    #[arg(long, value_name = "CLASS")]
    pub speed_class: Option<String>,
    /// Session date for the header (default: the session file's date).
    #[arg(long, value_name = "DATE")]
    pub date: Option<String>,
}

/// Arguments of `sagitta export`.
#[derive(Debug, clap::Args)]
pub struct ExportArgs {
    /// The session file (`*.sagitta.json`).
    pub session: PathBuf,
    /// The `--out` folder of `sagitta run`.
    #[arg(long, value_name = "DIR")]
    pub results: PathBuf,
    /// Folder to write into: `<trial>_frames.csv` (per frame), `<trial>_cycles.csv` (101
    /// points per cycle), `<session>.xlsx`, `<trial>_angles.c3d`, a copy of the session file.
    #[arg(long, value_name = "OUTDIR")]
    pub out: PathBuf,
    /// Comma-separated formats: csv, xlsx, c3d, session.
    #[arg(long, value_name = "LIST", default_value = "csv,xlsx,c3d,session")]
    pub format: String,
    /// Also write `<trial>_overlay.mp4`: the video with the tracked patches and segment axes.
    #[arg(long)]
    pub overlay: bool,
}

/// Arguments of `sagitta mb-angles`.
#[derive(Debug, clap::Args)]
pub struct MbAnglesArgs {
    /// The marker-based trial.
    pub c3d: PathBuf,
    /// Protocol whose angles to compute: ankle-foot, knee, lower-limb.
    #[arg(long, value_parser = parse_protocol)]
    pub protocol: sagitta_engine::kinematics::Protocol,
    /// Leg in focus.
    #[arg(long, value_parser = parse_side)]
    pub side: sagitta_engine::io::session::Side,
    /// Landmark → marker map (JSON), e.g. {"GT": "RTHI", "PSIS": ["RPSI", "SACR"]}; default: the
    /// preset (Plug-in Gait / CGM, Davis, Helen Hayes) that fits the file.
    #[arg(long, value_name = "MAP.json")]
    pub markers: Option<PathBuf>,
    /// Use the file's own model angles (e.g. RKneeAngles, sagittal component) instead of markers.
    #[arg(long)]
    pub model_angles: bool,
    /// Zero-lag Butterworth filter cut-off, Hz (2nd order, two passes); none by default.
    #[arg(long, value_name = "HZ")]
    pub filter_hz: Option<f64>,
    /// Where to write the CSV (`time_s` then the protocol's angle columns).
    #[arg(long, value_name = "FILE")]
    pub out: PathBuf,
}

fn parse_protocol(text: &str) -> Result<sagitta_engine::kinematics::Protocol, String> {
    sagitta_engine::kinematics::Protocol::parse(text).ok_or_else(|| {
        format!("unknown protocol {text:?}; expected ankle-foot, knee, lower-limb or hybrid")
    })
}

fn parse_side(text: &str) -> Result<sagitta_engine::io::session::Side, String> {
    sagitta_engine::io::session::Side::parse(text)
        .ok_or_else(|| format!("unknown side {text:?}; expected left or right"))
}

/// Arguments of `sagitta probe`.
#[derive(Debug, clap::Args)]
pub struct ProbeArgs {
    /// A video file or a folder of numbered images.
    pub video: PathBuf,
    /// Frame rate of an image folder.
    #[arg(long)]
    pub fps: Option<f64>,
    /// Also decode every frame, checking that each one decodes, and report the speed.
    #[arg(long)]
    pub decode: bool,
}

/// Runs a subcommand.
///
/// # Errors
/// Whatever stopped it, with context.
pub fn run(command: Command) -> anyhow::Result<()> {
    match command {
        Command::Run(args) => run::run(&args),
        Command::Calibrate(args) => calibrate::calibrate(&args),
        Command::MbAngles(args) => mb_angles::mb_angles(&args),
        Command::Export(args) => export::export(&args),
        Command::Report(args) => report::report(&args),
        Command::Probe(args) => probe::probe(&args),
    }
}
