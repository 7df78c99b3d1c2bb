//! Every C3D file of `shared/data` against `shared/data/_derived/c3d_inventory.json`
//! (metadata written with ezc3d): rate, frame count, first frame, labels, units, analog
//! channels and events. Prints "skipped: no shared data" when the folder is absent.

use std::path::{Path, PathBuf};

use sagitta_engine::io::c3d::C3dFile;
use serde_json::Value;

fn shared_data() -> Option<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data");
    dir.join("_derived/c3d_inventory.json")
        .is_file()
        .then_some(dir)
}

fn c3d_files(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    let mut entries: Vec<_> = entries.flatten().map(|e| e.path()).collect();
    entries.sort();
    for path in entries {
        if path.is_dir() {
            c3d_files(&path, out);
        } else if path
            .extension()
            .is_some_and(|e| e.eq_ignore_ascii_case("c3d"))
        {
            out.push(path);
        }
    }
}

/// Files whose analog layout the inventory (ezc3d) got wrong, so its analog figures and marker
/// completeness come from misaligned frames. For each, the header's layout was checked by
/// hand: its data section ends exactly in the file's last 512-byte block, and trajectories read with
/// it are smooth (about 16 mm per frame), while ezc3d's layout gives jumps of metres.
const EZC3D_LAYOUT_MISREADS: &[(&str, &str)] = &[
    (
        "./c3d_org_samples/sample11/evart.c3d",
        "header: 17 analog samples per frame; ezc3d used ANALOG:RATE (960 Hz = 16)",
    ),
    (
        "./c3d_org_samples/sample28/dynamic.C3D",
        "header: 6 analog values per frame; ezc3d read none",
    ),
    (
        "./c3d_org_samples/sample28/standing.C3D",
        "header: 6 analog values per frame; ezc3d read none",
    ),
    (
        "./c3d_org_samples/sample28/type1.C3D",
        "header: 6 analog values per frame; ezc3d read none",
    ),
];

/// Checks one file against its inventory entry; returns the mismatches.
fn check(c3d: &C3dFile, inv: &Value, file_bytes: usize) -> Vec<String> {
    let mut bad = Vec::new();
    // The data section the header describes must end in the file's last two blocks.
    let end = c3d.data_section.end;
    if end > file_bytes || file_bytes - end >= 2 * 512 {
        bad.push(format!("data ends at byte {end} of {file_bytes}"));
    }
    let key = inv["file"].as_str().unwrap_or("");
    let misread = EZC3D_LAYOUT_MISREADS.iter().find(|(f, _)| *f == key);
    if let Some((_, why)) = misread {
        println!("{key}: analog and completeness not compared ({why})");
    }
    let num = |k: &str| inv[k].as_f64().unwrap_or(f64::NAN);
    if (c3d.point_rate_hz - num("point_rate_hz")).abs() > 1e-3 {
        bad.push(format!(
            "rate {} != {}",
            c3d.point_rate_hz,
            num("point_rate_hz")
        ));
    }
    if c3d.frame_count as f64 != num("n_frames") {
        bad.push(format!("frames {} != {}", c3d.frame_count, num("n_frames")));
    }
    if f64::from(c3d.first_frame) != num("first_frame") {
        bad.push(format!(
            "first frame {} != {}",
            c3d.first_frame,
            num("first_frame")
        ));
    }
    if c3d.point_count() as f64 != num("n_points") {
        bad.push(format!(
            "points {} != {}",
            c3d.point_count(),
            num("n_points")
        ));
    }
    let labels: Vec<&str> = inv["labels"]
        .as_array()
        .map(|a| a.iter().filter_map(Value::as_str).collect())
        .unwrap_or_default();
    let ours: Vec<&str> = c3d.labels.iter().map(String::as_str).collect();
    if ours != labels {
        bad.push(format!("labels differ: {ours:?} vs {labels:?}"));
    }
    let units = inv["point_units"].as_str().unwrap_or("");
    if c3d.point_units.as_deref().unwrap_or("") != units {
        bad.push(format!("units {:?} != {units:?}", c3d.point_units));
    }
    if misread.is_none() && (c3d.analog_rate_hz - num("analog_rate_hz")).abs() > 1e-3 {
        bad.push(format!(
            "analog rate {} != {}",
            c3d.analog_rate_hz,
            num("analog_rate_hz")
        ));
    }
    if misread.is_none() && c3d.analog_channel_count() as f64 != num("n_analog_channels") {
        bad.push(format!(
            "analog channels {} != {}",
            c3d.analog_channel_count(),
            num("n_analog_channels")
        ));
    }
    // Events: the inventory sorts them by time. Where the file stores EVENT:TIMES as a flat
    // list of (minutes, seconds) pairs, ezc3d pairs labels and times wrongly and lists the
    // extra values with empty labels; there only the times are compared.
    let mut want: Vec<(String, String, f64)> = inv["events"]
        .as_array()
        .map(|a| {
            a.iter()
                .map(|e| {
                    (
                        e[0].as_str().unwrap_or("").to_string(),
                        e[1].as_str().unwrap_or("").to_string(),
                        e[2].as_f64().unwrap_or(f64::NAN),
                    )
                })
                .collect()
        })
        .unwrap_or_default();
    let mut ours: Vec<(String, String, f64)> = c3d
        .events
        .iter()
        .map(|e| (e.context.clone(), e.label.clone(), e.time_s))
        .collect();
    let by_time = |a: &(String, String, f64), b: &(String, String, f64)| {
        a.2.total_cmp(&b.2)
            .then_with(|| (&a.0, &a.1).cmp(&(&b.0, &b.1)))
    };
    want.sort_by(by_time);
    ours.sort_by(by_time);
    let ezc3d_misread = want.iter().any(|e| e.0.is_empty() && e.1.is_empty());
    if ezc3d_misread {
        want.retain(|e| e.2 != 0.0);
        ours.retain(|e| e.2 != 0.0);
    }
    if want.len() != ours.len() {
        bad.push(format!("{} events != {}", ours.len(), want.len()));
    } else {
        for (o, w) in ours.iter().zip(&want) {
            let same_text = ezc3d_misread || (o.0 == w.0 && o.1 == w.1);
            if !same_text || (o.2 - w.2).abs() > 1e-3 {
                bad.push(format!("event {o:?} != {w:?}"));
            }
        }
    }
    // Marker completeness: the missing-marker flag must survive (c3dio lost it in float files).
    if let Some(fractions) = inv["pig_marker_valid_fraction"]
        .as_object()
        .filter(|_| misread.is_none())
    {
        for (name, want) in fractions {
            let Some(want) = want.as_f64() else { continue };
            let Some(i) = c3d.point_index(name) else {
                bad.push(format!("marker {name} not found"));
                continue;
            };
            let valid = c3d.trajectory(i).iter().filter(|p| p.is_some()).count();
            let fraction = valid as f64 / c3d.frame_count.max(1) as f64;
            if (fraction - want).abs() > 0.0015 {
                bad.push(format!("{name} valid fraction {fraction:.3} != {want}"));
            }
        }
    }
    bad
}

