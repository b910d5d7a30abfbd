//! `piezostep view FILE.rrd`: open a recording in the Rerun viewer.

use super::Failure;
use crate::record::rerun_log::RERUN_VERSION;
use std::path::Path;

/// The viewer executable (overridable for tests and unusual installs).
fn viewer() -> String {
    std::env::var("PIEZOSTEP_RERUN").unwrap_or_else(|_| "rerun".to_string())
}

pub(super) fn run(file: &Path) -> Result<(), Failure> {
    let input = |message: String| Failure { code: 2, message };
    if file.extension().and_then(|e| e.to_str()) != Some("rrd") {
        return Err(input(format!(
            "{}: not a recording: `view` opens .rrd files written by `piezostep run` or `rom`",
            file.display()
        )));
    }
    if !file.is_file() {
        return Err(input(format!("{}: no such recording", file.display())));
    }
    let exe = viewer();
    let status = std::process::Command::new(&exe)
        .arg(file)
        .status()
        .map_err(|e| Failure {
            code: 1,
            message: format!(
                "cannot start the Rerun viewer `{exe}`: {e} (install it with: pip install rerun-sdk=={RERUN_VERSION})"
            ),
        })?;
    if status.success() {
        Ok(())
    } else {
        Err(Failure {
            code: 1,
            message: format!("the Rerun viewer `{exe}` exited with {status}"),
        })
    }
}
