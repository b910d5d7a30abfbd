//! The loop: at each drive cycle's start the chain's reading goes to the
//! controller, its command plays the cycle on the plant, and the cycle's
//! samples go into the chain. Everything is recorded per cycle.

use super::chain::SensorChain;
use super::{Command, Controller, CyclePlant, Mode, PlantError, Reading};
use serde::Serialize;

/// One drive cycle of a closed-loop run.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct CycleRecord {
    /// Cycle index (0 = the first).
    pub cycle: usize,
    /// Start time, s.
    pub time: f64,
    /// True position at the start, m.
    pub true_position: f64,
    /// The reading the controller got at the start, m.
    pub measured_position: f64,
    /// The command played over the cycle.
    pub amplitude: f64,
    /// The controller's mode.
    pub mode: Mode,
    /// True mean velocity over the cycle, m/s.
    pub mean_velocity: f64,
}

/// A closed-loop run.
#[derive(Clone, Debug)]
pub struct LoopRecord {
    /// Drive period, s.
    pub period: f64,
    /// Every cycle.
    pub cycles: Vec<CycleRecord>,
    /// True position at the end, m.
    pub final_position: f64,
    /// Samples at which the sensor saturated or the ADC clipped.
    pub saturated: usize,
}

impl LoopRecord {
    /// True mean velocity over the last `n` cycles, m/s.
    pub fn mean_velocity(&self, n: usize) -> f64 {
        let n = n.clamp(1, self.cycles.len());
        let start = &self.cycles[self.cycles.len() - n];
        (self.final_position - start.true_position) / (n as f64 * self.period)
    }

    /// Time spent in each mode, s: `[step, scan, hold]`.
    pub fn mode_time(&self) -> [f64; 3] {
        let mut t = [0.0; 3];
        for c in &self.cycles {
            t[c.mode as usize] += self.period;
        }
        t
    }
}

/// One step of the loop: read, command, play, sample. Returns the cycle's
/// record.
pub fn step(
    plant: &mut dyn CyclePlant,
    controller: &mut dyn Controller,
    chain: &mut SensorChain,
    cycle: usize,
) -> Result<CycleRecord, PlantError> {
    let period = plant.period();
    let time = cycle as f64 * period;
    let true_position = plant.position();
    let measured_position = chain.reading(time);
    let command: Command = controller.update(&Reading {
        time,
        position: measured_position,
        cycle,
    });
    if !command.amplitude.is_finite() {
        return Err(PlantError(format!(
            "the controller commanded amplitude {} at cycle {cycle}: a finite scale of the drive is allowed",
            command.amplitude
        )));
    }
    let mut times = chain.sample_times(time);
    times.push(period);
    let mut y = plant.cycle(&command, &times)?;
    let end = y.pop().unwrap_or(true_position);
    times.pop();
    chain.push(time, &times, &y);
    Ok(CycleRecord {
        cycle,
        time,
        true_position,
        measured_position,
        amplitude: command.amplitude,
        mode: command.mode,
        mean_velocity: (end - true_position) / period,
    })
}

/// Run `cycles` cycles of the loop from the plant's current state,
/// reporting each finished cycle to `progress`.
pub fn run(
    plant: &mut dyn CyclePlant,
    controller: &mut dyn Controller,
    chain: &mut SensorChain,
    cycles: usize,
    mut progress: impl FnMut(usize),
) -> Result<LoopRecord, PlantError> {
    let mut records = Vec::with_capacity(cycles);
    for k in 0..cycles {
        records.push(step(plant, controller, chain, k)?);
        progress(k + 1);
    }
    Ok(LoopRecord {
        period: plant.period(),
        cycles: records,
        final_position: plant.position(),
        saturated: chain.saturated(),
    })
}
