//! Reading and writing files: session files, C3D marker data and the CSV outputs.

pub mod c3d;
pub mod export;
pub mod overlay;
pub mod results;
pub mod session;
