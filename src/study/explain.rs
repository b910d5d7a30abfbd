//! Candidate explanations of one measured number (`piezostep explain`),
//! such as the stage's dual-mode oscillation: the lab suppressed ≈ 62 % of
//! the single-mode oscillation where the ideal rig suppresses ~100 %.
//!
//! Each candidate of the experiment's `[explain]` section is a set of
//! scene keys (an imperfection) scanned from its nominal value until the
//! reduced-order model, seen through the chosen chain, reproduces the
//! number: the *size* it needs. The report ranks the candidates by that
//! size over what a lab could plausibly have (a size that stops or reverses
//! the device ranks behind every one that keeps it moving forward: the lab
//! rig stepped), and gives for each:
//! - whether the device still moves forward in both modes at that size
//!   (the true mean velocity of the explained and the reference point);
//! - the spectrum of the measured velocity at the explained point, split
//!   into its power at the drive's odd harmonics, its even harmonics, and
//!   the rest (broadband). With φ = ½ an ideal pair of actuators is
//!   symmetric under a half-period shift, which leaves only even
//!   harmonics; anything that tells the two actuators apart (friction,
//!   load, gain, timing) brings back the odd ones; a symmetric change
//!   (tilt, equal coupling, equal tracking error) keeps them out; sensor
//!   noise and ADC levels are broadband. That split is the observable that
//!   tells the candidates apart;
//! - what a lab would measure to decide (from the file).
//!
//! Sizes are found on the ideal chain (the scene's estimator and sample
//! rate, a 32-bit ADC, no sensor noise) unless a candidate asks for the lab chain (the
//! measurement floor itself), so that each candidate explains the number
//! on its own; the lab chain's reading at that size is reported beside.

use crate::experiment::{set_args, Candidate, Chain, Experiment, Quantity};
use crate::job::JobError;
use crate::scene::{load_scene_rom, Scene, SceneError};
use rayon::prelude::*;
use serde::Serialize;
use std::path::{Path, PathBuf};

/// How the sizes are searched.
#[derive(Clone, Copy, Debug)]
pub struct ExplainOptions {
    /// Points of the first scan over each candidate's range.
    pub scan_points: usize,
    /// Bisections of the bracket the scan finds.
    pub refine: usize,
}

impl Default for ExplainOptions {
    fn default() -> Self {
        ExplainOptions {
            scan_points: 9,
            refine: 6,
        }
    }
}

/// Where the measured velocity's power sits, as fractions of its AC power.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Spectrum {
    /// At odd harmonics of the drive frequency (1f, 3f, …).
    pub odd_harmonics: f64,
    /// At even harmonics (2f, 4f, …).
    pub even_harmonics: f64,
    /// Everywhere else (noise, ADC levels, sub-harmonics of a long loop).
    pub broadband: f64,
}

/// One model evaluation at a condition.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Reading {
    /// The explained quantity as measured, SI.
    pub value: f64,
    /// True mean velocity, m/s.
    pub true_mean_velocity: f64,
    /// The measured velocity's spectrum.
    pub spectrum: Spectrum,
}

/// A candidate at the size it needs.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CandidateReport {
    /// Name.
    pub name: String,
    /// Family.
    pub family: String,
    /// Scene keys.
    pub keys: Vec<String>,
    /// Nominal value.
    pub nominal: f64,
    /// The value the keys need to reproduce the number (`None`: not
    /// reached within the range).
    pub size: Option<f64>,
    /// `|size − nominal| / plausible`: how implausible the size is (1 = as
    /// large as the plausible deviation).
    pub ratio: Option<f64>,
    /// The plausible deviation and what it rests on.
    pub plausible: f64,
    /// What `plausible` rests on.
    pub plausible_note: String,
    /// The chain the size was found through.
    pub chain: Chain,
    /// The scan: (key value, explained quantity), over the values the
    /// scene check accepts.
    pub scan: Vec<(f64, f64)>,
    /// Values of the range the scene check refused, each with the reason:
    /// the size is searched over the rest.
    pub refused: Vec<Refused>,
    /// At the size (or the range's end when not reached): the explained
    /// point through the candidate's chain.
    pub point: Reading,
    /// The same through the lab chain.
    pub point_lab_chain: Reading,
    /// The reference point through the candidate's chain.
    pub reference: Option<Reading>,
    /// The true mean velocity is positive at both points.
    pub forward_in_both: bool,
    /// What a lab would measure to decide.
    pub measure: String,
    /// Model evaluations spent.
    pub evaluations: usize,
}

