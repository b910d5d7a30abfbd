//! Closed-loop control (issue 30): the loop over the reduced-order model,
//! checked against physics the loop does not compute — the open-loop
//! steady state of `rom` (a constant command must reproduce it), the
//! static-plant contraction of the integral law, the step map's
//! multipliers against the decay the nonlinear loop shows, the critical
//! gain from the map against simulation, and the instrument chain as a
//! stream against the batch chain of the open-loop measurement.

mod common;

use piezostep::control::chain::SensorChain;
use piezostep::control::closed_loop;
use piezostep::control::{Command, Controller, CyclePlant, Mode, Reading};
use piezostep::instrument::filter::StreamingFilter;
use piezostep::instrument::sensor::{read, Adc, Sensor};
use piezostep::instrument::Butterworth;
use piezostep::job::control::{critical_gain, velocity_job, RomPlant, Settled};
use piezostep::job::control::{position_job, LoopEngine, HOLD_TIME};
use piezostep::job::{device, steady_metrics};

/// A controller that always commands the same amplitude.
#[derive(Clone)]
struct Constant(f64);

impl Controller for Constant {
    fn update(&mut self, _: &Reading) -> Command {
        Command::step(self.0, 0.0)
    }
}

/// The open-loop steady v̄ of `rom` on a plan.
fn rom_velocity(plan: &piezostep::plan::Plan) -> f64 {
    let (d, _) = device(plan).unwrap();
    let (_, m) = steady_metrics(
        &d,
        &plan.simulation,
        piezostep::analysis::Approach::Shooting,
    )
    .unwrap();
    m.mean_velocity
}

/// A constant command of 1 replays the scene's own drive cycle by cycle,
/// the state carried across the boundaries: after the transient the
/// per-cycle v̄ is `rom`'s steady v̄, found with a steady tolerance of
/// 1e-12 (the scenes' 1e-9 left `rom` 1.3e-9 of v̄ short of the fixed
/// point on the kinematic tripod). Exact event-driven tripod: to 1e-11;
/// voltage-driven legs (adaptive RK, restarted at each boundary): to 1e-6
/// of v̄.
#[test]
fn a_constant_command_reproduces_the_open_loop_steady_state() {
    for (scene, cycles, tol) in [
        ("tripod.toml", 400, 1e-11),
        ("tripod_voltage.toml", 300, 1e-6),
    ] {
        let plan = common::plan(
            scene,
            &[
                "simulation.steady_tolerance=1e-12",
                "simulation.max_cycles=2000",
            ],
        );
        let mut plant = RomPlant::new(&plan, &plan.device.built).unwrap();
        let mut chain = SensorChain::new(None, 0, 0.0, 0.0);
        let mut c = Constant(1.0);
        let rec = closed_loop::run(&mut plant, &mut c, &mut chain, cycles, |_| {}).unwrap();
        let closed = rec.cycles.last().unwrap().mean_velocity;
        let open = rom_velocity(&plan);
        let rel = (closed - open).abs() / open.abs();
        assert!(
            rel < tol,
            "{scene}: cycle v̄ {closed} vs rom {open}: {rel:e}"
        );
    }
}

/// Half the amplitude on the kinematic tripod is the scene at half its
/// `drive.amplitude`: the scaled waveform is the drive.
#[test]
fn a_scaled_command_is_the_scene_at_that_amplitude() {
    let plan = common::plan("tripod.toml", &[]);
    let half = common::plan("tripod.toml", &["drive.amplitude=100e-6"]);
    let mut plant = RomPlant::new(&plan, &plan.device.built).unwrap();
    let v = plant.steady_velocity(&plan, 0.5).unwrap();
    let open = rom_velocity(&half);
    assert!((v - open).abs() < 1e-12 * open.abs(), "{v} vs {open}");
    // Cycle by cycle too.
    let mut chain = SensorChain::new(None, 0, 0.0, 0.0);
    let rec = closed_loop::run(&mut plant, &mut Constant(0.5), &mut chain, 60, |_| {}).unwrap();
    let last = rec.cycles.last().unwrap().mean_velocity;
    assert!((last - open).abs() < 1e-12 * open.abs(), "{last} vs {open}");
}

