//! `sagitta export SESSION --results DIR --out OUTDIR [--format csv,xlsx,c3d,session] [--overlay]`.

use std::path::Path;

use anyhow::{bail, Context as _};
use sagitta_engine::io::export::{write_c3d, write_cycles_csv, write_xlsx};
use sagitta_engine::io::results::write_angles_csv;
use sagitta_engine::report::load_report_input;

use super::ExportArgs;

/// The formats `--format` accepts.
const FORMATS: [&str; 4] = ["csv", "xlsx", "c3d", "session"];

/// A file name made of a trial name: characters other than letters, digits, `-`, `_` and
/// `.` become `_`.
pub(super) fn file_stem(name: &str) -> String {
    name.chars()
        .map(|c| {
            if c.is_alphanumeric() || "-_.".contains(c) {
                c
            } else {
                '_'
            }
        })
        .collect()
}

/// Writes the asked formats of every trial with results into `--out`.
///
/// # Errors
/// An unknown format, an unreadable session or results folder, an unwritable output.
pub fn export(args: &ExportArgs) -> anyhow::Result<()> {
    let formats: Vec<String> = args
        .format
        .split(',')
        .map(|f| f.trim().to_ascii_lowercase())
        .filter(|f| !f.is_empty())
        .collect();
    for f in &formats {
        if !FORMATS.contains(&f.as_str()) {
            bail!(
                "unknown export format {f:?}; expected a comma-separated list of {}",
                FORMATS.join(", ")
            );
        }
    }
    let wants = |f: &str| formats.iter().any(|g| g == f);
    let input = load_report_input(&args.session, &args.results).with_context(|| {
        format!(
            "cannot read the results in {} for {}",
            args.results.display(),
            args.session.display()
        )
    })?;
    for w in &input.warnings {
        eprintln!("note: {w}");
    }
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot create the output folder {}", args.out.display()))?;
    let out = |name: String| args.out.join(name);
    let mut written = Vec::new();
    for t in &input.trials {
        let stem = file_stem(&t.trial.name);
        if wants("csv") {
            let path = out(format!("{stem}_frames.csv"));
            write_angles_csv(&path, t.trial.protocol, &t.rows)
                .with_context(|| format!("cannot write {}", path.display()))?;
            written.push(path);
            let path = out(format!("{stem}_cycles.csv"));
            write_cycles_csv(t, &path)?;
            written.push(path);
        }
        if wants("c3d") {
            let path = out(format!("{stem}_angles.c3d"));
            write_c3d(t, &path)?;
            written.push(path);
        }
    }
    let session_stem = args
        .session
        .file_name()
        .and_then(|n| n.to_str())
        .map_or("session", |n| {
            n.trim_end_matches(".json").trim_end_matches(".sagitta")
        })
        .to_string();
    if wants("xlsx") {
        let path = out(format!("{}.xlsx", file_stem(&session_stem)));
        write_xlsx(&input, &path)?;
        written.push(path);
    }
    if wants("session") {
        let name = args
            .session
            .file_name()
            .map_or_else(|| "session.sagitta.json".into(), |n| n.to_os_string());
        let path = args.out.join(name);
        if !same_file(&args.session, &path) {
            std::fs::copy(&args.session, &path).with_context(|| {
                format!(
                    "cannot copy the session {} to {}",
                    args.session.display(),
                    path.display()
                )
            })?;
        }
        written.push(path);
    }
    if args.overlay {
        written.extend(super::overlay::write_overlays(
            &args.session,
            &args.results,
            &args.out,
        )?);
    }
    for p in &written {
        eprintln!("wrote {}", p.display());
    }
    Ok(())
}

fn same_file(a: &Path, b: &Path) -> bool {
    match (a.canonicalize(), b.canonicalize()) {
        (Ok(a), Ok(b)) => a == b,
        _ => false,
    }
}
