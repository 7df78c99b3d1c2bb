//! Fuzzes the C3D reader: any bytes must give `Ok` or `Err`, never a panic, a hang or an
//! allocation out of proportion to the input.
//!
//! The reader's source is included directly (it depends only on `std` and `thiserror`), so
//! the fuzz build does not compile the engine's video dependencies.

#![no_main]

#[allow(dead_code)]
#[path = "../../src/io/c3d.rs"]
mod c3d;

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    if let Ok(file) = c3d::C3dFile::from_bytes(data) {
        // Touch the accessors too.
        let _ = file.point(0, 0);
        let _ = file.trajectory(0);
        let _ = file.analog_channel(0);
        let _ = file.subject_prefixes();
        let _ = file.point_index("RKNE");
    }
});
