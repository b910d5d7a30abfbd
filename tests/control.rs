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
/// the bound is 188 ms; settle times measured 125–137 ms).
///
/// The same move on the 3-D engine (three seeds, the same controller and
/// chain) also settles in the window and holds it 100 ms, each settle time
/// within 20 % of the ROM's median (measured: 122–136 ms against a median
/// of 130 ms).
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
    // The scan loop's step map at the target (both neutral directions
    // taken out: the deflection, and the stacks' internal preload)
    // against the decay the nonlinear loop shows (measured: 0.992422 and
    // 0.992423).
    let st = r.run.stability.as_ref().expect("the scan loop's step map");
    assert!(st.spectral_radius < 1.0, "{st:?}");
    assert!(
        (st.spectral_radius - st.observed_decay).abs() < 0.02,
        "{st:?}"
    );
    // `in_window` means held for the must-show's 100 ms.
    assert_eq!(HOLD_TIME, 0.1);
    let mut times: Vec<f64> = r.seeds.iter().map(|s| s.settle_time.unwrap()).collect();
    times.sort_by(f64::total_cmp);
    let median = 0.5 * (times[9] + times[10]);
    let (e, _) = position_job(&plan, 20e-6, 5e-9, 3, LoopEngine::ThreeD, &|_| {}).unwrap();
    assert_eq!(e.run.engine, "3d");
    for s in &e.seeds {
        assert!(s.in_window, "3-D seed {}: {s:?}", s.seed);
        let t = s.settle_time.unwrap();
        assert!(
            (t / median - 1.0).abs() <= 0.2,
            "3-D seed {}: settled at {t} s, the ROM's median {median} s",
            s.seed
        );
    }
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
/// cycles 100–150 is within 2 % of the command (measured: +0.003 %; 2 %
/// because the engine's step error against the ROM is a few tenths of a
/// per cent, and the map, feedforward and gains are the ROM's).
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
}

/// The lab stage's scan loop, linearised with the stage stuck to both
/// stacks (derived here, not by the code under test). MODEL §4's stacks
/// `ÿ_i + 2ζω_i ẏ_i + ω_i² y_i = −K_f f_i + K_V,i V_i`, the stage `M ÿ =
/// Σ f_i`, and `ÿ_i = ÿ` sum to one mode, `(2 + K_f M) ÿ + 2ζ(ω₁+ω₂) ẏ +
/// (ω₁² + ω₂²) y = Σ K_V,i d/k_i`: 2622 Hz with ζ = 0.0078, about a
/// seventh of the 20 kHz sample rate. Each sample ramps the deflection `d`
/// linearly to the command (a first-order hold), so one sample is `exp` of
/// the augmented matrix `[[A, B, 0], [0, 0, 1], [0, 0, 0]] h`; the PID in
/// velocity form closes the loop on the position read at each sample.
struct LinearScan {
    /// One sample: `[y, ẏ, d_start, ḋ] → [y, ẏ, …]` at the sample's end.
    phi: nalgebra::Matrix4<f64>,
    h: f64,
    /// ω² of the stuck mode, 1/s².
    w2: f64,
    /// Its damping term 2ζω, 1/s.
    c: f64,
}

impl LinearScan {
    fn of(plan: &piezostep::plan::Plan) -> Self {
        let built = &plan.device.built;
        let mass = built.mechanics.system().mass;
        let [t1, t2] = [built.tip_model(0), built.tip_model(1)];
        let kf = t1.force_gain;
        assert_eq!(kf, t2.force_gain);
        let inertia = 2.0 + kf * mass;
        let w2 = (t1.omega * t1.omega + t2.omega * t2.omega) / inertia;
        let c = 2.0 * (t1.zeta * t1.omega + t2.zeta * t2.omega) / inertia;
        // The loop's carry gains are the nominal stacks' static gains.
        let [k1, k2] = [0, 1].map(|i| plan.device.nominal.tip_model(i).dc_gain());
        let g = (t1.voltage_gain / k1 + t2.voltage_gain / k2) / inertia;
        let h = 1.0 / plan.control.rate;
        #[rustfmt::skip]
        let m = nalgebra::Matrix4::new(
            0.0, 1.0, 0.0, 0.0,
            -w2, -c, g, 0.0,
            0.0, 0.0, 0.0, 1.0,
            0.0, 0.0, 0.0, 0.0,
        ) * h;
        LinearScan {
            phi: m.exp(),
            h,
            w2,
            c,
        }
    }

