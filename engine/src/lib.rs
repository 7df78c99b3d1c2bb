//! # sagitta_engine
//!
//! The measurement engine of Sagitta: everything that turns a side-view video of a walking
//! subject into sagittal joint angles, with no user interface.
//! The GUI and the command line of the `sagitta` package are thin shells over it.
//!
//! Entry points:
//! - [`video::open`] opens a video file or a folder of numbered images as a [`video::FrameSource`].
//! - [`io::session::Session`] reads and writes `*.sagitta.json` session files.
//! - [`kinematics`] holds the protocols, their landmarks and the spec's angle formulas.
//! - [`pipeline`] measures one trial of a session; [`tracking::track_trial`] is its core.
//! - [`job::Progress`] is what long loops report to their caller, who may cancel them.

pub mod calibration;
pub mod compare;
pub mod edit;
pub mod geometry;
pub mod hybrid;
pub mod io;
pub mod job;
pub mod kinematics;
pub mod pipeline;
pub mod report;
pub mod segmentation;
pub mod synth;
pub mod tracking;
pub mod video;
