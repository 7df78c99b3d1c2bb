//! `sagitta report SESSION --results DIR --out report.pdf`.

use anyhow::{bail, Context as _};
use sagitta_engine::report::normative::SpeedClass;
use sagitta_engine::report::{load_report_input, write_report, ReportOptions};

use super::ReportArgs;

/// Reads the session and its results, lays out the report and writes the PDF atomically.
///
/// # Errors
/// An unreadable session or results folder, an unknown speed class, an unwritable output.
pub fn report(args: &ReportArgs) -> anyhow::Result<()> {
    let speed_class = match &args.speed_class {
        Some(text) => match SpeedClass::parse(text) {
            Some(c) => Some(c),
            None => bail!(
                "unknown speed class {text:?}; expected very-slow, slow, free, fast or very-fast"
            ),
        },
        None => None,
    };
    let mut options = ReportOptions {
        pseudonymise: args.pseudonymise,
        pseudonym: args.pseudonym.clone(),
        speed_class,
        session_date: args.date.clone(),
        ..ReportOptions::default()
    };
    if let Some(lab) = &args.lab {
        options.lab_name.clone_from(lab);
    }
    let input = load_report_input(&args.session, &args.results).with_context(|| {
        format!(
            "cannot read the results in {} for {}",
            args.results.display(),
            args.session.display()
        )
    })?;
    write_report(&input, &options, &args.out)
        .with_context(|| format!("cannot write the report {}", args.out.display()))?;
    eprintln!("wrote {}", args.out.display());
    Ok(())
}