    /// One sample of the loop toward `target`, state `[y, ẏ, d, e₋₁, e₋₂,
    /// x₋₁, x₋₂, u₋₁, u₋₂]` (position, velocity, deflection, the PID's
    /// last two notched errors, the notch's last inputs and outputs), the
    /// notch `[b0, b1, b2, a1, a2]` on the error (`[1, 0, 0, 0, 0]`: none).
    /// Returns the next state and the stage's acceleration at its end.
    fn sample(
        &self,
        [kp, ki, kd]: [f64; 3],
        [b0, b1, b2, a1, a2]: [f64; 5],
        target: f64,
        s: &[f64; 9],
    ) -> ([f64; 9], f64) {
        let [y, v, d, e1, e2, x1, x2, u1, u2] = *s;
        let x = target - y;
        let e = b0 * x + b1 * x1 + b2 * x2 - a1 * u1 - a2 * u2;
        let next = d + kp * (e - e1) + ki * e + kd * (e - 2.0 * e1 + e2);
        let z = self.phi * nalgebra::Vector4::new(y, v, d, (next - d) / self.h);
        let a = -self.w2 * (z[0] - next) - self.c * z[1];
        ([z[0], z[1], next, e, e1, x, x1, e, u1], a)
    }

    /// The sampled positions of a scan toward `target` from rest, the PID
    /// `gains` starting from a zero error history (as `scan_only` does),
    /// each with the stage's acceleration at the sample, m/s².
    fn response(&self, gains: [f64; 3], notch: [f64; 5], target: f64, n: usize) -> Vec<(f64, f64)> {
        let (mut s, mut a) = ([0.0; 9], 0.0);
        let mut out = Vec::with_capacity(n);
        for _ in 0..n {
            out.push((s[0], a));
            (s, a) = self.sample(gains, notch, target, &s);
        }
        out
    }

    /// The spectral radius of the closed loop (the sample is linear in the
    /// state at target 0: its matrix, column by column).
    fn radius(&self, gains: [f64; 3], notch: [f64; 5]) -> f64 {
        let a = nalgebra::SMatrix::<f64, 9, 9>::from_fn(|r, j| {
            let mut unit = [0.0; 9];
            unit[j] = 1.0;
            self.sample(gains, notch, 0.0, &unit).0[r]
        });
        a.complex_eigenvalues()
            .iter()
            .map(|l| l.norm())
            .fold(0.0, f64::max)
    }
}

/// The largest gap between simulated and predicted positions, m.
fn largest_gap(sim: &[f64], predicted: &[(f64, f64)]) -> f64 {
    sim.iter()
        .zip(predicted)
        .map(|(a, (b, _))| (a - b).abs())
        .fold(0.0, f64::max)
}

/// No notch.
const NO_NOTCH: [f64; 5] = [1.0, 0.0, 0.0, 0.0, 0.0];

/// The digital notch at `f` Hz, pole radius `r`, sample time `h` (unit DC
/// gain), written out from its definition.
fn notch_at(f: f64, r: f64, h: f64) -> [f64; 5] {
    let c = (std::f64::consts::TAU * f * h).cos();
    let (a1, a2) = (-2.0 * c * r, r * r);
    let g = (1.0 + a1 + a2) / (2.0 - 2.0 * c);
    [g, -2.0 * c * g, g, a1, a2]
}

/// The lab stage's scan loop alone from rest toward `target`: the ROM
/// with an ideal chain (no delay), `n` samples; the true positions.
fn simulated_scan(sets: &[&str], target: f64, n: usize) -> (piezostep::plan::Plan, Vec<f64>) {
    let plan = common::plan("lab/stage.toml", sets);
    let mut plant = RomPlant::new(&plan, &plan.device.built)
        .unwrap()
        .tracking_offset();
    let mut ctl = piezostep::job::control::position_controller(&plan, target, 5e-9)
        .unwrap()
        .scan_only(0.0);
    let mut chain = SensorChain::new(None, 0, 0.0, 0.0);
    let rec = closed_loop::run_until(
        &mut plant,
        &mut ctl,
        &mut chain,
        closed_loop::Clock::default(),
        n,
        |_| false,
        |_| {},
    )
    .unwrap();
    for r in &rec.cycles {
        assert_eq!(r.mode, Mode::Scan);
        assert_eq!(r.measured_position, r.true_position);
    }
    (plan, rec.cycles.iter().map(|r| r.true_position).collect())
}