/// Must show (issue 30): velocity control on the voltage tripod's ROM at
/// 15 mm/s holds v̄ within 1 % of the command under leg frequency −5 %
/// and +5 % and leg gain −10 %, where the feedforward alone (the nominal
/// plant's exact inverse) misses by more than 10 % (measured: −74 %,
/// +36 %, +42 %; closed loop −0.000 %, +0.334 %, −0.000 %), over 400
/// cycles.
#[test]
fn velocity_control_holds_15_mm_s_under_plant_errors() {
    let target = 0.015;
    for set in [
        "imperfections.omega_scale=[0.95, 1.0]",
        "imperfections.omega_scale=[1.05, 1.0]",
        "imperfections.gain=[0.9, 1.0]",
    ] {
        let plan = common::plan("tripod_voltage.toml", &[set, "control.cycles=400"]);
        let (r, _) = velocity_job(&plan, target, 1, false, LoopEngine::Rom, &|_| {}).unwrap();
        assert!(
            r.velocity_error.abs() < 0.01,
            "{set}: closed loop {} ({:+.3} %)",
            r.mean_velocity,
            100.0 * r.velocity_error
        );
        assert!(
            r.open_loop_error.abs() > 0.10,
            "{set}: open loop {} ({:+.3} %) should miss",
            r.open_loop_velocity,
            100.0 * r.open_loop_error
        );
        // The feedforward is the nominal plant's inverse to 1e-6.
        assert!((r.feedforward.velocity - target).abs() < 1e-6 * target);
        // The step map says how the loop converges: where ρ < 1, a
        // perturbation decays at ρ per cycle (measured: ρ 0.9577, 0.9419
        // against observed decays 0.9582, 0.9420); under leg frequency
        // +5 % the loop settles beside an orbit whose multipliers include a
        // complex pair at |λ| = 1.08 (the open-loop plant's, whatever ki:
        // 1.076 at ki = 0.3), onto a small torus about it, and a
        // perturbation there does not decay (measured 1.0002).
        let s = r.run.stability.as_ref().expect("a smooth step map");
        if s.spectral_radius < 1.0 {
            assert!(
                (s.spectral_radius - s.observed_decay).abs() < 0.02,
                "{set}: predicted ρ {} vs observed decay {}",
                s.spectral_radius,
                s.observed_decay
            );
        } else {
            assert!(s.observed_decay > 0.99, "{set}: {s:?}");
        }
    }
}

/// Must show: the critical integral gain from the step map within 10 % of
/// the simulated one (measured: 3.2804 vs 3.2836 on the nominal voltage
/// tripod, a complex pair leaving the unit circle: the legs' lag turns the
/// static plant's period doubling at ki = 2 into a torus at ki ≈ 3.3).
#[test]
fn critical_gain_from_the_step_map_matches_simulation() {
    let plan = common::plan("tripod_voltage.toml", &[]);
    let map = piezostep::job::control::amplitude_map(&plan).unwrap();
    let (c, _) = piezostep::job::control::velocity_controller(&plan, &map, 0.015).unwrap();
    let plant = RomPlant::new(&plan, &plan.device.built).unwrap();
    let settled = Settled::new(&plan, &plant, &c, 200).unwrap();
    let g = critical_gain(&settled, &c).unwrap();
    let rel = (g.predicted_ki - g.simulated_ki).abs() / g.simulated_ki;
    assert!(rel < 0.10, "{g:?}");
    // At the critical gain the dominant multiplier is on the unit circle.
    let m = g.multiplier[0].hypot(g.multiplier[1]);
    assert!((m - 1.0).abs() < 1e-3, "{g:?}");
}

/// The same scene and seed give bit-identical closed-loop runs, through a
/// noisy sampled chain; another seed gives another run.
#[test]
fn the_same_seed_gives_the_same_run() {
    let sets = [
        "instrument.sensor.noise=2e-9",
        "control.cycles=40",
        "control.ki=0.05",
        "control.map=[0.5, 0.75, 1.0, 1.25, 1.5]",
    ];
    let plan = common::plan("lab/stage.toml", &sets);
    let run = |seeds| velocity_job(&plan, 2.5e-4, seeds, false, LoopEngine::Rom, &|_| {}).unwrap();
    let (a, ra) = run(2);
    let (b, rb) = run(2);
    let bits = |r: &closed_loop::LoopRecord| -> Vec<u64> {
        r.cycles
            .iter()
            .flat_map(|c| [c.measured_position.to_bits(), c.amplitude.to_bits()])
            .collect()
    };
    assert_eq!(bits(&ra), bits(&rb));
    assert_eq!(
        a.seeds[1].mean_velocity.to_bits(),
        b.seeds[1].mean_velocity.to_bits()
    );
    assert_ne!(
        a.seeds[0].mean_velocity.to_bits(),
        a.seeds[1].mean_velocity.to_bits()
    );
}

