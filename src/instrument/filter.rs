//! Butterworth low-pass filters of any order, as cascaded second-order
//! sections designed by the bilinear transform (cut-off pre-warped, so the
//! digital filter's −3 dB point is exactly the requested frequency), applied
//! causally or forward and backward (zero phase, squared magnitude — what the
//! lab's `filtfilt` does, MODEL §7B).

use std::f64::consts::PI;

/// One biquad `H(z) = (b0 + b1 z⁻¹ + b2 z⁻²)/(1 + a1 z⁻¹ + a2 z⁻²)`
/// (a first-order section has `b2 = a2 = 0`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Section {
    b: [f64; 3],
    a: [f64; 2],
}

/// A digital Butterworth low-pass filter.
#[derive(Clone, Debug, PartialEq)]
pub struct Butterworth {
    /// Order n (number of poles).
    pub order: usize,
    /// Cut-off (−3 dB) frequency, Hz.
    pub cutoff: f64,
    /// Sample rate, Hz.
    pub rate: f64,
    sections: Vec<Section>,
}

impl Butterworth {
    /// Design an order-`order` low-pass at `cutoff` Hz for samples at `rate`
    /// Hz. Needs `order ≥ 1` and `0 < cutoff < rate/2` (checked by the
    /// scene's validation; here a programming error panics).
    pub fn low_pass(order: usize, cutoff: f64, rate: f64) -> Self {
        assert!(order >= 1 && cutoff > 0.0 && cutoff < 0.5 * rate);
        // Pre-warped analog cut-off for the bilinear map s = 2 fs (z−1)/(z+1).
        let k = (PI * cutoff / rate).tan();
        let mut sections = Vec::new();
        // Analog poles at angles (2m + n + 1)π/(2n): pairs give biquads
        // s² + 2 sin(θ) s + 1 (normalised), an odd order adds s + 1.
        for m in 0..order / 2 {
            let theta = PI * (2 * m + 1) as f64 / (2 * order) as f64;
            let q2 = 2.0 * theta.sin();
            let norm = 1.0 + q2 * k + k * k;
            let b0 = k * k / norm;
            sections.push(Section {
                b: [b0, 2.0 * b0, b0],
                a: [2.0 * (k * k - 1.0) / norm, (1.0 - q2 * k + k * k) / norm],
            });
        }
        if order % 2 == 1 {
            let norm = 1.0 + k;
            sections.push(Section {
                b: [k / norm, k / norm, 0.0],
                a: [(k - 1.0) / norm, 0.0],
            });
        }
        Butterworth {
            order,
            cutoff,
            rate,
            sections,
        }
    }

    /// Magnitude of the digital response at `f` Hz (one pass).
    pub fn magnitude(&self, f: f64) -> f64 {
        let w = 2.0 * PI * f / self.rate;
        let (c1, s1, c2, s2) = (w.cos(), w.sin(), (2.0 * w).cos(), (2.0 * w).sin());
        self.sections
            .iter()
            .map(|s| {
                let num = (
                    s.b[0] + s.b[1] * c1 + s.b[2] * c2,
                    -s.b[1] * s1 - s.b[2] * s2,
                );
                let den = (1.0 + s.a[0] * c1 + s.a[1] * c2, -s.a[0] * s1 - s.a[1] * s2);
                (num.0.hypot(num.1)) / den.0.hypot(den.1)
            })
            .product()
    }

    /// The analytic Butterworth magnitude the design targets at `f` Hz:
    /// `1/√(1 + (tan(πf/fs)/tan(πf_c/fs))^{2n})` (the analog response on
    /// the bilinear transform's warped frequency axis).
    pub fn analytic_magnitude(&self, f: f64) -> f64 {
        let x = (PI * f / self.rate).tan() / (PI * self.cutoff / self.rate).tan();
        1.0 / (1.0 + x.powi(2 * self.order as i32)).sqrt()
    }

    /// Filter `x` causally, starting from the steady state of its first
    /// sample (so a constant signal passes unchanged from the start).
    pub fn causal(&self, x: &[f64]) -> Vec<f64> {
        let mut y = x.to_vec();
        for s in &self.sections {
            run_section(s, &mut y);
        }
        y
    }

    /// Filter `x` forward, then backward: zero phase, magnitude squared.
    pub fn zero_phase(&self, x: &[f64]) -> Vec<f64> {
        let mut y = self.causal(x);
        y.reverse();
        let mut y = self.causal(&y);
        y.reverse();
        y
    }
}

/// Direct form II transposed, initial state = steady state for `x[0]`
/// (the sections have unit DC gain).
fn run_section(s: &Section, x: &mut [f64]) {
    let Some(&x0) = x.first() else { return };
    let mut state = SectionState::steady(s, x0);
    for v in x.iter_mut() {
        *v = state.step(s, *v);
    }
}

/// The two delays of one section in direct form II transposed.
#[derive(Clone, Copy, Debug, PartialEq)]
struct SectionState {
    z1: f64,
    z2: f64,
}

impl SectionState {
    /// The state with input and output held at `x0`: `z1 = x0 − b0 x0`,
    /// `z2 = b2 x0 − a2 x0` (unit DC gain).
    fn steady(s: &Section, x0: f64) -> Self {
        SectionState {
            z1: (1.0 - s.b[0]) * x0,
            z2: (s.b[2] - s.a[1]) * x0,
        }
    }

    /// One sample in, one out.
    fn step(&mut self, s: &Section, input: f64) -> f64 {
        let out = s.b[0] * input + self.z1;
        self.z1 = s.b[1] * input - s.a[0] * out + self.z2;
        self.z2 = s.b[2] * input - s.a[1] * out;
        out
    }
}

/// A [`Butterworth`] filter applied one sample at a time (a controller's
/// sensor chain), starting, like [`Butterworth::causal`], from the steady
/// state of its first sample: the same numbers as `causal` on the whole
/// series.
#[derive(Clone, Debug, PartialEq)]
pub struct StreamingFilter {
    sections: Vec<Section>,
    states: Option<Vec<SectionState>>,
}

impl StreamingFilter {
    /// A stream through `filter`.
    pub fn new(filter: &Butterworth) -> Self {
        StreamingFilter {
            sections: filter.sections.clone(),
            states: None,
        }
    }

    /// Filter the next sample.
    pub fn push(&mut self, x: f64) -> f64 {
        let sections = &self.sections;
        let states = self.states.get_or_insert_with(|| {
            sections
                .iter()
                .map(|s| SectionState::steady(s, x))
                .collect()
        });
        sections
            .iter()
            .zip(states.iter_mut())
            .fold(x, |v, (s, z)| z.step(s, v))
    }
}
