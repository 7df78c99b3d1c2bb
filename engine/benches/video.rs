//! Video decoding benchmarks (to be written with the video module).
fn main() {}