/// The streamed chain is the open-loop chain: the same sensor readings
/// from the same seed, and a causal Butterworth filter sample by sample
/// equals the filter on the whole series.
#[test]
fn the_streamed_chain_is_the_batch_chain() {
    let sensor = Sensor {
        gain: 2.012e5,
        range: Some([0.0, 50e-6]),
        start: None,
        noise: 3e-9,
        amplifier: 1.0,
    };
    let adc = Adc {
        bits: 16,
        range: [-10.0, 10.0],
        rate: 50e3,
    };
    let y: Vec<f64> = (0..2000)
        .map(|k| 1e-6 * (k as f64 * 0.01).sin() + 1e-9 * k as f64)
        .collect();
    let (batch, _) = read(&sensor, &adc, &y, 0.0, 7);
    let mut reader = piezostep::instrument::sensor::Reader::new(&sensor, &adc, 0.0, 7);
    let streamed: Vec<f64> = y.iter().map(|&v| reader.read(v).0).collect();
    assert_eq!(batch, streamed);
    let b = Butterworth::low_pass(3, 2e3, 50e3);
    let mut s = StreamingFilter::new(&b);
    let filtered: Vec<f64> = batch.iter().map(|&v| s.push(v)).collect();
    assert_eq!(b.causal(&batch), filtered);
}

/// An ideal chain with a delay reads the true position exactly `delay`
/// before each control instant (here 0.3 and 1.7 periods).
#[test]
fn an_ideal_chain_reads_the_position_delay_late() {
    let plan = common::plan("tripod.toml", &[]);
    let period = plan.period();
    for delay_periods in [0.3, 1.7] {
        let delay = delay_periods * period;
        let mut plant = RomPlant::new(&plan, &plan.device.built).unwrap();
        let mut reference = RomPlant::new(&plan, &plan.device.built).unwrap();
        let mut chain = SensorChain::new(None, 0, delay, 0.0);
        let mut c = Constant(1.0);
        let mut truth = vec![(0.0, 0.0)];
        let mut clock = closed_loop::Clock::default();
        for k in 0..8 {
            let rec = closed_loop::step(&mut plant, &mut c, &mut chain, &mut clock).unwrap();
            let want = if (k as f64) * period - delay < 0.0 {
                0.0
            } else {
                let t = k as f64 * period - delay;
                truth
                    .iter()
                    .find(|(tt, _)| (tt - t).abs() < 1e-12)
                    .map(|p| p.1)
                    .unwrap_or(f64::NAN)
            };
            assert!(
                (rec.measured_position - want).abs() < 1e-15,
                "delay {delay_periods} T, cycle {k}: read {} want {want}",
                rec.measured_position
            );
            // The true position at the instants the chain samples.
            let t0 = k as f64 * period;
            let s = (delay_periods.floor() + 1.0) * period - delay;
            let y = reference.cycle(&Command::step(1.0, 0.0), &[s]).unwrap();
            truth.push((t0 + s, y[0]));
        }
    }
}

/// Must show (issue 30): on the lab stage, its own sensor chain in the loop
/// (50 µm range, 16-bit ADC at 50 kHz, the calibrated noise), a 20 µm move
/// settles inside ±5 nm and stays there for 100 ms for 20 of 20 noise
/// seeds, within 1.5 × the open-loop travel time + 50 ms (the open-loop
/// travel time: 20 µm at the rig's own open-loop v̄; measured: 92 ms, so
/// the bound is 188 ms; settle times measured 133–154 ms).
#[test]
fn a_20_um_move_settles_in_a_5_nm_window_for_20_seeds() {
    let plan = common::plan("lab/stage.toml", &[]);
    let (r, _) = position_job(&plan, 20e-6, 5e-9, 20, LoopEngine::Rom, &|_| {}).unwrap();
    assert_eq!(r.seeds.len(), 20);
    let bound = 1.5 * r.open_loop_travel_time + 0.05;
    for s in &r.seeds {
        assert!(s.in_window, "seed {}: {s:?}", s.seed);
        assert!(s.final_error.abs() <= 5e-9, "seed {}: {s:?}", s.seed);
        let t = s.settle_time.unwrap();
        assert!(
            t <= bound,
            "seed {}: settled at {t} s, bound {bound} s",
            s.seed
        );
    }
    assert!(r.settle_time_p95.unwrap() <= bound);
    // `in_window` means held for the must-show's 100 ms.
    assert_eq!(HOLD_TIME, 0.1);
}

