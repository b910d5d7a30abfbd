//! The scene's instrument chain as a stream, for a controller: the same
//! sensor (noise from the seeded ChaCha8, valid range with saturation,
//! amplifier), ADC (rate, bits, range) and causal Butterworth filters as
//! the open-loop measurement ([`crate::instrument`]), sample by sample,
//! plus a declared delay (`control.delay`: conversion, computation and
//! amplifier latency, s).
//!
//! The controller at time `t` sees the chain's latest sample taken at or
//! before `t − delay`. A zero-phase filter needs the future and cannot
//! stand in a loop: such a filter is run causally here, and the report
//! says so. Video tracking is a chain too: frames at the frame rate, each
//! rounded to the resolution.
//!
//! Without an instrument the chain is ideal: it samples the true position
//! exactly, `delay` before each control instant.

use crate::instrument::filter::StreamingFilter;
use crate::instrument::sensor::Reader;
use crate::instrument::video::Video;
use crate::instrument::{Butterworth, Instrument};
use std::collections::VecDeque;

/// How the chain samples.
#[derive(Clone, Debug)]
enum Source {
    /// The true position, `delay` before each control instant.
    Ideal,
    /// Sensor and ADC at the ADC's rate, then the filters.
    Sampled {
        reader: Box<Reader>,
        rate: f64,
        filters: Vec<StreamingFilter>,
    },
    /// Video frames, rounded to the resolution.
    Video(Video),
}

/// A measurement chain in the loop.
#[derive(Clone, Debug)]
pub struct SensorChain {
    source: Source,
    delay: f64,
    /// `(time, reading)` pairs, oldest first; only the latest one at or
    /// before the next control instant's `t − delay` is kept beyond it.
    samples: VecDeque<(f64, f64)>,
    /// Samples at which the sensor saturated or the ADC clipped.
    saturated: usize,
    /// Whether some filter of the scene was zero-phase (run causally).
    made_causal: bool,
}

/// Small time tolerance when comparing sample and control instants, s.
const TIME_EPS: f64 = 1e-12;

impl SensorChain {
    /// The chain of `instrument` (ideal when `None`), its noise seeded
    /// with `seed`, readings `delay` s late, for a loop starting with the
    /// body at the true position `start`, m.
    pub fn new(instrument: Option<&Instrument>, seed: u64, delay: f64, start: f64) -> Self {
        let mut made_causal = false;
        let source = match instrument {
            Some(Instrument { video: Some(v), .. }) => Source::Video(v.clone()),
            Some(Instrument {
                sensor: Some(sensor),
                adc: Some(adc),
                filters,
                ..
            }) => Source::Sampled {
                reader: Box::new(Reader::new(sensor, adc, start, seed)),
                rate: adc.rate,
                filters: filters
                    .iter()
                    .map(|f| {
                        made_causal |= f.zero_phase;
                        StreamingFilter::new(&Butterworth::low_pass(f.order, f.cutoff, adc.rate))
                    })
                    .collect(),
            },
            _ => Source::Ideal,
        };
        let mut chain = SensorChain {
            source,
            delay,
            samples: VecDeque::new(),
            saturated: 0,
            made_causal,
        };
        // Before the run the body rested at `start`: one reading of it.
        let first = chain.read(start);
        chain.samples.push_back((f64::NEG_INFINITY, first));
        chain
    }

    /// The times, relative to `t0`, at which the chain samples during the
    /// interval `(t0, t0 + duration]`.
    pub fn sample_times(&self, t0: f64, duration: f64) -> Vec<f64> {
        let t1 = t0 + duration;
        // Grid instants in (t0, t1]: the sample at a control instant is
        // taken before the controller reads it.
        let grid = |rate: f64| -> Vec<f64> {
            let first = (t0 * rate + TIME_EPS).floor() as i64 + 1;
            (first..)
                .map(|j| j as f64 / rate)
                .take_while(|&t| t <= t1 + TIME_EPS)
                .map(|t| (t - t0).min(duration))
                .collect()
        };
        match &self.source {
            Source::Sampled { rate, .. } => grid(*rate),
            Source::Video(v) => grid(v.frame_rate),
            // With intervals of this length P, the control instant t0 + m P
            // (the first m ≥ 1 with m P − delay in (0, P]) reads the
            // position at t0 + m P − delay: exact while the intervals keep
            // their length (a velocity loop's drive cycles).
            Source::Ideal => {
                let m = (self.delay / duration).floor() + 1.0;
                vec![(m * duration - self.delay).clamp(0.0, duration)]
            }
        }
    }

    /// Take the samples of one cycle: true positions `y` at `t0 + times`.
    pub fn push(&mut self, t0: f64, times: &[f64], y: &[f64]) {
        for (&s, &yk) in times.iter().zip(y) {
            let reading = self.read(yk);
            self.samples.push_back((t0 + s, reading));
        }
    }

    /// The reading the controller sees at `t`: the latest sample at or
    /// before `t − delay`. Older samples are dropped.
    pub fn reading(&mut self, t: f64) -> f64 {
        let cutoff = t - self.delay + TIME_EPS;
        while self.samples.len() > 1 && self.samples[1].0 <= cutoff {
            self.samples.pop_front();
        }
        self.samples[0].1
    }

    /// Samples at which the sensor saturated or the ADC clipped.
    pub fn saturated(&self) -> usize {
        self.saturated
    }

    /// Whether a zero-phase filter of the scene runs causally here.
    pub fn made_causal(&self) -> bool {
        self.made_causal
    }

    /// Whether the chain adds noise, quantisation or filter state (the
    /// step map linearises the ideal chain only).
    pub fn is_ideal(&self) -> bool {
        matches!(self.source, Source::Ideal)
    }

    /// The stored readings, shifted by `dy` m (a shift of the whole run,
    /// for the step map of a translation-invariant loop; ideal chain).
    pub fn shift(&mut self, dy: f64) {
        for s in &mut self.samples {
            s.1 += dy;
        }
    }

    /// The pending readings (times and values), for the step map.
    pub fn pending(&self) -> Vec<(f64, f64)> {
        self.samples.iter().copied().collect()
    }

    /// The pending readings after dropping those the reading at `t` no
    /// longer needs, times relative to `t`.
    pub fn pending_at(&mut self, t: f64) -> Vec<(f64, f64)> {
        self.reading(t);
        self.samples.iter().map(|&(s, v)| (s - t, v)).collect()
    }

    /// Replace the pending readings.
    pub fn set_pending(&mut self, samples: &[(f64, f64)]) {
        self.samples = samples.iter().copied().collect();
    }

    fn read(&mut self, y: f64) -> f64 {
        match &mut self.source {
            Source::Ideal => y,
            Source::Video(v) => v.read(y),
            Source::Sampled {
                reader, filters, ..
            } => {
                let (r, saturated) = reader.read(y);
                self.saturated += usize::from(saturated);
                filters.iter_mut().fold(r, |x, f| f.push(x))
            }
        }
    }
}
