//! Reading and writing files: session files and the CSV outputs.

pub mod results;
pub mod session;