/// A candidate's value that the scene check refused.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Refused {
    /// The key value.
    pub value: f64,
    /// The scene check's message.
    pub reason: String,
}

/// The whole explanation.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Explanation {
    /// Experiment name.
    pub experiment: String,
    /// The explained point's label.
    pub point: String,
    /// The explained quantity.
    pub quantity: &'static str,
    /// Its measured value and σ, SI.
    pub measured: [f64; 2],
    /// The reference point's label and its measured value, if any.
    pub reference: Option<(String, f64)>,
    /// The scene the candidates start from.
    pub scene: PathBuf,
    /// No candidate: the explained point through the ideal chain.
    pub baseline_ideal: Reading,
    /// No candidate: through the lab chain (the measurement floor).
    pub baseline_lab: Reading,
    /// The candidates: those that keep the device moving forward in both
    /// modes first, then by size over plausible size (not reached: last).
    pub candidates: Vec<CandidateReport>,
    /// Wall time, s.
    pub wall_time: f64,
}

/// What one candidate evaluation needs to know.
struct Setting<'a> {
    exp: &'a Experiment,
    scene: &'a Path,
    quantity: Quantity,
}

impl Setting<'_> {
    /// Run point `i` with `candidate` at `value` (none: nominal scene).
    fn read(
        &self,
        i: usize,
        candidate: Option<(&Candidate, f64)>,
        chain: Chain,
    ) -> Result<Reading, JobError> {
        let mut sets = self.exp.sets(i);
        if let Some((c, v)) = candidate {
            sets.extend(set_args(&c.set));
            sets.extend(c.keys.iter().map(|k| format!("{k}={v}")));
        }
        // Explain runs the reduced-order model only: the 3-D engine's
        // step bounds do not apply (a stack's frequency scaled past
        // 0.05/engine.dt is still a ROM the check accepts).
        let mut scene = load_scene_rom(self.scene, &sets)?;
        if chain == Chain::Ideal {
            ideal_chain(&mut scene);
        }
        scene.validate_rom(self.scene)?;
        let plan = crate::plan::Plan::resolve_steady(&scene, self.scene)?;
        let (metrics, measured) = crate::job::steady_measured(&plan)?;
        let run = measured.ok_or_else(|| {
            JobError::Engine(format!(
                "{}: no [instrument] section: explain reads the measured number",
                self.scene.display()
            ))
        })?;
        let value = match self.quantity {
            Quantity::MeanVelocity => run.summary.mean_velocity,
            Quantity::P2pVelocity => run.summary.p2p_velocity,
        };
        Ok(Reading {
            value,
            true_mean_velocity: metrics.mean_velocity,
            spectrum: spectrum(&run.series.t, &run.series.v, plan.period()),
        })
    }
}

/// The scene's chain without sensor noise and with the finest ADC the
/// schema allows (32 bits: 5 fm levels over the stage sensor's range).
fn ideal_chain(scene: &mut Scene) {
    if let Some(i) = &mut scene.instrument {
        if let Some(a) = &mut i.adc {
            a.bits = 32;
        }
        if let Some(s) = &mut i.sensor {
            s.noise = 0.0;
        }
    }
}

/// Split the AC power of `v` (uniform samples at times `t`) between the odd
/// and even harmonics of 1/`period` and the rest, over the longest whole
/// number of periods the record holds.
pub fn spectrum(t: &[f64], v: &[f64], period: f64) -> Spectrum {
    if t.len() < 4 {
        return Spectrum::default();
    }
    let dt = t[1] - t[0];
    let per_period = period / dt;
    let periods = ((v.len() as f64) / per_period).floor().max(1.0) as usize;
    let n = ((periods as f64 * per_period).round() as usize).min(v.len());
    let mean = v[..n].iter().sum::<f64>() / n as f64;
    let mut buf: Vec<rustfft::num_complex::Complex<f64>> = v[..n]
        .iter()
        .map(|x| rustfft::num_complex::Complex::new(x - mean, 0.0))
        .collect();
    rustfft::FftPlanner::new()
        .plan_fft_forward(n)
        .process(&mut buf);
    let (mut odd, mut even, mut rest) = (0.0, 0.0, 0.0);
    for (k, x) in buf.iter().enumerate().take(n / 2 + 1).skip(1) {
        let p = x.norm_sqr();
        match (k % periods, (k / periods) % 2) {
            (0, 1) => odd += p,
            (0, _) => even += p,
            _ => rest += p,
        }
    }
    let total = (odd + even + rest).max(f64::MIN_POSITIVE);
    Spectrum {
        odd_harmonics: odd / total,
        even_harmonics: even / total,
        broadband: rest / total,
    }
}

