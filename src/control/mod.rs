//! Closed-loop control over the physics: a controller reads the *measured*
//! position through the scene's instrument chain and sets the drive, once
//! per drive cycle; the plant carries its whole physical state across the
//! changes (no restart).
//!
//! The loop is the one place where the one-way flow scene → plan → device
//! → analysis closes on itself:
//!
//! ```text
//!            ┌────────────── Command (amplitude, mode) ─────────────┐
//!            │                                                      ▼
//!   Controller ◄── Reading ◄── SensorChain ◄── true y(t) ◄── CyclePlant
//!   (velocity, …)        (noise, range, ADC,            (ROM device per
//!                          filters, delay)               cycle, state kept)
//! ```
//!
//! - [`Controller`]: the public trait a control law implements (measured
//!   signal in, drive command out); [`velocity::VelocityPi`] is the
//!   source's proposal (Wilcox & Devasia 2015: velocity by the drive
//!   amplitude), the inverse of the open-loop v̄(amplitude) map as
//!   feedforward plus PI on the per-cycle measured velocity;
//! - [`CyclePlant`]: what the loop drives, one interval at a time (the
//!   reduced-order device in [`crate::job::control`], the 3-D engine in
//!   [`crate::engine::plant`]); [`MapPlant`]: one whose state is a vector;
//! - [`chain::SensorChain`]: the instrument chain as a stream;
//! - [`closed_loop`]: the loop and its record;
//! - [`step_map`]: the closed loop's Poincaré map from drive cycle to drive
//!   cycle, its spectral radius, and the gain at which it loses stability.
//!
//! # The drive command
//! `amplitude` scales the scene's own drive: 1 plays it as the scene
//! states it, 0.5 at half its stroke, −1 reversed. Prescribed tips move
//! along the scaled waveform; voltage-driven ones get the scaled
//! feedforward about its value at the cycle start, `V(t) = V(0) + u (V_ff(t)
//! − V(0))`, so that a change of `u` at a cycle boundary leaves the voltage
//! continuous (its slope jumps). The amplifier, its limits and the piezo's
//! nonlinearity stand between this command and the actuator as in open
//! loop.
//!
//! # Writing a controller
//! ```
//! use piezostep::control::{Command, Controller, Mode, Reading};
//!
//! /// Bang-bang: full stroke forward below the target, backward above it.
//! struct BangBang {
//!     target: f64, // m
//! }
//!
//! impl Controller for BangBang {
//!     fn update(&mut self, r: &Reading) -> Command {
//!         let amplitude = if r.position < self.target { 1.0 } else { -1.0 };
//!         Command::step(amplitude, 0.0)
//!     }
//! }
//!
//! let mut c = BangBang { target: 1e-6 };
//! let cmd = c.update(&Reading { time: 0.0, position: 0.0, cycle: 0 });
//! assert_eq!(cmd.amplitude, 1.0);
//! ```
//! A controller with internal state (an integrator, a stored measurement)
//! exposes it through [`Controller::state`] and [`Controller::set_state`],
//! so that [`step_map`] can linearise the loop about its steady state.

pub mod chain;
pub mod closed_loop;
pub mod position;
pub mod spec;
pub mod step_map;
pub mod velocity;

use serde::Serialize;

/// What the controller is doing (the recording's mode lane).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    /// Stepping: one stick-slip drive cycle at the commanded amplitude.
    Step,
    /// Scanning: the actuators' slow deflection carries the body.
    Scan,
    /// Holding inside the dead band: the deflection is held.
    Hold,
    /// Forced slip: the deflection returned fast toward mid-stroke, so
    /// that the body slips and stays (re-centring the actuators).
    Slip,
}

/// The drive for the next interval: one drive cycle (step) or one
/// control sample (scan, hold, slip).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Command {
    /// The controller's mode.
    pub mode: Mode,
    /// Step: signed scale of the scene's drive, 1 = as the scene states
    /// it, −1 reversed (see the module docs). Other modes: 0.
    pub amplitude: f64,
    /// The actuators' slow deflection at the interval's end, as the body
    /// displacement it carries, m, from the deflection the run started
    /// with (scan, hold, slip: reached by a linear ramp of the voltage
    /// over the interval; a step cycle starts and ends at the deflection
    /// it found).
    pub offset: f64,
    /// Length of the interval, s (a step cycle lasts one drive period,
    /// whatever this says).
    pub duration: f64,
}

