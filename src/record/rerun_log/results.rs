//! Run-level results shared by both recordings: the Poincaré plane and the
//! summary text.

use super::columns::colour;
use super::{log_error, RecordError};
use crate::analysis::PoincareMap;
use rerun::{Color, RecordingStream};

/// The 3-D run's observed cycle-to-cycle iterates `(v(kT), v((k+1)T))`, m/s.
pub(super) struct Poincare3d<'a> {
    /// The pairs.
    pub points: &'a [(f64, f64)],
}

fn mm_s(p: &(f64, f64)) -> [f32; 2] {
    [(p.0 * 1e3) as f32, (p.1 * 1e3) as f32]
}

/// Log the Poincaré plane (static, mm/s on both axes):
/// `poincare/rom/offset_<k>` the sampled points of the ROM's k-th map,
/// `poincare/3d/offset_<k>` those of the 3-D engine's own map,
/// `poincare/3d_iterates` the 3-D run's cycle-to-cycle iterates from rest,
/// `poincare/diagonal` the line X = P\[X\] across all of them (its
/// crossings with a map are fixed points).
pub(super) fn log_poincare(
    rec: &RecordingStream,
    rom_maps: &[PoincareMap],
    engine_maps: &[PoincareMap],
    observed: Option<Poincare3d<'_>>,
) -> Result<(), RecordError> {
    let mut all: Vec<(f64, f64)> = Vec::new();
    // The section at τ = 0 in the engine's colour, the shifted ones lighter.
    let families = [
        ("rom", rom_maps, colour::ROM, [250, 200, 120]),
        ("3d", engine_maps, colour::ENGINE, [140, 160, 220]),
    ];
    for (name, maps, first, shifted) in families {
        for (k, m) in maps.iter().enumerate() {
            all.extend(&m.points);
            let c = if k == 0 { first } else { shifted };
            rec.log_static(
                format!("poincare/{name}/offset_{k}"),
                &rerun::Points2D::new(m.points.iter().map(mm_s))
                    .with_colors([Color::from_rgb(c[0], c[1], c[2])])
                    .with_radii([rerun::Radius::new_ui_points(3.0)]),
            )
            .map_err(log_error)?;
        }
    }
    if let Some(o) = observed.filter(|o| !o.points.is_empty()) {
        all.extend(o.points);
        let c = [20, 20, 20];
        rec.log_static(
            "poincare/3d_iterates",
            &rerun::Points2D::new(o.points.iter().map(mm_s))
                .with_colors([Color::from_rgb(c[0], c[1], c[2])])
                .with_radii([rerun::Radius::new_ui_points(4.0)]),
        )
        .map_err(log_error)?;
    }
    let lo = all
        .iter()
        .map(|p| p.0.min(p.1))
        .fold(f64::INFINITY, f64::min);
    let hi = all
        .iter()
        .map(|p| p.0.max(p.1))
        .fold(f64::NEG_INFINITY, f64::max);
    if lo < hi {
        rec.log_static(
            "poincare/diagonal",
            &rerun::LineStrips2D::new([[mm_s(&(lo, lo)), mm_s(&(hi, hi))]])
                .with_colors([Color::from_rgb(128, 128, 128)]),
        )
        .map_err(log_error)?;
    }
    Ok(())
}

/// Log the summary (Markdown) at `summary`.
pub(super) fn log_summary_text(rec: &RecordingStream, markdown: &str) -> Result<(), RecordError> {
    rec.log_static("summary", &rerun::TextDocument::from_markdown(markdown))
        .map_err(log_error)
}
