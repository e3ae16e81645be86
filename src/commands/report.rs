//! `eodtune report FILE --out DIR`: redraw a saved result's report (docs/GUIDE.md §9).

use anyhow::Result;

use crate::cli::ReportArgs;
use crate::report::Document;

pub fn run(args: &ReportArgs) -> Result<()> {
    // A file that is missing or not a result document is a usage error (exit 2).
    let doc = match Document::load(&args.file) {
        Ok(d) => d,
        Err(e) => crate::bad_input!("report: {e}"),
    };
    crate::output::check_dir(&args.out, "--out")?;
    let path = doc.render(&args.out)?;
    println!("report: {} ({} result)", path.display(), doc.command());
    Ok(())
}
