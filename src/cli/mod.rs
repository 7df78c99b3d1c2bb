//! The headless command line: argument parsing and one module per subcommand.
//!
//! Every subcommand prints progress to stderr and returns an error that `main` prints on one
//! line before exiting non-zero.

mod probe;
mod progress;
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
    /// Print a video's frame count, rate, size, codec and whether its frame rate varies.
    Probe(ProbeArgs),
}

/// Arguments of `sagitta run`.
#[derive(Debug, clap::Args)]
pub struct RunArgs {
    /// The session file (`*.sagitta.json`).
    pub session: PathBuf,
    /// Folder for the results: `DIR/<trial>/angles.csv`, `tracking.csv`.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Only this trial.
    #[arg(long, value_name = "NAME")]
    pub trial: Option<String>,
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
        Command::Probe(args) => probe::probe(&args),
    }
}
