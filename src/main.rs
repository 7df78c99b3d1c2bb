//! `sagitta`: the desktop application with no arguments, headless subcommands otherwise.

#[cfg(feature = "gui")]
mod app;
mod cli;

use std::process::ExitCode;

use clap::Parser as _;

fn main() -> ExitCode {
    let args = cli::Cli::parse();
    match args.command {
        Some(command) => match cli::run(command) {
            Ok(()) => ExitCode::SUCCESS,
            Err(e) => {
                // One line: the whole chain of causes, outermost first.
                eprintln!("Error: {e:#}");
                ExitCode::FAILURE
            }
        },
        None => run_gui(),
    }
}

#[cfg(feature = "gui")]
fn run_gui() -> ExitCode {
    match app::run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("Error: cannot open the window: {e:#}");
            ExitCode::FAILURE
        }
    }
}

#[cfg(not(feature = "gui"))]
fn run_gui() -> ExitCode {
    eprintln!("Error: this build of sagitta has no GUI (built without the `gui` feature); see `sagitta --help`");
    ExitCode::FAILURE
}
