//! The drive waveform of MODEL §2: a C³-continuous, piecewise 5th-order
//! polynomial tip deflection with a slow and a fast stroke.
//!
//! One period is `[−t_n, t_p]` in the model's notation. Here time is counted
//! from the period start, so `t = 0` is the bottom of the rising stroke
//! (`y = −A/2`, `ẏ = 0`), the top is reached at `t = t_n`, and the falling
//! stroke returns to the bottom at `t = T`. The coefficients are solved once
//! in normalised units (period 1, peak-to-peak 1) where the 12×12 system is
//! well conditioned, then mapped to seconds and metres.

use crate::poly::Poly;
use nalgebra::{SMatrix, SVector};
use thiserror::Error;

/// Why a waveform cannot be built.
#[derive(Debug, Error, PartialEq)]
pub enum WaveformError {
    /// A parameter is out of range; names the parameter and the allowed range.
    #[error("{name} = {value} is not allowed: {allowed}")]
    Invalid {
        /// Parameter name.
        name: &'static str,
        /// Offending value.
        value: f64,
        /// What is allowed.
        allowed: &'static str,
    },
}

/// One polynomial stretch of the waveform: on `[start, end)` the tip position
/// is `position.eval(t − start)` (metres, argument in seconds).
#[derive(Clone, Copy, Debug)]
pub struct Piece {
    /// Start time of the piece, s.
    pub start: f64,
    /// End time of the piece, s.
    pub end: f64,
    /// Position polynomial in local time `t − start`, m.
    pub position: Poly,
}

/// A periodic C³ drive signal: frequency, skew, peak-to-peak amplitude,
/// direction and phase shift.
#[derive(Clone, Copy, Debug)]
pub struct Waveform {
    frequency: f64,
    skew: f64,
    amplitude: f64,
    direction: f64,
    phase: f64,
    /// Position polynomials in local seconds: rising stroke, falling stroke.
    strokes: [Poly; 2],
}

impl Waveform {
    /// The C³ 5th-order waveform with frequency `frequency` (Hz), skew
    /// `t_n/T` in (0, 1) and peak-to-peak amplitude `amplitude` (m).
    pub fn poly5(frequency: f64, skew: f64, amplitude: f64) -> Result<Self, WaveformError> {
        check(
            frequency > 0.0 && frequency.is_finite(),
            "frequency",
            frequency,
            "a finite frequency > 0 Hz",
        )?;
        check(
            skew > 0.0 && skew < 1.0,
            "skew",
            skew,
            "t_n/T strictly between 0 and 1",
        )?;
        check(
            amplitude >= 0.0 && amplitude.is_finite(),
            "amplitude",
            amplitude,
            "a finite peak-to-peak amplitude ≥ 0 m",
        )?;
        let (rise, fall) = unit_poly5(skew);
        // Outside this skew range the C³ strokes are not monotone: the tip
        // reverses inside the slow stroke, and below 0.17 it overshoots its
        // amplitude (5.8× at skew 0.1). Such a drive is not a stepper drive.
        // (The velocity vanishes at the joins; look strictly inside.)
        let inner = 1e-9;
        let monotone = rise
            .derivative()
            .sign_changes(-skew + inner, -inner)
            .is_empty()
            && fall
                .derivative()
                .sign_changes(inner, 1.0 - skew - inner)
                .is_empty();
        check(monotone, "skew", skew, MONOTONE_SKEW)?;
        let to_seconds = |p: Poly| p.scaled_arg(frequency).scaled(amplitude);
        Ok(Waveform {
            frequency,
            skew,
            amplitude,
            direction: 1.0,
            phase: 0.0,
            strokes: [to_seconds(rise.shifted(-skew)), to_seconds(fall)],
        })
    }

    /// The same waveform reversed (`−y_p`): motion in the other direction.
    pub fn reversed(mut self) -> Self {
        self.direction = -self.direction;
        self.strokes = self.strokes.map(|p| p.scaled(-1.0));
        self
    }