/// Must show (issue 30): the scan-mode PID on the modal actuators against
/// its linear closed-loop transfer function ([`LinearScan`]).
///
/// - Gains the linear loop calls stable, `[0, 0.02, 0.35]` (ρ = 0.980 per
///   sample: the derivative damps the mode): a 10 nm scan follows the linear response over 400 samples
///   to 1e-6 of the step (measured: 5.2e-16 m, 5e-8 of it). The ROM gets there by its own
///   route (adaptive Dormand–Prince through its stick solve), so this
///   checks the derivation and the simulation against each other.
/// - The shipped gains `[0, 0.1, 0]`: the linear loop is unstable
///   (ρ = 1.041: integral action at 20 kHz on a 2.6 kHz mode with
///   ζ = 0.008 is unstable for every k_i > 0). The simulation follows the
///   growing linear response to 1e-6 of the step while the stage's
///   acceleration stays under half the contacts' hold `a_s = Σ μ_s N / M`
///   (3.73 m/s²; 45 samples), and departs after: the stage slips, which
///   bounds the oscillation.
/// - The shipped gains behind the shipped notch (`control.notch` omitted:
///   at the stuck mode, pole radius 0.7): the linear loop is stable, and
///   the simulation follows it over all 400 samples to 1e-6 of the step.
#[test]
fn scan_pid_follows_its_linear_closed_loop_transfer_function() {
    let target = 10e-9;
    let n = 400;
    let free = [
        "control.scan_velocity=1e-3",
        "control.delay=0",
        "control.notch=0",
    ];
    let stable = [0.0, 0.02, 0.35];
    let sets = [
        free[0],
        free[1],
        free[2],
        "control.scan_gains=[0, 0.02, 0.35]",
    ];
    let (plan, sim) = simulated_scan(&sets, target, n);
    let lin = LinearScan::of(&plan);
    let rho = lin.radius(stable, NO_NOTCH);
    assert!((rho - 0.980).abs() < 5e-4, "ρ = {rho}");
    let predicted = lin.response(stable, NO_NOTCH, target, n);
    let worst = largest_gap(&sim, &predicted);
    eprintln!("stable gains: worst {worst:e} of {target:e}");
    assert!(worst < 1e-6 * target, "worst {worst:e} of {target:e}");
    // The shipped gains, without the notch.
    let (plan, sim) = simulated_scan(&free, target, n);
    let shipped = plan.control.scan_gains;
    assert_eq!(shipped, [0.0, 0.1, 0.0]);
    let rho = lin.radius(shipped, NO_NOTCH);
    assert!(rho > 1.04 && rho < 1.042, "ρ = {rho}");
    let predicted = lin.response(shipped, NO_NOTCH, target, n);
    let hold = plan.device.built.mechanics.system();
    let a_s = hold.static_limit_at(&[0, 1], 0.0) / hold.mass;
    let linear_until = predicted
        .iter()
        .position(|&(_, a)| a.abs() > 0.5 * a_s)
        .unwrap();
    eprintln!("shipped gains: linear until sample {linear_until} (a_s = {a_s} m/s²)");
    assert!(linear_until > 20, "{linear_until}");
    for k in 0..linear_until {
        assert!(
            (sim[k] - predicted[k].0).abs() < 1e-6 * target,
            "sample {k}: {} vs {}",
            sim[k],
            predicted[k].0
        );
    }
    let departed = (linear_until..n).any(|k| (sim[k] - predicted[k].0).abs() > 0.1 * target);
    assert!(departed);
    let bounded = sim.iter().all(|y| (y - target).abs() < 100.0 * target);
    assert!(bounded && predicted[n - 1].0.abs() > 1e3 * target);
    // The shipped gains with the shipped notch (at the stuck mode, pole
    // radius 0.7): the linear loop is stable, and the simulation follows
    // it throughout.
    let (plan, sim) = simulated_scan(&free[..2], target, n);
    let h = 1.0 / plan.control.rate;
    let f = lin.w2.sqrt() / std::f64::consts::TAU;
    assert!((f - 2622.5).abs() < 0.1, "{f} Hz");
    let notch = notch_at(f, plan.control.notch_pole, h);
    let rho = lin.radius(shipped, notch);
    eprintln!("notched: ρ = {rho}");
    assert!(rho < 1.0, "ρ = {rho}");
    let predicted = lin.response(shipped, notch, target, n);
    let worst = largest_gap(&sim, &predicted);
    eprintln!("notched: worst {worst:e} of {target:e}");
    assert!(worst < 1e-6 * target, "worst {worst:e} of {target:e}");
}