/// Size every candidate of `exp`'s `[explain]` section.
pub fn explain(exp: &Experiment, opts: &ExplainOptions) -> Result<Explanation, JobError> {
    let started = std::time::Instant::now();
    let spec = exp.file.explain.as_ref().ok_or_else(|| {
        JobError::Engine(format!(
            "{}: no [explain] section: name the point to explain and its [[explain.candidate]]s",
            exp.path.display()
        ))
    })?;
    let index = |label: &str| exp.file.points.iter().position(|p| p.label == label);
    let i = index(&spec.point).expect("checked on load");
    let datum = exp.file.points[i].measured.first().ok_or_else(|| {
        JobError::Engine(format!(
            "{}: explain.point has no measured scalar",
            exp.path.display()
        ))
    })?;
    let reference = spec.reference.as_deref().and_then(index);
    let scene = match (&exp.calibrated_path, spec.from_calibrated) {
        (Some(c), true) => c.clone(),
        _ => exp.scene_path.clone(),
    };
    let setting = Setting {
        exp,
        scene: &scene,
        quantity: datum.quantity,
    };
    let (baseline_ideal, baseline_lab) = rayon::join(
        || setting.read(i, None, Chain::Ideal),
        || setting.read(i, None, Chain::Lab),
    );
    let mut candidates = spec
        .candidates
        .iter()
        .map(|c| size_candidate(&setting, c, i, reference, datum.value, opts))
        .collect::<Result<Vec<_>, _>>()?;
    // A stepping stage moves forward in both modes: a size that reverses
    // it contradicts the lab however small it is.
    candidates.sort_by(|a, b| {
        let key = |c: &CandidateReport| (!c.forward_in_both, c.ratio.unwrap_or(f64::INFINITY));
        let (ka, kb) = (key(a), key(b));
        ka.0.cmp(&kb.0).then(ka.1.total_cmp(&kb.1))
    });
    Ok(Explanation {
        experiment: exp.file.name.clone(),
        point: spec.point.clone(),
        quantity: datum.quantity.name(),
        measured: [datum.value, datum.sigma],
        reference: reference.map(|r| {
            let p = &exp.file.points[r];
            (
                p.label.clone(),
                p.measured.first().map_or(f64::NAN, |d| d.value),
            )
        }),
        scene,
        baseline_ideal: baseline_ideal?,
        baseline_lab: baseline_lab?,
        candidates,
        wall_time: started.elapsed().as_secs_f64(),
    })
}

