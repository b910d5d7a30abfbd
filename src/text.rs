//! The text of messages: numbers shown short, and names read from files
//! checked to be file names (they name output directories).

/// A number as a message shows it: Rust's shortest round-trip form, in
/// exponent notation where that is long (1e300, not 301 digits; 1e-7, not
/// 0.0000001).
pub fn short_number(v: f64) -> String {
    if v.is_finite() && v != 0.0 && (v.abs() >= 1e16 || v.abs() < 1e-5) {
        format!("{v:e}")
    } else {
        v.to_string()
    }
}

/// A name from a file that becomes an output directory or file (a
/// scene's or an experiment's `name`): 1 to 64 letters, digits, `_`, `-`
/// and `.`, not starting with `.` — a file name, never a path.
pub fn check_file_name(name: &str) -> Result<(), String> {
    let ok = !name.is_empty()
        && name.len() <= 64
        && !name.starts_with('.')
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.'));
    if ok {
        Ok(())
    } else {
        Err(format!(
            "\"{}\" is not allowed: a file name of 1 to 64 letters, digits, '_', '-' and '.', not starting with '.' (it names the output directory)",
            short_text(name, 40)
        ))
    }
}

/// `text` cut to `max` characters for a message, an ellipsis marking the cut.
pub fn short_text(text: &str, max: usize) -> String {
    if text.chars().count() > max {
        format!("{}…", text.chars().take(max).collect::<String>())
    } else {
        text.to_string()
    }
}
