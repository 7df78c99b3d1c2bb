//! `sagitta mb-angles FILE.c3d --protocol knee --side right [--markers MAP.json] --out mb.csv`.

use anyhow::Context as _;
use sagitta_engine::compare::filter::ButterworthParams;
use sagitta_engine::compare::marker_angles::{
    marker_angles_csv, AngleSource, MarkerAngleParams, MarkerMap,
};
use sagitta_engine::io::session::write_atomic;

use super::MbAnglesArgs;

/// Computes the angles and writes the reference CSV atomically.
///
/// # Errors
/// An unreadable C3D or marker map, markers the map names that the file lacks, an unwritable
/// output.
pub fn mb_angles(args: &MbAnglesArgs) -> anyhow::Result<()> {
    let markers = match &args.markers {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("cannot read the marker map {}", path.display()))?;
            Some(
                MarkerMap::from_json(&text)
                    .with_context(|| format!("invalid marker map {}", path.display()))?,
            )
        }
        None => None,
    };
    let params = MarkerAngleParams {
        protocol: args.protocol,
        side: args.side,
        source: if args.model_angles {
            AngleSource::Model
        } else {
            AngleSource::Markers
        },
        markers,
        filter: args
            .filter_hz
            .map(|cutoff_hz| ButterworthParams { cutoff_hz }),
    };
    let csv = marker_angles_csv(&args.c3d, &params)
        .with_context(|| format!("cannot compute angles from {}", args.c3d.display()))?;
    write_atomic(&args.out, csv.as_bytes())
        .with_context(|| format!("cannot write {}", args.out.display()))?;
    eprintln!(
        "wrote {} ({} rows)",
        args.out.display(),
        csv.lines().count().saturating_sub(1)
    );
    Ok(())
}