/// Scan `c`'s range, bisect the first crossing of `target`, and read the
/// points at the size found.
fn size_candidate(
    s: &Setting,
    c: &Candidate,
    i: usize,
    reference: Option<usize>,
    target: f64,
    opts: &ExplainOptions,
) -> Result<CandidateReport, JobError> {
    let named = |e: JobError| JobError::Engine(format!("candidate \"{}\": {e}", c.name));
    let [a, b] = c.range;
    let n = opts.scan_points.max(2);
    let xs: Vec<f64> = (0..n)
        .map(|k| a + (b - a) * k as f64 / (n - 1) as f64)
        .collect();
    let read = |x: f64| -> Result<Result<f64, Refused>, JobError> {
        match s.read(i, Some((c, x)), c.chain) {
            Ok(r) => Ok(Ok(r.value)),
            Err(JobError::InvalidScene(e @ SceneError::Invalid { .. })) => Ok(Err(Refused {
                value: x,
                reason: e.to_string(),
            })),
            Err(e) => Err(named(e)),
        }
    };
    let values = xs
        .par_iter()
        .map(|&x| read(x))
        .collect::<Result<Vec<_>, _>>()?;
    let mut evaluations = n;
    let mut scan: Vec<(f64, f64)> = Vec::new();
    let mut refused: Vec<Refused> = Vec::new();
    for (&x, v) in xs.iter().zip(values) {
        match v {
            Ok(v) => scan.push((x, v)),
            Err(r) => refused.push(r),
        }
    }
    if scan.is_empty() {
        return Err(JobError::Engine(format!(
            "candidate \"{}\": the scene check refuses every value of its range [{a:e}, {b:e}]: {}",
            c.name,
            refused.first().map_or("", |r| r.reason.as_str())
        )));
    }
    // Brackets between neighbours the check accepted.
    let bracket = scan
        .windows(2)
        .find(|w| (w[0].1 - target) * (w[1].1 - target) <= 0.0)
        .map(|w| (w[0], w[1]));
    let size = match bracket {
        None => None,
        Some((mut lo, mut hi)) => {
            for _ in 0..opts.refine {
                let mid = 0.5 * (lo.0 + hi.0);
                evaluations += 1;
                let v = match read(mid)? {
                    Ok(v) => v,
                    Err(r) => {
                        // Refused inside an accepted bracket: stop
                        // refining there.
                        refused.push(r);
                        break;
                    }
                };
                if (lo.1 - target) * (v - target) <= 0.0 {
                    hi = (mid, v);
                } else {
                    lo = (mid, v);
                }
            }
            // Secant within the last bracket.
            let w = if hi.1 != lo.1 {
                ((target - lo.1) / (hi.1 - lo.1)).clamp(0.0, 1.0)
            } else {
                0.5
            };
            Some(lo.0 + w * (hi.0 - lo.0))
        }
    };
    // Not reached: the point is read at the accepted end of the range.
    let b = scan.last().map_or(b, |p| p.0);
    let at = size.unwrap_or(b);
    let ((point, lab), reference) = rayon::join(
        || {
            rayon::join(
                || s.read(i, Some((c, at)), c.chain),
                || s.read(i, Some((c, at)), Chain::Lab),
            )
        },
        || reference.map(|r| s.read(r, Some((c, at)), c.chain)),
    );
    let (point, lab) = (point.map_err(named)?, lab.map_err(named)?);
    let reference = reference.transpose().map_err(named)?;
    evaluations += 2 + reference.is_some() as usize;
    let forward_in_both = point.true_mean_velocity > 0.0
        && reference
            .as_ref()
            .is_none_or(|r| r.true_mean_velocity > 0.0);
    Ok(CandidateReport {
        name: c.name.clone(),
        family: c.family.clone(),
        keys: c.keys.clone(),
        nominal: c.nominal,
        size,
        ratio: size.map(|x| (x - c.nominal).abs() / c.plausible),
        plausible: c.plausible,
        plausible_note: c.plausible_note.clone(),
        chain: c.chain,
        scan,
        refused,
        point,
        point_lab_chain: lab,
        reference,
        forward_in_both,
        measure: c.measure.clone(),
        evaluations,
    })
}

/// Write `explain.json`, `explain.md` and the scans' figure into `dir`.
pub fn write_explanation(x: &Explanation, dir: &Path) -> Result<Vec<PathBuf>, JobError> {
    // A failed write names the file (or directory) it could not write.
    let io = |path: &Path| {
        let path = path.to_path_buf();
        move |e: std::io::Error| JobError::Engine(format!("cannot write {}: {e}", path.display()))
    };
    std::fs::create_dir_all(dir).map_err(io(dir))?;
    let json = dir.join("explain.json");
    std::fs::write(&json, serde_json::to_string_pretty(x).expect("serializes"))
        .map_err(io(&json))?;
    let md = dir.join("explain.md");
    std::fs::write(&md, markdown(x)).map_err(io(&md))?;
    let mut out = vec![json, md];
    out.extend(figure(x, dir).map_err(|e| JobError::Engine(e.to_string()))?);
    Ok(out)
}

fn figure(x: &Explanation, dir: &Path) -> Result<Vec<PathBuf>, super::StudyError> {
    use super::plot::{series_colour, write_line_figure, Line};
    let mut lines: Vec<Line> = x
        .candidates
        .iter()
        .enumerate()
        .map(|(k, c)| {
            let pts = c
                .scan
                .iter()
                .map(|&(v, q)| ((v - c.nominal).abs() / c.plausible, q * 1e3))
                .collect();
            (c.name.clone(), series_colour(k), pts)
        })
        .collect();
    let reach = lines
        .iter()
        .flat_map(|l| l.2.iter().map(|p| p.0))
        .fold(1.0, f64::max);
    let target = x.measured[0] * 1e3;
    lines.push((
        "measured".into(),
        plotters::style::RGBColor(0, 0, 0),
        vec![(0.0, target), (reach, target)],
    ));
    write_line_figure(
        &dir.join("explain"),
        &format!(
            "{}: {} of \"{}\" against each candidate's size",
            x.experiment, x.quantity, x.point
        ),
        &[(
            "deviation from nominal / plausible deviation".into(),
            format!("measured {} (mm/s)", x.quantity),
            lines,
        )],
    )
}

