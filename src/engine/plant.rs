//! The 3-D engine as a closed loop's plant ([`crate::control::CyclePlant`]):
//! the Rapier world settled once, then driven interval by interval, each
//! interval's voltages set by the loop — a drive cycle at the commanded
//! amplitude, or a ramp of the actuators' deflection — while the whole
//! world (bodies, contacts and their stick/slip states, the modal tips)
//! carries over. The loop's voltages replace the scene's periodic input
//! for the voltage-driven actuators ([`super::actuation::TipDrives`]),
//! with the cross motion the program gives for a step cycle.

use super::run::Stepper;
use super::EngineSetup;
use crate::control::{Command, CyclePlant, Mode, PlantError};
use crate::piezo::SampledSignal;
use std::sync::Arc;

/// The drive of one interval: given the command and each signal's
/// voltage at the interval's start, what it plays.
pub type Program = Arc<dyn Fn(&Command, &[f64]) -> Result<Interval, PlantError> + Send + Sync>;

/// What one interval plays.
#[derive(Clone, Debug)]
pub struct Interval {
    /// Each signal's input over the interval (time from its start), V.
    pub volts: Vec<SampledSignal>,
    /// Each signal's coupled-in cross velocity, m/s (`None`: none).
    pub cross: Option<Vec<SampledSignal>>,
    /// Each signal's voltage at the end, V.
    pub end: Vec<f64>,
}

/// The engine driven by a loop.
#[derive(Clone)]
pub struct EnginePlant<'a> {
    stepper: Stepper<'a>,
    period: f64,
    /// The loop's clock, s from the settled start.
    time: f64,
    /// The moving body's centre-of-mass position along y when settled, m.
    origin: f64,
    volts: Vec<f64>,
    volts_start: Vec<f64>,
    /// Body displacement per volt of signal 0's deflection, m/V.
    carry_gain: f64,
    program: Program,
}

impl<'a> EnginePlant<'a> {
    /// The engine of `setup` settled on its contacts, its voltage-driven
    /// actuators at rest under `volts_start` (one per signal), driven by
    /// `program`; `carry_gain` converts signal 0's voltage change into the
    /// body displacement it carries, m/V.
    pub fn new(
        setup: &'a EngineSetup,
        period: f64,
        volts_start: Vec<f64>,
        carry_gain: f64,
        program: Program,
    ) -> Result<Self, PlantError> {
        if setup.actuators.iter().any(|a| a.dynamics.is_none()) {
            return Err(PlantError(
                "the closed loop drives the 3-D engine's voltage-driven actuators only: a kinematic tip follows its periodic waveform (set engine.tips / the device's tip to \"voltage\")".into(),
            ));
        }
        let mut stepper = Stepper::new(setup).map_err(|e| PlantError(e.to_string()))?;
        stepper.settle();
        stepper.rest_tips(&volts_start);
        let origin = stepper.position_y();
        Ok(EnginePlant {
            stepper,
            period,
            time: 0.0,
            origin,
            volts: volts_start.clone(),
            volts_start,
            carry_gain,
            program,
        })
    }
}

impl CyclePlant for EnginePlant<'_> {
    fn period(&self) -> f64 {
        self.period
    }

    fn cycle(&mut self, command: &Command, times: &[f64]) -> Result<Vec<f64>, PlantError> {
        let Interval { volts, cross, end } = (self.program)(command, &self.volts)?;
        let length = if command.mode == Mode::Step {
            self.period
        } else {
            command.duration
        };
        self.stepper
            .set_program(self.time, volts, cross, command.mode != Mode::Step);
        let (start, mut t) = (self.time, self.time);
        let mut out = Vec::with_capacity(times.len());
        for &s in times {
            let target = start + s.clamp(0.0, length);
            if target > t {
                self.stepper.drive_between(t, target);
                t = target;
            }
            out.push(self.stepper.position_y() - self.origin);
        }
        if start + length > t {
            self.stepper.drive_between(t, start + length);
        }
        self.time = start + length;
        self.volts = end;

        Ok(out)
    }

    fn position(&self) -> f64 {
        self.stepper.position_y() - self.origin
    }

    fn offset(&self) -> f64 {
        (self.volts[0] - self.volts_start[0]) * self.carry_gain
    }

    fn can_scan(&self) -> bool {
        true
    }
}
