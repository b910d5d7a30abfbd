//! The loop: at each interval's start the chain's reading goes to the
//! controller, its command plays the interval on the plant (a drive cycle
//! when stepping, a control sample when scanning), and the interval's
//! samples go into the chain. Everything is recorded per interval.

use super::chain::SensorChain;
use super::{Command, Controller, CyclePlant, Mode, PlantError, Reading};

use serde::Serialize;

/// One interval (drive cycle or control sample) of a closed-loop run.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct CycleRecord {
    /// Interval index (0 = the first).
    pub cycle: usize,
    /// Start time, s.
    pub time: f64,
    /// Length, s.
    pub duration: f64,
    /// True position at the start, m.
    pub true_position: f64,
    /// The reading the controller got at the start, m.
    pub measured_position: f64,
    /// The stepping amplitude played (0 when not stepping).
    pub amplitude: f64,
    /// The commanded deflection at the interval's end, m of body motion.
    pub offset: f64,
    /// The controller's mode.
    pub mode: Mode,
    /// True mean velocity over the interval, m/s.
    pub mean_velocity: f64,
}

/// A closed-loop run.
#[derive(Clone, Debug)]
pub struct LoopRecord {
    /// Every interval.
    pub cycles: Vec<CycleRecord>,
    /// True position at the end, m.
    pub final_position: f64,
    /// Samples at which the sensor saturated or the ADC clipped.
    pub saturated: usize,
}

impl LoopRecord {
    /// True mean velocity over the last `n` intervals, m/s.
    pub fn mean_velocity(&self, n: usize) -> f64 {
        let n = n.clamp(1, self.cycles.len());
        let start = &self.cycles[self.cycles.len() - n];
        (self.final_position - start.true_position) / (self.end_time() - start.time)
    }

    /// The run's end time, s.
    pub fn end_time(&self) -> f64 {
        self.cycles.last().map_or(0.0, |c| c.time + c.duration)
    }

    /// Time spent in each mode, s: `[step, scan, hold, slip]`.
    pub fn mode_time(&self) -> [f64; 4] {
        let mut t = [0.0; 4];
        for c in &self.cycles {
            t[c.mode as usize] += c.duration;
        }
        t
    }
}

/// Where a loop stands between intervals.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Clock {
    /// Index of the next interval.
    pub cycle: usize,
    /// Its start time, s.
    pub time: f64,
}

/// One step of the loop at `clock`: read, command, play, sample. Returns
/// the interval's record and advances the clock.
pub fn step(
    plant: &mut dyn CyclePlant,
    controller: &mut dyn Controller,
    chain: &mut SensorChain,
    clock: &mut Clock,
) -> Result<CycleRecord, PlantError> {
    let Clock { cycle, time } = *clock;
    let true_position = plant.position();
    let measured_position = chain.reading(time);
    let mut command: Command = controller.update(&Reading {
        time,
        position: measured_position,
        cycle,
    });
    if command.mode == Mode::Step {
        command.duration = plant.period();
    }
    let finite = command.amplitude.is_finite() && command.offset.is_finite();
    if !(finite && command.duration.is_finite() && command.duration > 0.0) {
        return Err(PlantError(format!(
            "the controller commanded {command:?} at interval {cycle}: a finite amplitude and offset and a duration > 0 s are allowed"
        )));
    }
    if command.mode != Mode::Step && !plant.can_scan() {
        return Err(PlantError(format!(
            "the controller asked for {:?} at interval {cycle}, but this plant's actuators follow their periodic waveform only (prescribed tips): scanning needs voltage-driven tips",
            command.mode
        )));
    }
    let duration = command.duration;
    let mut times = chain.sample_times(time, duration);
    times.push(duration);
    let mut y = plant.cycle(&command, &times)?;
    let end = y.pop().unwrap_or(true_position);
    times.pop();
    chain.push(time, &times, &y);
    *clock = Clock {
        cycle: cycle + 1,
        time: time + duration,
    };
    Ok(CycleRecord {
        cycle,
        time,
        duration,
        true_position,
        measured_position,
        amplitude: command.amplitude,
        offset: if command.mode == Mode::Step {
            plant.offset()
        } else {
            command.offset
        },
        mode: command.mode,
        mean_velocity: (end - true_position) / duration,
    })
}

/// Run the loop from the plant's current state at `start` until `stop`
/// says so (given the records so far) or `max_intervals` have run,
/// reporting each finished interval's end time to `progress`.
pub fn run_until(
    plant: &mut dyn CyclePlant,
    controller: &mut dyn Controller,
    chain: &mut SensorChain,
    start: Clock,
    max_intervals: usize,
    mut stop: impl FnMut(&[CycleRecord]) -> bool,
    mut progress: impl FnMut(f64),
) -> Result<LoopRecord, PlantError> {
    let mut records = Vec::new();
    let mut clock = start;
    while records.len() < max_intervals && !stop(&records) {
        records.push(step(plant, controller, chain, &mut clock)?);
        progress(clock.time);
    }
    Ok(LoopRecord {
        cycles: records,
        final_position: plant.position(),
        saturated: chain.saturated(),
    })
}

/// Run `cycles` intervals of the loop from the plant's current state, the
/// clock starting at zero.
pub fn run(
    plant: &mut dyn CyclePlant,
    controller: &mut dyn Controller,
    chain: &mut SensorChain,
    cycles: usize,
    mut progress: impl FnMut(usize),
) -> Result<LoopRecord, PlantError> {
    let mut n = 0;
    run_until(
        plant,
        controller,
        chain,
        Clock::default(),
        cycles,
        |_| false,
        |_| {
            n += 1;
            progress(n)
        },
    )
}
