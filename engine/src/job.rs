//! Progress reporting and cancellation for long engine loops.
//!
//! Engine loops take `&mut dyn FnMut(Progress) -> ControlFlow<()>`; returning
//! `ControlFlow::Break(())` cancels the loop, which then returns its module's `Cancelled`
//! error. The engine spawns no threads for this: the caller decides where the loop runs.

use std::ops::ControlFlow;

/// How far a long job has got.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Progress {
    /// Units of work done so far (usually frames).
    pub done: u64,
    /// Units of work in all, when known.
    pub total: Option<u64>,
}

/// The callback type engine loops report to; `Break` asks them to stop.
pub type ProgressFn<'a> = dyn FnMut(Progress) -> ControlFlow<()> + 'a;

/// A progress callback that never cancels and reports nowhere.
pub fn ignore_progress(_: Progress) -> ControlFlow<()> {
    ControlFlow::Continue(())
}