/// The robustness table's plant errors change the plant as built and not
/// the nominal one the controller is designed on: `imperfections.mu_k_scale`,
/// `mass_scale` and `tilt` give the built plant exactly what the scene
/// itself gives with `friction.mu_k`, the mass and `track.tilt` changed
/// (ROM steady v̄ bit for bit; with the kinematic tripod's prescribed tips
/// the mass cancels, so it leaves v̄ as it was), and leave the nominal
/// plant as it was.
/// The 3-D engine refuses a mass scale by name (its masses are the URDF's).
#[test]
fn plant_errors_change_the_built_plant_only() {
    let v = |p: &piezostep::plan::Plan| {
        let (d, _) = device(p).unwrap();
        let (_, m) =
            steady_metrics(&d, &p.simulation, piezostep::analysis::Approach::Shooting).unwrap();
        m.mean_velocity
    };
    // The kinematic tripod: its drive is designed on nothing, so the
    // scene's own change and the built plant's error run the same device.
    let nominal = common::plan("tripod.toml", &[]);
    let (mass, (mu_k, _)) = (
        nominal.device.nominal.mechanics.system().mass,
        nominal.device.nominal.mechanics.friction(),
    );
    for (error, direct) in [
        (
            "imperfections.mu_k_scale=1.2".to_string(),
            format!("friction.mu_k={}", mu_k * 1.2),
        ),
        (
            "imperfections.mass_scale=1.2".to_string(),
            format!("tripod.total_mass={}", mass * 1.2),
        ),
        (
            "imperfections.tilt=0.03".to_string(),
            "track.tilt=0.03".to_string(),
        ),
    ] {
        let (error, direct) = (error.as_str(), direct.as_str());
        let built = common::plan("tripod.toml", &[error]);
        let scene = common::plan("tripod.toml", &[direct]);
        assert_eq!(v(&built), v(&scene), "{error} against {direct}");
        if error.contains("mass") {
            // With prescribed tips the mass cancels from Coulomb's
            // accelerations (μ N / M = μ g): only the plant's mass moves.
            let m = |p: &piezostep::plan::Plan| p.device.built.mechanics.system().mass;
            assert_eq!(m(&built), m(&scene));
            assert_eq!(v(&built), v(&nominal), "{error}");
        } else {
            assert_ne!(v(&built), v(&nominal), "{error}");
        }
        let m = |p: &piezostep::plan::Plant| {
            let s = p.mechanics.system();
            (s.mass, p.mechanics.friction(), p.mechanics.tilt())
        };
        assert_eq!(
            m(&built.device.nominal),
            m(&nominal.device.nominal),
            "{error}"
        );
    }
    let stage = common::plan("lab/stage.toml", &["imperfections.mass_scale=1.2"]);
    let e = piezostep::job::engine::engine_setup(&stage).err().unwrap();
    assert!(e.to_string().contains("imperfections.mass_scale"), "{e}");
}

/// `--robustness` writes one row per plant error of the table, in JSON and
/// CSV, the nominal row being the plain run's numbers (the same job on the
/// same scene), and every error row differing from it where the error
/// reaches the velocity loop (a short run: 60 cycles).
#[test]
fn the_robustness_table_has_a_row_per_plant_error() {
    let out = std::env::temp_dir().join(format!("piezostep-robustness-{}", std::process::id()));
    let scene = common::scene_path("tripod_voltage.toml");
    let scene = scene.to_str().unwrap();
    let o = common::piezostep(&[
        "control",
        scene,
        "--velocity",
        "0.015",
        "--robustness",
        "--quiet",
        "--set",
        "control.cycles=60",
        "--set",
        "control.average_cycles=10",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let dir = out.join("control");
    let rows: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("robustness.json")).unwrap())
            .unwrap();
    let rows = rows.as_array().unwrap();
    assert_eq!(rows.len(), piezostep::job::control::ROBUSTNESS_ROWS.len());
    let csv = std::fs::read_to_string(dir.join("robustness.csv")).unwrap();
    assert_eq!(csv.lines().count(), rows.len() + 1);
    let plan = common::plan(
        "tripod_voltage.toml",
        &["control.cycles=60", "control.average_cycles=10"],
    );
    let (r, _) = velocity_job(&plan, 0.015, 1, false, LoopEngine::Rom, &|_| {}).unwrap();
    assert_eq!(rows[0]["label"], "nominal");
    assert_eq!(
        rows[0]["velocity_error"].as_f64().unwrap(),
        r.velocity_error
    );
    for row in &rows[1..] {
        assert!(row["error"].is_null(), "{row}");
        if row["label"] != "reversed command" {
            assert_ne!(row["velocity_error"], rows[0]["velocity_error"], "{row}");
        }
    }
    std::fs::remove_dir_all(&out).ok();
}