impl Command {
    /// One drive cycle at amplitude scale `amplitude`, about the current
    /// deflection `offset`.
    pub fn step(amplitude: f64, offset: f64) -> Self {
        Command {
            mode: Mode::Step,
            amplitude,
            offset,
            duration: 0.0,
        }
    }

    /// A ramp of the deflection to `offset` over `duration` s in `mode`
    /// (scan, hold or slip).
    pub fn ramp(mode: Mode, offset: f64, duration: f64) -> Self {
        Command {
            mode,
            amplitude: 0.0,
            offset,
            duration,
        }
    }
}

/// One measurement handed to the controller.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Reading {
    /// Time of the control instant, s (the start of interval `cycle`).
    pub time: f64,
    /// Measured position, m: the instrument chain's latest sample taken
    /// at or before `time − delay`, on the true position's axis.
    pub position: f64,
    /// Index of the interval about to be played (0 = the first).
    pub cycle: usize,
}

/// A control law: measured signal in, drive command out, once per
/// interval (a drive cycle when stepping, a control sample when scanning).
/// See the module docs for an example.
pub trait Controller: Send {
    /// The command for the cycle starting at `reading.time`.
    fn update(&mut self, reading: &Reading) -> Command;

    /// The controller's internal state (integrators, stored
    /// measurements), for the step map. Empty for a memoryless law.
    fn state(&self) -> Vec<f64> {
        Vec::new()
    }

    /// Restore a state [`Controller::state`] gave.
    fn set_state(&mut self, _state: &[f64]) {}

    /// A scale for each state component, in its units (the step map's
    /// finite differences); `None`: each is a position, scaled by the
    /// distance one cycle covers.
    fn state_scale(&self) -> Option<Vec<f64>> {
        None
    }

    /// Move every stored *position* by `dy` m. A law that depends on
    /// positions only through their differences (velocity control) is
    /// then unchanged by a shift of the whole run, and the step map can
    /// take the body's position out of its state. The default (no stored
    /// positions) does nothing.
    fn shift(&mut self, _dy: f64) {}

    /// Whether the law depends on positions only through their
    /// differences (see [`Controller::shift`]).
    fn translation_invariant(&self) -> bool {
        false
    }
}

/// What the loop drives, one interval at a time, its physical state
/// carried from interval to interval.
pub trait CyclePlant {
    /// Drive period, s.
    fn period(&self) -> f64;

    /// Play one interval under `command` from the current state (a drive
    /// cycle for [`Mode::Step`], else a ramp of the deflection over
    /// `command.duration`), and return the true position (m) at each of
    /// `times` (s, relative to the interval's start, within its length,
    /// ascending).
    fn cycle(&mut self, command: &Command, times: &[f64]) -> Result<Vec<f64>, PlantError>;

    /// The true position at the current interval boundary, m.
    fn position(&self) -> f64;

    /// The actuators' slow deflection now, as the body displacement it
    /// carries from the run's start, m (see [`Command::offset`]).
    fn offset(&self) -> f64;

    /// Whether the plant can scan (ramp its actuators' deflection): the
    /// reduced-order model's voltage-driven tips can; its prescribed tips
    /// follow the periodic waveform only.
    fn can_scan(&self) -> bool;
}

/// A plant whose state is a vector that can be read and set: what the
/// step map ([`step_map`]) linearises (the reduced-order model; the 3-D
/// engine's state, a whole Rapier world, is not one).
pub trait MapPlant: CyclePlant {
    /// The physical state at the current boundary without the position:
    /// body velocity, each modal tip's deflection and velocity, each
    /// signal's voltage offset (SI).
    fn state(&self) -> Vec<f64>;

    /// Set the state (as [`MapPlant::state`] gives it) and the position.
    fn set_state(&mut self, state: &[f64], position: f64);

    /// A scale for each state component (the step map's finite
    /// differences and distances), in the components' units.
    fn state_scale(&self) -> Vec<f64>;
}

/// Why a cycle could not be played.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct PlantError(pub String);
