//! Reading and writing files: session files and the CSV outputs.

pub mod c3d;
pub mod session;
