//! Sweep axes (`--vary KEY=SPEC`), their grid, and shards of it.

use super::StudyError;
use crate::scene::Scene;

/// One varied scene key and its values.
#[derive(Clone, Debug, PartialEq)]
pub struct Axis {
    /// Dotted scene key, e.g. `drive.phase` or `engine.friction_scale[1]`.
    pub key: String,
    /// Values in sweep order.
    pub values: Vec<f64>,
}

fn spec_error(arg: &str, message: impl Into<String>) -> StudyError {
    StudyError::Spec {
        arg: format!("--vary {arg}"),
        message: message.into(),
    }
}

impl Axis {
    /// Parse `KEY=SPEC` where SPEC is `start:stop:count` (evenly spaced,
    /// both ends included), a comma list `a,b,c`, or `±P%` / `+-P%`
    /// (optionally `±P%:count`, default 3 points) around the scene's value.
    pub fn parse(arg: &str, scene: &Scene) -> Result<Axis, StudyError> {
        let (key, spec) = arg
            .split_once('=')
            .ok_or_else(|| spec_error(arg, "expected KEY=SPEC, e.g. drive.phase=0:1:11"))?;
        let key = key.trim().to_string();
        let spec = spec.trim();
        let values = if let Some(rest) = spec.strip_prefix('±').or_else(|| spec.strip_prefix("+-"))
        {
            around(arg, &key, rest, scene)?
        } else if spec.contains(':') {
            range(arg, spec)?
        } else {
            let items: Vec<&str> = spec.split(',').collect();
            if items.len() > MAX_POINTS {
                return Err(spec_error(
                    arg,
                    format!("{} values: at most {MAX_POINTS}", items.len()),
                ));
            }
            items
                .into_iter()
                .map(|v| number(arg, v))
                .collect::<Result<Vec<f64>, _>>()?
        };
        if values.is_empty() {
            return Err(spec_error(arg, "no values"));
        }
        Ok(Axis { key, values })
    }
}

fn number(arg: &str, text: &str) -> Result<f64, StudyError> {
    let v: f64 = text.trim().parse().map_err(|_| {
        spec_error(
            arg,
            format!(
                "'{}' is not a number",
                crate::text::short_text(text.trim(), 40)
            ),
        )
    })?;
    if !v.is_finite() {
        return Err(spec_error(
            arg,
            format!(
                "'{}' is not a finite number",
                crate::text::short_text(text.trim(), 40)
            ),
        ));
    }
    Ok(v)
}

/// Most points of one sweep (and of one axis): every point's scene is
/// loaded and checked before the first runs (~5 kB each), and a sweep of
/// 10⁵ ROM points is already days of CPU.
pub const MAX_POINTS: usize = 100_000;

fn count(arg: &str, text: &str) -> Result<usize, StudyError> {
    match text.trim().parse::<usize>() {
        Ok(n) if (1..=MAX_POINTS).contains(&n) => Ok(n),
        _ => Err(spec_error(
            arg,
            format!(
                "count '{}' must be an integer from 1 to {MAX_POINTS}",
                crate::text::short_text(text.trim(), 40)
            ),
        )),
    }
}

fn linspace(a: f64, b: f64, n: usize) -> Vec<f64> {
    if n == 1 {
        return vec![a];
    }
    // Weighted ends rather than a + i·step: the ends are exact and round
    // values stay round (100e-6:250e-6:4 gives 1.5e-4, not 1.5000000000000001e-4).
    let m = (n - 1) as f64;
    (0..n)
        .map(|i| (a * (m - i as f64) + b * i as f64) / m)
        .collect()
}

/// `start:stop:count`.
fn range(arg: &str, spec: &str) -> Result<Vec<f64>, StudyError> {
    let parts: Vec<&str> = spec.split(':').collect();
    let [a, b, n] = parts[..] else {
        return Err(spec_error(arg, "a range is start:stop:count, e.g. 0:1:11"));
    };
    Ok(linspace(number(arg, a)?, number(arg, b)?, count(arg, n)?))
}