#[test]
fn every_shared_c3d_file_matches_the_inventory() {
    let Some(dir) = shared_data() else {
        println!("skipped: no shared data");
        return;
    };
    let text = std::fs::read_to_string(dir.join("_derived/c3d_inventory.json"))
        .expect("inventory readable");
    let inventory: Vec<Value> = serde_json::from_str(&text).expect("inventory is JSON");
    let mut files = Vec::new();
    c3d_files(&dir, &mut files);
    assert!(!files.is_empty());
    let mut loaded = 0;
    let mut failures = Vec::new();
    for path in &files {
        let rel = path.strip_prefix(&dir).expect("under dir");
        let key = format!("./{}", rel.display());
        let inv = inventory.iter().find(|e| e["file"].as_str() == Some(&key));
        match C3dFile::read(path) {
            Ok(c3d) => {
                let Some(inv) = inv else {
                    failures.push(format!("{key}: not in the inventory"));
                    continue;
                };
                let file_bytes = std::fs::metadata(path).map_or(0, |m| m.len() as usize);
                let bad = check(&c3d, inv, file_bytes);
                if bad.is_empty() {
                    loaded += 1;
                    for w in &c3d.warnings {
                        println!("{key}: warning: {w}");
                    }
                } else {
                    failures.push(format!("{key}: {}", bad.join("; ")));
                }
            }
            Err(e) => failures.push(format!("{key}: error: {e}")),
        }
    }
    println!(
        "{loaded} of {} C3D files load and match the inventory",
        files.len()
    );
    for f in &failures {
        println!("FAIL {f}");
    }
    assert!(
        failures.is_empty(),
        "{} files failed:\n{}",
        failures.len(),
        failures.join("\n")
    );
}

#[test]
fn every_prefix_of_a_small_real_file_errs_without_panic() {
    let Some(dir) = shared_data() else {
        println!("skipped: no shared data");
        return;
    };
    // A small real file (50 KB).
    let path = dir.join("btkdata/others/Analysis.c3d");
    let bytes = std::fs::read(&path).expect("readable");
    let full = C3dFile::from_bytes(&bytes).expect("loads");
    // Every prefix inside the header and parameter section, then every 7th byte after: each
    // either fails or (only when the cut is in trailing padding) gives the same data.
    let dense = 8 * 512;
    for len in (0..bytes.len()).filter(|&l| l < dense || l % 7 == 0) {
        if let Ok(c3d) = C3dFile::from_bytes(&bytes[..len]) {
            assert_eq!(
                c3d.points, full.points,
                "a {len}-byte prefix loads different points"
            );
            assert_eq!(
                c3d.analog, full.analog,
                "a {len}-byte prefix loads different analog"
            );
        }
    }
}

#[test]
fn random_corruptions_of_real_files_never_panic() {
    let Some(dir) = shared_data() else {
        println!("skipped: no shared data");
        return;
    };
    let mut files = Vec::new();
    c3d_files(&dir, &mut files);
    files.retain(|p| {
        std::fs::metadata(p)
            .map(|m| m.len() < 400_000)
            .unwrap_or(false)
    });
    // xorshift64*, seeded: repeatable.
    let mut state = 0x9E37_79B9_7F4A_7C15u64;
    let mut next = move || {
        state ^= state >> 12;
        state ^= state << 25;
        state ^= state >> 27;
        state.wrapping_mul(0x2545_F491_4F6C_DD1D)
    };
    for path in files.iter().take(12) {
        let original = std::fs::read(path).expect("readable");
        for _ in 0..40 {
            let mut bytes = original.clone();
            // Corrupt mostly the header and parameter blocks, where the structure lives.
            let region = if next() % 4 == 0 {
                bytes.len()
            } else {
                bytes.len().min(6 * 512)
            };
            for _ in 0..(1 + next() % 8) {
                let at = (next() as usize) % region.max(1);
                bytes[at] = next() as u8;
            }
            let _ = C3dFile::from_bytes(&bytes);
        }
    }
}