/// `erfc(x)` for x ≥ 0 (Numerical Recipes' Chebyshev fit, fractional error
/// below 1.2e-7: ample for a 25 % test).
fn erfc(x: f64) -> f64 {
    let t = 1.0 / (1.0 + 0.5 * x);
    let p = -x * x - 1.26551223
        + t * (1.00002368
            + t * (0.37409196
                + t * (0.09678418
                    + t * (-0.18628806
                        + t * (0.27886807
                            + t * (-1.13520398
                                + t * (1.48851587 + t * (-0.82215223 + t * 0.17087277))))))));
    t * p.exp()
}

/// The hold's hunting when the dead band is near the sensor's noise floor,
/// against a renewal model of the hold. Holding, each sample exits with
/// probability `p = P(|n| > δ) = erfc(δ/(σ√2))` (the error itself ≈ 0
/// against the noise; the ADC's 1.5 nm quantum adds q²/12, 2 % of σ² here),
/// so a hold lasts `1/p` samples. Scanning, the hold returns after
/// `hold_samples = N` consecutive samples inside the window `w` (= δ, the
/// default): `(1 − s^N)/(p s^N)` samples on average, `s = 1 − p`. The
/// fraction of time held is then `s^N`, and one hunting cycle lasts
/// `1/(p s^N)` samples. On the lab stage at σ = 3 nm against the 5 nm band
/// (1 s of hold): predicted 0.134 held, episodes of 0.52 ms, a cycle of
/// 3.9 ms; measured (seeds 1–3) 0.12–0.14, 0.51–0.59 ms, 4.2–4.8 ms. Tested
/// within 25 %.
#[test]
fn the_hold_hunts_as_its_renewal_model_predicts() {
    let sigma = 3e-9;
    let plan = common::plan(
        "lab/stage.toml",
        &[
            "instrument.sensor.noise=3e-9",
            "control.duration=1.0",
            "control.seed=1",
        ],
    );
    let (r, rec) = position_job(&plan, 20e-6, 5e-9, 1, LoopEngine::Rom, &|_| {}).unwrap();
    let s = &r.settings;
    assert_eq!(s.dead_band, s.window);
    let h = s.sample_time;
    let p = erfc(s.dead_band / (sigma * std::f64::consts::SQRT_2));
    let held = (1.0 - p).powi(s.hold_samples as i32);
    let (episode, cycle) = (h / p, h / (p * held));
    // The record after the first hold.
    let first = rec
        .cycles
        .iter()
        .position(|c| c.mode == Mode::Hold)
        .unwrap();
    let after = &rec.cycles[first..];
    let total: f64 = after.iter().map(|c| c.duration).sum();
    let holding: f64 = after
        .iter()
        .filter(|c| c.mode == Mode::Hold)
        .map(|c| c.duration)
        .sum();
    let starts: Vec<f64> = after
        .windows(2)
        .filter(|w| w[1].mode == Mode::Hold && w[0].mode != Mode::Hold)
        .map(|w| w[1].time)
        .collect();
    assert!(starts.len() > 100, "{} hunting cycles", starts.len());
    let measured_cycle = (starts[starts.len() - 1] - starts[0]) / (starts.len() - 1) as f64;
    let measured_episode = holding / (starts.len() + 1) as f64;
    for (what, measured, predicted) in [
        ("held fraction", holding / total, held),
        ("hold episode", measured_episode, episode),
        ("hunting cycle", measured_cycle, cycle),
    ] {
        assert!(
            (measured / predicted - 1.0).abs() < 0.25,
            "{what}: measured {measured:e}, predicted {predicted:e}"
        );
    }
}