fn markdown(x: &Explanation) -> String {
    let mm = |v: f64| format!("{:.3}", v * 1e3);
    let spec = |s: &Spectrum| {
        format!(
            "{:.0} / {:.0} / {:.0}",
            100.0 * s.odd_harmonics,
            100.0 * s.even_harmonics,
            100.0 * s.broadband
        )
    };
    let mut s = format!(
        "# Candidate explanations: {} — {} of \"{}\"\n\nMeasured {} ± {} mm/s{}. Starting from `{}`. Without any candidate the model reads {} mm/s through the ideal chain (estimator only) and {} mm/s through the lab chain (the measurement floor: sensor noise and ADC levels), spectrum odd/even/broadband {} %.\n\n",
        x.experiment,
        x.quantity,
        x.point,
        mm(x.measured[0]),
        mm(x.measured[1]),
        x.reference
            .as_ref()
            .map_or(String::new(), |(l, v)| format!(" (reference \"{l}\": {} mm/s)", mm(*v))),
        x.scene.display(),
        mm(x.baseline_ideal.value),
        mm(x.baseline_lab.value),
        spec(&x.baseline_lab.spectrum),
    );
    s += "Ranked: candidates that keep the stage moving forward in both modes first (the rig stepped), each group by the size it needs on its own (found through its chain) over a deviation a lab could plausibly have. Spectrum: the measured velocity's AC power at odd harmonics / even harmonics of the drive / elsewhere, at that size, ideal chain then lab chain. Forward: true mean velocity > 0 at both points.\n\n";
    s += "| rank | candidate | family | keys | size needed | plausible | size / plausible | reference at size (mm/s) | lab chain (mm/s) | forward in both | spectrum ideal (%) | spectrum lab (%) |\n|---|---|---|---|---|---|---|---|---|---|---|---|\n";
    for (k, c) in x.candidates.iter().enumerate() {
        s += &format!(
            "| {} | {} | {} | `{}` | {} | ±{:.3e} | {} | {} | {} | {} | {} | {} |\n",
            k + 1,
            c.name,
            c.family,
            c.keys.join("`, `"),
            c.size.map_or(
                format!(
                    "not reached (max {} mm/s in range)",
                    mm(c.scan.iter().map(|p| p.1).fold(f64::MIN, f64::max))
                ),
                |v| format!("{v:.4e}")
            ),
            c.plausible,
            c.ratio.map_or("—".into(), |r| format!("{r:.2}")),
            c.reference.as_ref().map_or("—".into(), |r| mm(r.value)),
            mm(c.point_lab_chain.value),
            if c.forward_in_both { "yes" } else { "no" },
            spec(&c.point.spectrum),
            spec(&c.point_lab_chain.spectrum),
        );
    }
    s += "\n![scans](explain.png)\n\n## What each plausible size rests on, and what a lab would measure\n\n";
    for c in &x.candidates {
        s += &format!(
            "- **{}** (`{}`, nominal {}, range {:e} … {:e}, {} chain, {} evaluations). Plausible: {} To decide: {}\n",
            c.name,
            c.keys.join("`, `"),
            c.nominal,
            c.scan.first().map_or(f64::NAN, |p| p.0),
            c.scan.last().map_or(f64::NAN, |p| p.0),
            match c.chain {
                Chain::Ideal => "ideal",
                Chain::Lab => "lab",
            },
            c.evaluations,
            c.plausible_note,
            c.measure
        );
        if let Some(r) = c.refused.first() {
            s += &format!(
                "  - Refused by the scene check at {} of the scanned values (first {:e}): {}\n",
                c.refused.len(),
                r.value,
                r.reason
            );
        }
    }
    s += &format!("\nWall time {:.0} s.\n", x.wall_time);
    s
}