    /// The same waveform with its stroke scaled by `k` (a negative `k`
    /// also reverses it): the drive a controller commands
    /// ([`crate::control`]).
    pub fn scaled(mut self, k: f64) -> Self {
        self.amplitude *= k.abs();
        if k < 0.0 {
            self.direction = -self.direction;
        }
        self.strokes = self.strokes.map(|p| p.scaled(k));
        self
    }

    /// The same waveform advanced by `phase` periods: `y₂(t) = y₁(t + φT)`.
    pub fn with_phase(mut self, phase: f64) -> Self {
        self.phase = phase.rem_euclid(1.0);
        self
    }

    /// Drive frequency, Hz.
    pub fn frequency(&self) -> f64 {
        self.frequency
    }
    /// Period `T = 1/f`, s.
    pub fn period(&self) -> f64 {
        1.0 / self.frequency
    }
    /// Skew `t_n/T`.
    pub fn skew(&self) -> f64 {
        self.skew
    }
    /// Duration of the rising stroke `t_n`, s.
    pub fn rise_time(&self) -> f64 {
        self.skew / self.frequency
    }
    /// Peak-to-peak amplitude, m.
    pub fn amplitude(&self) -> f64 {
        self.amplitude
    }
    /// +1 or −1.
    pub fn direction(&self) -> f64 {
        self.direction
    }
    /// Phase advance in periods, in [0, 1).
    pub fn phase(&self) -> f64 {
        self.phase
    }

    /// The piece an integration at `t` (s) continues in: the one that
    /// contains `t` plus a look-ahead, so that a time that rounds to just
    /// before a join moves into the next piece. The look-ahead is 1e-12 of
    /// the period, or four ulps of `t` where those are larger: 1e-12 T
    /// alone is lost in the addition once half an ulp of `t` exceeds it
    /// (from t = 128 s at T = 10 ms the exact integrator stalled at the
    /// first join).
    pub fn piece_after(&self, t: f64) -> Piece {
        let ahead = (1e-12 * self.period()).max(4.0 * f64::EPSILON * t.abs());
        self.piece(t + ahead)
    }

    /// The polynomial piece that contains `t` (s).
    pub fn piece(&self, t: f64) -> Piece {
        let period = self.period();
        let shifted = t + self.phase * period;
        let cycle = (shifted / period).floor();
        let mut local = shifted - cycle * period;
        if local >= period {
            local -= period;
        }
        let t_n = self.rise_time();
        let (index, base, len) = if local < t_n {
            (0, 0.0, t_n)
        } else {
            (1, t_n, period - t_n)
        };
        let start = t - (local - base);
        Piece {
            start,
            end: start + len,
            position: self.strokes[index],
        }
    }

    /// Tip position at `t`, m.
    pub fn position(&self, t: f64) -> f64 {
        self.derivative_at(t, 0)
    }
    /// Tip velocity at `t`, m/s (exact derivative of the polynomial).
    pub fn velocity(&self, t: f64) -> f64 {
        self.derivative_at(t, 1)
    }
    /// Tip acceleration at `t`, m/s².
    pub fn acceleration(&self, t: f64) -> f64 {
        self.derivative_at(t, 2)
    }
    /// Tip jerk at `t`, m/s³.
    pub fn jerk(&self, t: f64) -> f64 {
        self.derivative_at(t, 3)
    }

    /// The `order`-th time derivative at `t`.
    pub fn derivative_at(&self, t: f64, order: usize) -> f64 {
        let piece = self.piece(t);
        let p = (0..order).fold(piece.position, |p, _| p.derivative());
        p.eval(t - piece.start)
    }

