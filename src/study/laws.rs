//! The friction laws side by side at one contact of a scene: the steady
//! sliding force against sliding velocity (the Stribeck curve), and the
//! quasi-static pre-sliding loop (force against displacement) — the data
//! and the figure `validate` writes beside each steady experiment.

use super::plot::{series_colour, write_line_figure, Line};
use super::StudyError;
use crate::plan::Plan;
use crate::rom::friction::{presliding_loop, FrictionLaw, LawKind};
use serde::Serialize;
use std::path::{Path, PathBuf};

/// Every law, in report order.
pub const LAWS: [LawKind; 5] = [
    LawKind::Coulomb,
    LawKind::Stribeck,
    LawKind::Dahl,
    LawKind::LuGre,
    LawKind::ElastoPlastic,
];

/// One law's curve.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct LawCurve {
    /// The law ("coulomb", "lugre", …).
    pub law: String,
    /// `(x, force)` pairs: x in m/s (sliding) or m (pre-sliding), the
    /// friction force opposing the motion in N.
    pub points: Vec<(f64, f64)>,
}

/// The laws' curves at one contact.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct LawCurves {
    /// The contact's Coulomb and static levels `F_c = μ_k N`, `F_s = μ_s N`, N.
    pub levels: (f64, f64),
    /// Bristle stiffness σ₀ the curves use, N/m.
    pub sigma0: f64,
    /// Stribeck velocity v_s the curves use, m/s.
    pub stribeck_velocity: f64,
    /// Steady sliding force against sliding velocity, per law.
    pub sliding: Vec<LawCurve>,
    /// Quasi-static pre-sliding loop, per law (amplitude 3 F_s/σ₀).
    pub presliding: Vec<LawCurve>,
}

/// The curves at the first contact of `plan`'s device as built, with the
/// scene's law parameters (or their defaults) for every law.
pub fn law_curves(plan: &Plan) -> LawCurves {
    let system = plan.device.built.mechanics.system();
    let c = &system.contacts[0];
    let (fc, fs) = c.levels();
    let base = plan.device.built.law.law;
    let vs = base.stribeck_velocity;
    let amplitude = 3.0 * fs / base.sigma0;
    let with = |kind| FrictionLaw { kind, ..base };
    let sliding = LAWS
        .iter()
        .map(|&kind| LawCurve {
            law: kind.name().into(),
            points: (-200..=200)
                .filter(|&k| k != 0)
                .map(|k| {
                    let v = 8.0 * vs * k as f64 / 200.0;
                    (v, -with(kind).sliding_force(fc, fs, v))
                })
                .collect(),
        })
        .collect();
    let presliding = LAWS
        .iter()
        .map(|&kind| LawCurve {
            law: kind.name().into(),
            points: presliding_loop(&with(kind), fc, fs, amplitude, 800),
        })
        .collect();
    LawCurves {
        levels: (fc, fs),
        sigma0: base.sigma0,
        stribeck_velocity: vs,
        sliding,
        presliding,
    }
}

/// Write `stem`.png/.svg: the two panels of `curves`.
pub fn write_law_figure(
    curves: &LawCurves,
    stem: &Path,
    title: &str,
) -> Result<Vec<PathBuf>, StudyError> {
    let lines = |set: &[LawCurve], scale: f64| -> Vec<Line> {
        set.iter()
            .enumerate()
            .map(|(k, c)| {
                let points = c
                    .points
                    .iter()
                    .map(|&(x, f)| (x * scale, f * 1e3))
                    .collect();
                (c.law.clone(), series_colour(k), points)
            })
            .collect()
    };
    let panels = [
        (
            "sliding velocity (mm/s)".to_string(),
            "steady friction force (mN)".to_string(),
            lines(&curves.sliding, 1e3),
        ),
        (
            "displacement (µm)".to_string(),
            "pre-sliding friction force (mN)".to_string(),
            lines(&curves.presliding, 1e6),
        ),
    ];
    write_line_figure(stem, title, &panels)
}