/// `P%` or `P%:count` around the scene's value of `key`.
fn around(arg: &str, key: &str, rest: &str, scene: &Scene) -> Result<Vec<f64>, StudyError> {
    let (percent, n) = match rest.split_once(':') {
        Some((p, n)) => (p, count(arg, n)?),
        None => (rest, 3),
    };
    let percent = percent
        .strip_suffix('%')
        .ok_or_else(|| spec_error(arg, "a relative range is ±P% or ±P%:count, e.g. ±5%"))?;
    let p = number(arg, percent)? / 100.0;
    let centre = scene
        .numeric_value(key)
        .map_err(|e| spec_error(arg, format!("{key}: {e}; ±P% needs the scene's value")))?;
    Ok(linspace(centre * (1.0 - p), centre * (1.0 + p), n))
}

/// The cartesian product of the axes; point `i` varies the last axis fastest.
#[derive(Clone, Debug, PartialEq)]
pub struct Grid {
    /// The axes, in `--vary` order.
    pub axes: Vec<Axis>,
}

impl Grid {
    /// The grid of `axes`, refused when it has more than [`MAX_POINTS`]
    /// points (checked before anything is allocated for them).
    pub fn new(axes: Vec<Axis>) -> Result<Grid, StudyError> {
        let points = axes
            .iter()
            .try_fold(1usize, |n, a| n.checked_mul(a.values.len()))
            .filter(|&n| n <= MAX_POINTS);
        match points {
            Some(_) => Ok(Grid { axes }),
            None => Err(StudyError::Spec {
                arg: axes
                    .iter()
                    .map(|a| format!("--vary {}=({} values)", a.key, a.values.len()))
                    .collect::<Vec<_>>()
                    .join(" "),
                message: format!(
                    "the grid (the product of the axes' counts) may have at most {MAX_POINTS} points"
                ),
            }),
        }
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.axes.iter().map(|a| a.values.len()).product()
    }

    /// Whether the grid has no points.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The values of point `i`, one per axis.
    pub fn point(&self, i: usize) -> Vec<f64> {
        let mut rest = i;
        let mut values = vec![0.0; self.axes.len()];
        for (k, axis) in self.axes.iter().enumerate().rev() {
            values[k] = axis.values[rest % axis.values.len()];
            rest /= axis.values.len();
        }
        values
    }

    /// The `--set` overrides of point `i` (values in Rust's shortest
    /// round-trip decimal form, so they reach the scene exactly; whole
    /// numbers without a fraction, so integer keys take them).
    pub fn sets(&self, i: usize) -> Vec<String> {
        self.axes
            .iter()
            .zip(self.point(i))
            .map(|(a, v)| format!("{}={}", a.key, set_number(v)))
            .collect()
    }
}

/// A value as `--set` writes it: Rust's shortest round-trip form, but a
/// whole number of 1e16 or more in exponent form (`1e19`), which TOML
/// reads as a float: written out in digits it would be an integer beyond
/// TOML's 64-bit range.
fn set_number(v: f64) -> String {
    if v.fract() == 0.0 && v.abs() >= 1e16 {
        format!("{v:e}")
    } else {
        format!("{v}")
    }
}

/// The `index`-th (1-based) of `count` disjoint slices of a grid: points
/// `i` with `i mod count = index − 1` (round robin, so neighbouring — and
/// similarly costly — points spread over the shards).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shard {
    /// 1-based shard number.
    pub index: usize,
    /// Number of shards.
    pub count: usize,
}

impl Shard {
    /// The whole grid.
    pub const ALL: Shard = Shard { index: 1, count: 1 };

    /// Parse `I/N` with 1 ≤ I ≤ N.
    pub fn parse(arg: &str) -> Result<Shard, StudyError> {
        let err = || {
            StudyError::Spec {
            arg: format!("--shard {arg}"),
            message: "expected I/N with 1 ≤ I ≤ N, e.g. --shard 2/8 (a Slurm array task: --shard $SLURM_ARRAY_TASK_ID/8 with --array=1-8)".into(),
        }
        };
        let (i, n) = arg.split_once('/').ok_or_else(err)?;
        let (index, count): (usize, usize) = (
            i.trim().parse().map_err(|_| err())?,
            n.trim().parse().map_err(|_| err())?,
        );
        if index == 0 || count == 0 || index > count {
            return Err(err());
        }
        Ok(Shard { index, count })
    }

    /// Whether point `i` belongs to this shard.
    pub fn contains(&self, i: usize) -> bool {
        i % self.count == self.index - 1
    }
}