    /// Minimum and maximum of the `order`-th derivative over a period
    /// (exact: endpoints and critical points of each stroke).
    pub fn range_of_derivative(&self, order: usize) -> (f64, f64) {
        let mut lo = f64::INFINITY;
        let mut hi = f64::NEG_INFINITY;
        let lens = [self.rise_time(), self.period() - self.rise_time()];
        for (p, len) in self.strokes.iter().zip(lens) {
            let d = (0..order).fold(*p, |p, _| p.derivative());
            let crit = d.derivative().sign_changes(0.0, len);
            for x in crit.iter().chain([0.0, len]) {
                let v = d.eval(x);
                lo = lo.min(v);
                hi = hi.max(v);
            }
        }
        (lo, hi)
    }

    /// Largest tip speed over a period, m/s.
    pub fn peak_velocity(&self) -> f64 {
        let (lo, hi) = self.range_of_derivative(1);
        lo.abs().max(hi.abs())
    }

    /// Largest tip acceleration magnitude over a period, m/s².
    pub fn peak_acceleration(&self) -> f64 {
        let (lo, hi) = self.range_of_derivative(2);
        lo.abs().max(hi.abs())
    }
}

/// The skew range in which both strokes are monotone (found by bisection on
/// the unit waveform: 0.2637626… and its mirror 1 − 0.2637626…).
const MONOTONE_SKEW: &str =
    "0.2638 ≤ skew ≤ 0.7362: beyond, the C³ 5th-order strokes are not monotone (the tip reverses inside a stroke)";

fn check(
    ok: bool,
    name: &'static str,
    value: f64,
    allowed: &'static str,
) -> Result<(), WaveformError> {
    if ok {
        Ok(())
    } else {
        Err(WaveformError::Invalid {
            name,
            value,
            allowed,
        })
    }
}

/// Row of the linear system: the `d`-th derivative of `Σ c_k x^k` at `x`,
/// as coefficients of `c_0..c_5`.
fn derivative_row(x: f64, d: usize) -> [f64; 6] {
    let mut row = [0.0; 6];
    for (k, r) in row.iter_mut().enumerate().skip(d) {
        let falling: f64 = ((k - d + 1)..=k).map(|j| j as f64).product();
        *r = falling * x.powi((k - d) as i32);
    }
    row
}

/// Unit waveform (period 1, peak-to-peak 1) in the model's time `τ`:
/// rising stroke on `[−s, 0]`, falling stroke on `[0, 1 − s]`.
/// Returns the two polynomials in `τ`.
fn unit_poly5(skew: f64) -> (Poly, Poly) {
    let s = skew;
    let e = 1.0 - s;
    let mut a = SMatrix::<f64, 12, 12>::zeros();
    let mut b = SVector::<f64, 12>::zeros();
    let mut row = 0;
    // (segment, x, derivative order, rhs) for the 8 interpolation conditions.
    let values: [(usize, f64, usize, f64); 8] = [
        (0, -s, 0, -0.5),
        (0, 0.0, 0, 0.5),
        (1, 0.0, 0, 0.5),
        (1, e, 0, -0.5),
        (0, 0.0, 1, 0.0),
        (1, 0.0, 1, 0.0),
        (0, -s, 1, 0.0),
        (1, e, 1, 0.0),
    ];
    for (seg, x, d, rhs) in values {
        for (k, v) in derivative_row(x, d).iter().enumerate() {
            a[(row, 6 * seg + k)] = *v;
        }
        b[row] = rhs;
        row += 1;
    }
    // Acceleration and jerk continuous at the top join (τ = 0) and,
    // periodically, at the bottom join (τ = −s ≡ 1 − s).
    for d in [2, 3] {
        for (xn, xp) in [(0.0, 0.0), (-s, e)] {
            let rn = derivative_row(xn, d);
            let rp = derivative_row(xp, d);
            for k in 0..6 {
                a[(row, k)] = rn[k];
                a[(row, 6 + k)] = -rp[k];
            }
            row += 1;
        }
    }
    let c = a
        .lu()
        .solve(&b)
        .expect("the C³ poly5 system is non-singular for 0 < skew < 1");
    (
        Poly::new(&c.as_slice()[0..6]),
        Poly::new(&c.as_slice()[6..12]),
    )
}
