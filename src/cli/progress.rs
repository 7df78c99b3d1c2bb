//! Progress on stderr: a bar with frames per second and time left while a job runs, and one
//! summary line when it ends (also when stderr is not a terminal, where the bar is hidden).

use std::ops::ControlFlow;
use std::time::{Duration, Instant};

use indicatif::{ProgressBar, ProgressStyle};
use sagitta_engine::job::Progress;

/// A progress bar for one trial.
pub struct FrameBar {
    bar: ProgressBar,
    started: Instant,
    label: String,
}

impl FrameBar {
    /// A bar labelled `label` for `total` frames.
    pub fn new(label: &str, total: u64) -> Self {
        let bar = ProgressBar::new(total);
        let style = ProgressStyle::with_template(
            "{prefix} [{bar:30}] {pos}/{len} frames  {per_sec}  ETA {eta}",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar())
        .progress_chars("=> ");
        bar.set_style(style);
        bar.set_prefix(label.to_string());
        bar.enable_steady_tick(Duration::from_millis(200));
        Self {
            bar,
            started: Instant::now(),
            label: label.to_string(),
        }
    }

    /// The callback engine loops report to; never cancels.
    pub fn update(&self, progress: Progress) -> ControlFlow<()> {
        self.bar.set_position(progress.done);
        ControlFlow::Continue(())
    }

    /// Clears the bar and prints a summary line.
    pub fn finish(self, frames: usize) {
        self.bar.finish_and_clear();
        let elapsed_s = self.started.elapsed().as_secs_f64();
        let rate = if elapsed_s > 0.0 {
            frames as f64 / elapsed_s
        } else {
            0.0
        };
        eprintln!(
            "{}: {frames} frames in {elapsed_s:.2} s ({rate:.1} frames/s)",
            self.label
        );
    }

    /// Clears the bar without a summary (the job failed).
    pub fn abandon(self) {
        self.bar.finish_and_clear();
    }
}