/// With zero noise and a dead band, the hold never steps: once holding,
/// no interval steps or scans again (the ADC's 1.5 nm quantum is inside
/// the 10 nm dead band), and the mode lane says so.
#[test]
fn without_noise_the_hold_never_steps() {
    let plan = common::plan(
        "lab/stage.toml",
        &["instrument.sensor.noise=0", "control.dead_band=1e-8"],
    );
    let (r, rec) = position_job(&plan, 20e-6, 5e-9, 1, LoopEngine::Rom, &|_| {}).unwrap();
    let first_hold = rec
        .cycles
        .iter()
        .position(|c| c.mode == Mode::Hold)
        .expect("the move reaches the hold");
    assert!(
        rec.cycles[first_hold..]
            .iter()
            .all(|c| c.mode == Mode::Hold),
        "the hold left its mode"
    );
    // Held: the deflection command does not move.
    let d = rec.cycles[first_hold].offset;
    assert!(rec.cycles[first_hold..].iter().all(|c| c.offset == d));
    assert!(r.in_window, "{r:?}");
}

/// Bumpless transfer: at every switch between stepping, scanning and
/// holding, the deflection command continues from where it was, moving by
/// at most one sample's rate limit (a forced slip's return is the one
/// jump, on purpose).
#[test]
fn mode_switches_are_bumpless() {
    let plan = common::plan("lab/stage.toml", &[]);
    let (r, rec) = position_job(&plan, 20e-6, 5e-9, 1, LoopEngine::Rom, &|_| {}).unwrap();
    let rate = r.settings.scan_velocity * r.settings.sample_time;
    let mut switches = 0;
    for w in rec.cycles.windows(2) {
        let (a, b) = (&w[0], &w[1]);
        if a.mode == b.mode || a.mode == Mode::Slip || b.mode == Mode::Slip {
            continue;
        }
        switches += 1;
        let jump = (b.offset - a.offset).abs();
        assert!(
            jump <= rate * (1.0 + 1e-9),
            "{:?} → {:?} at {} s: the command jumped {jump:e} m (rate limit {rate:e})",
            a.mode,
            b.mode,
            b.time
        );
    }
    assert!(switches >= 2, "the move switched modes {switches} times");
}

/// The same controller over the 3-D engine (Rapier, the legs
/// co-simulated): velocity control of the voltage tripod at 15 mm/s, the
/// engine driven cycle by cycle by the loop's voltages. The mean over
/// cycles 100–150 is within 2 % of the command (measured: −0.10 %; the
/// 3-D tripod's per-cycle v̄ spreads ±20 % about it at this amplitude, so
/// a 50-cycle mean carries a few tenths of a per cent). Position control
/// on the engine is refused by name (see docs/control.md).
#[test]
fn velocity_control_holds_15_mm_s_on_the_3d_engine() {
    let plan = common::plan(
        "tripod_voltage.toml",
        &["control.cycles=150", "control.average_cycles=50"],
    );
    let (r, rec) = velocity_job(&plan, 0.015, 1, false, LoopEngine::ThreeD, &|_| {}).unwrap();
    assert_eq!(r.run.engine, "3d");
    assert_eq!(rec.cycles.len(), 150);
    assert!(
        r.velocity_error.abs() < 0.02,
        "{:+.3} %",
        100.0 * r.velocity_error
    );
    let stage = common::plan("lab/stage.toml", &[]);
    let e = position_job(&stage, 20e-6, 5e-9, 1, LoopEngine::ThreeD, &|_| {}).unwrap_err();
    assert!(e.to_string().contains("--engine 3d"), "{e}");
}
