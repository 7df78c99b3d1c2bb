//! Tracking benchmarks (filled in below).
fn main() {}
