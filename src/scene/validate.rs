//! Physical validation of a typed scene. Each rule states what is allowed.

use super::load::SceneError;
use super::schema::{DeviceKind, Engine, InputName, Scene, TipMode};
use crate::waveform::{Waveform, WaveformError};
use std::path::Path;

/// Largest engine step times the fastest voltage-driven tip mode, ω dt (rad):
/// the co-simulated tip lags its friction forcing by one step, an error
/// first order in ω dt (the tripod's legs, ω = 1501 rad/s: v̄ +0.3, +0.6,
/// +1.5, +2.7 % off the ROM at ω dt = 0.0075, 0.015, 0.045, 0.075 with
/// the dc input; −50 % at 0.15 with event location). 0.05 keeps that
/// error near 1.5 % and both shipped voltage scenes (0.015 and 0.039).
pub const TIP_MODE_STEP: f64 = 0.05;

/// Most base steps one 3-D run may keep (its per-step logs, ~150 bytes a
/// step: ≈ 0.6 GB). The shipped scenes take 3 × 10³ (tripod) to
/// 4 × 10⁵ (a fixed 1e-6 s stage) steps.
pub const MAX_ENGINE_STEPS: usize = 4_000_000;
/// Most logged frames (contacts and body poses, ≲ 1 kB each) of one 3-D
/// run: steps / engine.log_every.
pub const MAX_ENGINE_FRAMES: usize = 500_000;

/// Largest positive quantity a scene may hold in SI units: far beyond any
/// stepper (a 1e12 kg stage, a 1e12 rad/s mode), small enough that the
/// products the models form of several of them stay finite (1e308 kg made
/// M g sin θ infinite, and infinity × 0 made it NaN).
pub const MAX_QUANTITY: f64 = 1e12;

/// The sections whose keys describe the plant as built: the keys an
/// ensemble may scatter (the drive, inputs and settings are the
/// experimenter's, the same every run).
pub const PLANT_SECTIONS: [&str; 5] =
    ["friction.", "track.", "tripod.", "stage.", "imperfections."];

struct Checker<'a> {
    path: &'a Path,
    scene: &'a Scene,
}

impl Checker<'_> {
    fn check(&self, key: &str, value: f64, ok: bool, allowed: &str) -> Result<(), SceneError> {
        if ok && value.is_finite() {
            Ok(())
        } else {
            Err(SceneError::Invalid {
                path: self.path.to_path_buf(),
                key: key.to_string(),
                // The value the scene holds at the key (an array as a
                // whole, not its length or a difference of its elements);
                // a rule on a derived number shows that number.
                value: self
                    .scene
                    .value_text(key)
                    .unwrap_or_else(|| crate::text::short_number(value)),
                allowed: allowed.to_string(),
            })
        }
    }
    /// A positive quantity, at most [`MAX_QUANTITY`]: a product of a few
    /// such values (M g sin θ, μ N, ω² m) stays finite.
    fn positive(&self, key: &str, value: f64, unit: &str) -> Result<(), SceneError> {
        self.check(
            key,
            value,
            value > 0.0 && value <= MAX_QUANTITY,
            &format!("a number > 0 {unit} and ≤ {MAX_QUANTITY:e}").replace("  ", " "),
        )
    }
    /// An integer in `min ..= max`. Every count has a ceiling: a count
    /// sizes allocations and loops, and an absurd one (say 2⁶³ − 1) must be
    /// refused by name rather than abort the process on allocation.
    fn count(&self, key: &str, value: usize, min: usize, max: usize) -> Result<(), SceneError> {
        self.check(
            key,
            value as f64,
            (min..=max).contains(&value),
            &format!("an integer from {min} to {max}"),
        )
    }
}

impl Scene {
    /// The friction law's parameters (checked whichever law is chosen, so
    /// that a bad value is refused before a law that reads it is picked).
    fn validate_friction_law(&self, c: &Checker) -> Result<(), SceneError> {
        let f = &self.friction;
        let bounded = |key: &str, v: f64, lo: f64, hi: f64, allowed: &str| {
            c.check(key, v, v > lo && v <= hi, allowed)
        };
        bounded(
            "friction.sigma0",
            f.sigma0,
            0.0,
            1e12,
            "a bristle stiffness > 0 and ≤ 1e12 N/m",
        )?;
        let damping = "a damping ≥ 0 and ≤ 1e9 N s/m";
        for (key, v) in [
            ("friction.sigma1", f.sigma1),
            ("friction.sigma2", Some(f.sigma2)),
        ] {
            if let Some(v) = v {
                c.check(key, v, (0.0..=1e9).contains(&v), damping)?;
            }
        }
        bounded(
            "friction.stribeck_velocity",
            f.stribeck_velocity,
            0.0,
            10.0,
            "a velocity > 0 and ≤ 10 m/s (v_s = 0 would make the Stribeck curve a jump)",
        )?;
        bounded(
            "friction.stribeck_exponent",
            f.stribeck_exponent,
            0.0,
            10.0,
            "an exponent δ > 0 and ≤ 10",
        )?;
        bounded(
            "friction.breakaway_ratio",
            f.breakaway_ratio,
            0.0,
            0.999,
            "z_ba / z_ss, > 0 and < 1",
        )?;
        if let Some(v) = f.stick_velocity {
            bounded(
                "friction.stick_velocity",
                v,
                0.0,
                10.0,
                "a velocity > 0 and ≤ 10 m/s",
            )?;
        }
        let tol = self.simulation.bristle_tolerance;
        c.check(
            "simulation.bristle_tolerance",
            tol,
            (1e-13..=1e-3).contains(&tol),
            "a relative error per step from 1e-13 to 1e-3",
        )
    }

    /// Check every value against what the physics and the numerics allow.
    pub fn validate(&self, path: &Path) -> Result<(), SceneError> {
        self.validate_rom(path)?;
        match &self.engine {
            Some(e) => self.validate_engine_step(&Checker { path, scene: self }, e),
            None => Ok(()),
        }
    }

    /// [`validate`](Self::validate) without the 3-D engine's step bounds
    /// (`engine.dt` against the drive period and the voltage-driven tips'
    /// fastest mode, `engine.min_dt`): the checks of a scene that only the
    /// reduced-order model runs (`explain`, a ROM calibration), which never
    /// steps the engine. Every other `[engine]` value is still checked: the
    /// ROM reads `engine.friction_scale` and `engine.tips`.
    pub fn validate_rom(&self, path: &Path) -> Result<(), SceneError> {
        let c = Checker { path, scene: self };
        if let Some(name) = &self.name {
            if let Err(why) = crate::text::check_file_name(name) {
                return Err(SceneError::Schema {
                    path: path.to_path_buf(),
                    key: "name".into(),
                    message: why,
                });
            }
        }
        let d = &self.drive;
        c.check(
            "drive.frequency",
            d.frequency,
            (1e-3..=1e6).contains(&d.frequency),
            "a frequency from 1e-3 to 1e6 Hz (a period from 1 µs to 1000 s)",
        )?;
        c.check(
            "drive.skew",
            d.skew,
            d.skew >= 0.01 && d.skew <= 0.99,
            "t_n/T between 0.01 and 0.99",
        )?;
        c.check(
            "drive.amplitude",
            d.amplitude,
            d.amplitude >= 1e-12 && d.amplitude < 0.1,
            "from 1e-12 m (peak-to-peak) to below 0.1 m: piezo strokes are µm to mm",
        )?;
        c.check(
            "drive.direction",
            d.direction,
            d.direction == 1.0 || d.direction == -1.0,
            "1 or -1",
        )?;
        c.check(
            "drive.phase",
            d.phase,
            (0.0..=1.0).contains(&d.phase),
            "a fraction of a period, 0 ≤ φ ≤ 1",
        )?;
        if let Err(WaveformError::Invalid {
            name,
            value,
            allowed,
        }) = Waveform::poly5(d.frequency, d.skew, d.amplitude)
        {
            c.check(&format!("drive.{name}"), value, false, allowed)?;
        }
        let f = &self.friction;
        c.positive("friction.mu_k", f.mu_k, "")?;
        c.check(
            "friction.mu_s",
            f.mu_s,
            f.mu_s >= f.mu_k,
            &format!("μ_s ≥ μ_k = {}", f.mu_k),
        )?;
        self.validate_friction_law(&c)?;
        c.check(
            "track.tilt",
            self.track.tilt,
            self.track.tilt.abs() < std::f64::consts::FRAC_PI_2,
            "|tilt| < π/2 rad",
        )?;
        match self.device {
            DeviceKind::Tripod => self.validate_tripod(&c),
            DeviceKind::Stage => self.validate_stage(&c),
        }?;
        self.validate_numerics(&c)?;
        if self.voltage_driven() {
            self.validate_voltage(&c)?;
        }
        if let Some(s) = &self.scan {
            c.positive("scan.y_trans", s.y_trans, "m")?;
            c.count("scan.legs", s.legs, 1, 10_000)?;
        }
        // Before the engine: its step bound reads the tips' modes scaled
        // by the imperfections.
        self.validate_imperfections(&c)?;
        if let Some(e) = &self.engine {
            self.validate_engine(&c, e)?;
        }
        if let Some(i) = &self.instrument {
            i.check(1.0 / d.frequency)
                .map_err(|e| SceneError::Invalid {
                    path: path.to_path_buf(),
                    value: self
                        .value_text(&e.key)
                        .unwrap_or_else(|| "(missing)".into()),
                    key: e.key,
                    allowed: e.allowed,
                })?;
        }
        if let Some(k) = &self.control {
            k.check(1.0 / d.frequency)
                .map_err(|e| SceneError::Invalid {
                    path: path.to_path_buf(),
                    key: e.key,
                    value: e.value,
                    allowed: e.allowed,
                })?;
        }
        if let Some(r) = &self.release {
            c.check(
                "release.time",
                r.time,
                r.time.abs() < 1e3,
                "a finite time, s",
            )?;
            c.check(
                "release.start",
                r.start,
                r.start.abs() < 1e3,
                "a finite position, m",
            )?;
            c.positive("release.duration", r.duration, "s")?;
        }
        for key in self.sensitivity_keys() {
            if let Err(why) = self.try_scaled(&key, 1.0) {
                return Err(SceneError::Invalid {
                    path: path.to_path_buf(),
                    key: "analysis.sensitivity_keys".into(),
                    value: format!("\"{key}\""),
                    allowed: format!("numeric scene keys ({why})"),
                });
            }
        }
        if let Some(e) = &self.ensemble {
            self.validate_ensemble(&c, e)?;
        }
        Ok(())
    }

    /// `[ensemble]`: the count, the start's size, and each scatter entry
    /// a distinct numeric plant key with a σ in range.
    fn validate_ensemble(&self, c: &Checker, e: &crate::scene::Ensemble) -> Result<(), SceneError> {
        c.count("ensemble.runs", e.runs, 2, 256)?;
        c.check(
            "ensemble.initial_state",
            e.initial_state,
            (0.0..=1.0).contains(&e.initial_state),
            "a fraction of each state component's scale, 0 … 1 (0: every run from rest)",
        )?;
        let bad = |i: usize, field: &str, value: String, allowed: String| SceneError::Invalid {
            path: c.path.to_path_buf(),
            key: format!("ensemble.scatter[{i}].{field}"),
            value,
            allowed,
        };
        for (i, s) in e.scatter.iter().enumerate() {
            let plant = PLANT_SECTIONS.iter().any(|p| s.key.starts_with(p));
            let numeric = self.numeric_value(&s.key);
            if !plant || numeric.is_err() || self.is_integer_key(&s.key) {
                let why = numeric.err().map_or(String::new(), |w| format!(" ({w})"));
                return Err(bad(
                    i,
                    "key",
                    format!("\"{}\"", s.key),
                    format!(
                        "a numeric, non-integer key of the plant, under {}{why}",
                        PLANT_SECTIONS.join(", ")
                    ),
                ));
            }
            if e.scatter[..i].iter().any(|o| o.key == s.key) {
                return Err(bad(
                    i,
                    "key",
                    format!("\"{}\"", s.key),
                    "each key once".into(),
                ));
            }
            if !(s.sigma.is_finite() && (0.0..=0.25).contains(&s.sigma)) {
                return Err(bad(
                    i,
                    "sigma",
                    s.sigma.to_string(),
                    "a relative standard deviation, 0 … 0.25".into(),
                ));
            }
        }
        Ok(())
    }

    fn validate_tripod(&self, c: &Checker) -> Result<(), SceneError> {
        let t = &self.tripod;
        c.positive("tripod.total_mass", t.total_mass, "kg")?;
        c.check(
            "tripod.leg_mass",
            t.leg_mass,
            t.leg_mass > 0.0 && 3.0 * t.leg_mass < t.total_mass,
            &format!("0 < 3 × leg_mass < total_mass = {} kg", t.total_mass),
        )?;
        if self.voltage_driven() {
            let l = &t.leg;
            c.positive("tripod.leg.omega", l.omega, "rad/s")?;
            c.check(
                "tripod.leg.zeta",
                l.zeta,
                l.zeta >= 0.0,
                "a damping ratio ≥ 0",
            )?;
            c.check("tripod.leg.k1", l.k1, true, "a finite number")?;
            c.check("tripod.leg.k2", l.k2, true, "a finite number")?;
            c.check(
                "tripod.leg.k3",
                l.k3,
                l.k3 != 0.0,
                "a finite, non-zero gain in m/(V s²)",
            )?;
            let factor = 1.0 + l.k1 + l.k2 * t.total_mass / 3.0;
            c.check(
                "tripod.leg.k2",
                l.k2,
                factor > 0.0,
                &format!("1 + K₁ + K₂ M_t/3 > 0 (the stick phase's inertia); it is {factor}"),
            )?;
        }
        Ok(())
    }

    fn validate_stage(&self, c: &Checker) -> Result<(), SceneError> {
        let s = &self.stage;
        c.positive("stage.mass", s.mass, "kg")?;
        c.check(
            "stage.contact_angle",
            s.contact_angle,
            s.contact_angle > 0.0 && s.contact_angle <= std::f64::consts::FRAC_PI_2,
            "0 < γ_c ≤ π/2 rad (angle of the contact normal from horizontal)",
        )?;
        if let Some(p) = s.preload {
            for (i, load) in p.iter().enumerate() {
                c.check(
                    &format!("stage.preload[{i}]"),
                    *load,
                    *load >= 0.0,
                    "a load ≥ 0 N",
                )?;
            }
            c.check(
                "stage.preload",
                p[0] + p[1],
                p[0] + p[1] > 0.0,
                "at least one actuator carrying load",
            )?;
        }
        if self.voltage_driven() {
            let k = &s.stack;
            for (i, w) in k.omega.iter().enumerate() {
                c.positive(&format!("stage.stack.omega[{i}]"), *w, "rad/s")?;
            }
            c.check(
                "stage.stack.zeta",
                k.zeta,
                k.zeta >= 0.0,
                "a damping ratio ≥ 0",
            )?;
            c.positive("stage.stack.dc_gain", k.dc_gain, "m/V")?;
            c.check(
                "stage.stack.force_gain",
                k.force_gain,
                k.force_gain >= 0.0,
                "1/(effective tip mass) ≥ 0, 1/kg",
            )?;
        }
        Ok(())
    }

    /// The fastest natural frequency of the device's voltage-driven tips,
    /// with the imperfections' `omega_scale`, rad/s.
    fn fastest_tip_mode(&self) -> f64 {
        let scale = self.imperfections.omega_scale;
        match self.device {
            DeviceKind::Tripod => self.tripod.leg.omega * scale[0],
            DeviceKind::Stage => (0..2)
                .map(|i| self.stage.stack.omega[i] * scale[i])
                .fold(0.0, f64::max),
        }
    }

    /// Whether any tip is voltage-driven (device-wide or per actuator).
    pub fn voltage_driven(&self) -> bool {
        let device = match self.device {
            DeviceKind::Tripod => self.tripod.tip,
            DeviceKind::Stage => self.stage.tip,
        };
        let per_actuator = self.engine.as_ref().and_then(|e| e.tips.as_ref());
        device == TipMode::Voltage || per_actuator.is_some_and(|t| t.contains(&TipMode::Voltage))
    }

    fn validate_voltage(&self, c: &Checker) -> Result<(), SceneError> {
        let v = &self.voltage;
        let period = 1.0 / self.drive.frequency;
        let input = match self.device {
            DeviceKind::Tripod => self.tripod.input,
            DeviceKind::Stage => self.stage.input,
        };
        if v.dac_rate == 0.0 {
            c.check(
                "voltage.dac_rate",
                v.dac_rate,
                self.device == DeviceKind::Tripod
                    && !matches!(input, InputName::Optimal | InputName::Lab | InputName::File),
                "> 0 Hz (0 = continuous input: tripod with dc, inverse or inverse+friction only)",
            )?;
        } else {
            c.check(
                "voltage.dac_rate",
                v.dac_rate,
                v.dac_rate * period >= 64.0 && v.dac_rate <= 1e8,
                &format!(
                    "at least 64 samples per drive period ({:e} Hz at {} Hz) and at most 1e8 Hz",
                    64.0 / period,
                    self.drive.frequency
                ),
            )?;
        }
        if let Some([lo, hi]) = v.range {
            c.check(
                "voltage.range",
                hi - lo,
                lo.is_finite() && hi > lo,
                "[min, max] with min < max, V",
            )?;
        }
        for (i, k) in v.coupling.iter().enumerate() {
            c.check(
                &format!("voltage.coupling[{i}]"),
                *k,
                k.abs() < 1.0,
                "a coupling factor with |κ| < 1",
            )?;
        }
        let o = &v.optimal;
        c.positive("voltage.optimal.q_gain", o.q_gain, "")?;
        c.positive("voltage.optimal.cutoff", o.cutoff, "Hz")?;
        c.count("voltage.optimal.pre_periods", o.pre_periods, 0, 10_000)?;
        c.count("voltage.optimal.periods", o.periods, 1, 10_000)?;
        c.count("voltage.optimal.post_periods", o.post_periods, 0, 10_000)?;
        c.check(
            "voltage.optimal.periods",
            o.periods as f64,
            o.periods % 2 == 1,
            "an odd number of periods (the central one is played)",
        )?;
        if input == InputName::Lab {
            self.validate_lab(c)?;
        }
        if input == InputName::File && v.file.is_none() {
            return Err(SceneError::Invalid {
                path: c.path.to_path_buf(),
                key: "voltage.file".into(),
                value: "(missing)".into(),
                allowed: "a CSV of time_s, v1_V[, v2_V] over one period when input = \"file\""
                    .into(),
            });
        }
        Ok(())
    }

    /// The engine's step bounds (see [`validate_rom`](Self::validate_rom)).
    fn validate_engine_step(&self, c: &Checker, e: &Engine) -> Result<(), SceneError> {
        let period = 1.0 / self.drive.frequency;
        // Event location steps onto the drive's turning points and cuts
        // steps at every stick/slip switch, so its base step need only
        // sample the smooth stretches between them (the tripod at 140 Hz
        // and dt 1e-4 s: 71 steps per period).
        let (per_period, why) = match e.event_location() {
            Some(_) => (50.0, "≥ 50 steps per period with engine.min_dt"),
            None => (200.0, "the waveform needs ≥ 200 steps per period"),
        };
        c.check(
            "engine.dt",
            e.dt,
            e.dt <= period / per_period,
            &format!(
                "at most T/{per_period} = {:e} s for drive.frequency = {} Hz ({why})",
                period / per_period,
                self.drive.frequency
            ),
        )?;
        if self.voltage_driven() {
            let omega = self.fastest_tip_mode();
            let limit = TIP_MODE_STEP / omega;
            c.check(
                "engine.dt",
                e.dt,
                e.dt <= limit,
                &format!(
                    "at most {TIP_MODE_STEP}/ω = {limit:.3e} s with voltage-driven tips, ω = {omega} rad/s their fastest mode \
                     (the engine step integrates the tip, its friction forcing one step behind: \
                     event location does not refine it, and larger steps were seen 2–50 % off)"
                ),
            )?;
        }
        // The run keeps every base step (`EngineRun::records` and its
        // per-step stick and velocity logs, ~150 bytes a step) and a frame
        // of contacts and body poses every engine.log_every steps (≲ 1 kB):
        // both counts are known here, so the memory budget is checked
        // before the engine starts.
        let steps = e.cycles as f64 * period / e.dt;
        c.check(
            "engine.cycles",
            e.cycles as f64,
            steps <= MAX_ENGINE_STEPS as f64,
            &format!(
                "at most {MAX_ENGINE_STEPS:e} engine steps in a run (engine.cycles × T / engine.dt = {steps:.3e} with engine.dt = {} s; the memory budget)",
                crate::text::short_number(e.dt)
            ),
        )?;
        let frames = steps / e.log_every.max(1) as f64;
        c.check(
            "engine.log_every",
            e.log_every as f64,
            frames <= MAX_ENGINE_FRAMES as f64,
            &format!(
                "a decimation that keeps at most {MAX_ENGINE_FRAMES:e} logged frames ({steps:.3e} steps / engine.log_every = {frames:.3e}; the memory budget)"
            ),
        )?;
        if let Some(min_dt) = e.min_dt {
            c.check(
                "engine.min_dt",
                min_dt,
                min_dt == 0.0 || (min_dt < e.dt && min_dt >= 1e-3 * e.dt),
                &format!(
                    "0 (fixed steps) or a step in [engine.dt/1000, engine.dt) = [{:e}, {:e}) s",
                    1e-3 * e.dt,
                    e.dt
                ),
            )?;
        }
        Ok(())
    }

    fn validate_engine(&self, c: &Checker, e: &Engine) -> Result<(), SceneError> {
        c.positive("engine.dt", e.dt, "s")?;
        c.count("engine.cycles", e.cycles, 2, 1_000_000)?;
        c.check(
            "engine.settle_time",
            e.settle_time,
            e.settle_time >= 0.0,
            "a time ≥ 0 s",
        )?;
        c.count("engine.solver_iterations", e.solver_iterations, 1, 1000)?;
        c.positive("engine.contact_frequency", e.contact_frequency, "Hz")?;
        c.positive("engine.contact_damping", e.contact_damping, "")?;
        c.check(
            "engine.prediction_distance",
            e.prediction_distance,
            e.prediction_distance > 0.0 && e.prediction_distance <= 0.02,
            "a gap in (0, 0.02] m (Rapier's own default is 0.02 m)",
        )?;
        c.count("engine.log_every", e.log_every, 1, 1_000_000_000)?;
        c.check(
            "engine.payload_mass",
            e.payload_mass,
            e.payload_mass >= 0.0,
            "a mass ≥ 0 kg",
        )?;
        for (i, x) in e.payload_offset.iter().enumerate() {
            c.check(
                &format!("engine.payload_offset[{i}]"),
                *x,
                x.abs() < 1.0,
                "an offset within ±1 m",
            )?;
        }
        c.check(
            "track.roll",
            self.track.roll,
            self.track.roll.abs() < std::f64::consts::FRAC_PI_2,
            "|roll| < π/2 rad",
        )?;
        let n = e.actuators.len();
        c.check(
            "engine.actuators",
            n as f64,
            n > 0,
            "at least one prismatic joint name",
        )?;
        let per_actuator: [(&str, Option<&Vec<f64>>); 2] = [
            ("engine.friction_scale", e.friction_scale.as_ref()),
            ("engine.radius_scale", e.radius_scale.as_ref()),
        ];
        for (key, list) in per_actuator {
            if let Some(list) = list {
                c.check(
                    key,
                    list.len() as f64,
                    list.len() == n,
                    &format!("one value per actuator ({n})"),
                )?;
                for (i, x) in list.iter().enumerate() {
                    c.check(
                        &format!("{key}[{i}]"),
                        *x,
                        *x > 0.0 && *x <= 2.0,
                        "a factor in (0, 2]",
                    )?;
                }
            }
        }
        if let Some(tips) = &e.tips {
            c.check(
                "engine.tips",
                tips.len() as f64,
                tips.len() == n,
                &format!("one of \"kinematic\" or \"voltage\" per actuator ({n})"),
            )?;
        }
        if let Some(sig) = &e.signals {
            c.check(
                "engine.signals",
                sig.len() as f64,
                sig.len() == n,
                &format!("one signal per actuator ({n})"),
            )?;
            for (i, s) in sig.iter().enumerate() {
                c.check(
                    &format!("engine.signals[{i}]"),
                    *s as f64,
                    *s == 1 || *s == 2,
                    "1 or 2",
                )?;
            }
        }
        Ok(())
    }

    fn validate_lab(&self, c: &Checker) -> Result<(), SceneError> {
        let l = &self.voltage.lab;
        c.count("voltage.lab.pre_periods", l.pre_periods, 0, 100_000)?;
        c.count("voltage.lab.periods", l.periods, 1, 100_000)?;
        c.count("voltage.lab.post_periods", l.post_periods, 0, 100_000)?;
        c.count("voltage.lab.fft_points", l.fft_points, 16, 1 << 24)?;
        let total = l.pre_periods + l.periods + l.post_periods;
        c.check(
            "voltage.lab.keep",
            l.keep[1] as f64,
            l.keep[0] < l.keep[1] && l.keep[1] <= total,
            &format!("[first, end) periods with first < end ≤ the window's {total}"),
        )?;
        c.check(
            "voltage.lab.fft_points",
            l.fft_points as f64,
            l.fft_points >= 16 * total,
            &format!("at least 16 points per period of the {total}-period window"),
        )?;
        c.count("voltage.lab.prefilter_order", l.prefilter_order, 1, 16)?;
        let nyquist = 0.5 * l.fft_points as f64 * self.drive.frequency / total as f64;
        c.check(
            "voltage.lab.prefilter_cutoff",
            l.prefilter_cutoff,
            l.prefilter_cutoff > 0.0 && l.prefilter_cutoff < nyquist,
            &format!("between 0 and the FFT grid's Nyquist frequency {nyquist:.0} Hz"),
        )?;
        c.positive("voltage.lab.dc_from", l.dc_from, "Hz")
    }

    fn validate_imperfections(&self, c: &Checker) -> Result<(), SceneError> {
        let m = &self.imperfections;
        for i in 0..2 {
            let key = format!("imperfections.gain[{i}]");
            c.check(
                &key,
                m.gain[i],
                m.gain[i] > 0.0 && m.gain[i] <= 2.0,
                "a factor in (0, 2]",
            )?;
            let key = format!("imperfections.omega_scale[{i}]");
            let w = m.omega_scale[i];
            c.check(&key, w, w > 0.2 && w <= 5.0, "a factor in (0.2, 5]")?;
        }
        c.check(
            "imperfections.phase_error",
            m.phase_error,
            m.phase_error.abs() <= 0.5,
            "a timing error within ±0.5 periods",
        )?;
        if let Some([lo, hi]) = m.amplifier_limit {
            c.check(
                "imperfections.amplifier_limit",
                hi - lo,
                lo.is_finite() && hi > lo,
                "[min, max] with min < max, V",
            )?;
            c.check(
                "imperfections.amplifier_limit",
                self.voltage.dac_rate,
                self.voltage.dac_rate > 0.0,
                "sampled inputs (voltage.dac_rate > 0): a continuous input cannot be clipped",
            )?;
        }
        self.validate_amplifier(c)?;
        for (i, k) in m.coupling.iter().enumerate() {
            let key = format!("imperfections.coupling[{i}]");
            c.check(&key, *k, k.abs() <= 1.0, "a coupling change within ±1")?;
        }
        if m.coupling != [0.0, 0.0] {
            c.check(
                "imperfections.coupling",
                0.0,
                self.voltage.frf.is_none(),
                "parametric coupling only: with a measured voltage.frf the plant's coupling is the table",
            )?;
        }
        c.check(
            "imperfections.mu_k_scale",
            m.mu_k_scale,
            (0.5..=2.0).contains(&m.mu_k_scale),
            "a factor in [0.5, 2]",
        )?;
        let mu_k = self.friction.mu_k * m.mu_k_scale;
        c.check(
            "imperfections.mu_k_scale",
            m.mu_k_scale,
            mu_k <= self.friction.mu_s,
            &format!(
                "a factor that keeps the actual μ_k = {mu_k} at most friction.mu_s = {}",
                self.friction.mu_s
            ),
        )?;
        c.check(
            "imperfections.mass_scale",
            m.mass_scale,
            (0.5..=2.0).contains(&m.mass_scale),
            "a factor in [0.5, 2]",
        )?;
        c.check(
            "imperfections.tilt",
            m.tilt,
            m.tilt.abs() <= 0.2,
            "a tilt error within ±0.2 rad",
        )?;
        self.validate_placement(c)?;
        if !m.is_ideal() && !self.voltage_driven() {
            let ok = m.gain == [1.0, 1.0]
                && m.omega_scale == [1.0, 1.0]
                && m.amplifier_limit.is_none()
                && m.amplifier_current.is_none()
                && m.hysteresis.is_none()
                && m.softening == 0.0
                && m.damping_growth == 0.0
                && m.coupling == [0.0, 0.0];
            c.check(
                "imperfections",
                0.0,
                ok || self.voltage_driven(),
                "gain, omega_scale, amplifier_limit, amplifier_current, hysteresis, softening, damping_growth and coupling act on voltage-driven tips (tip = \"voltage\")",
            )?;
        }
        Ok(())
    }

    /// The amplifier's current limit with the capacitance it drives, and
    /// the piezos' hysteresis: in their documented ranges, on sampled
    /// inputs.
    fn validate_amplifier(&self, c: &Checker) -> Result<(), SceneError> {
        let m = &self.imperfections;
        let sampled = "sampled inputs (voltage.dac_rate > 0): the limit acts sample by sample";
        match (m.amplifier_current, m.piezo_capacitance) {
            (Some(i), Some(cap)) => {
                c.check(
                    "imperfections.amplifier_current",
                    i,
                    i > 0.0 && i <= 10.0,
                    "a current in (0, 10] A",
                )?;
                for (k, x) in cap.iter().enumerate() {
                    let key = format!("imperfections.piezo_capacitance[{k}]");
                    c.check(
                        &key,
                        *x,
                        *x > 0.0 && *x <= 1e-4,
                        "a capacitance in (0, 1e-4] F",
                    )?;
                }
                c.check(
                    "imperfections.amplifier_current",
                    self.voltage.dac_rate,
                    self.voltage.dac_rate > 0.0,
                    sampled,
                )?;
            }
            (Some(_), None) => {
                return Err(SceneError::Invalid {
                    path: c.path.to_path_buf(),
                    key: "imperfections.piezo_capacitance".into(),
                    value: "(missing)".into(),
                    allowed: "[C₁, C₂] in F with amplifier_current: the slew rate is I/C".into(),
                })
            }
            (None, Some(_)) => {
                return Err(SceneError::Invalid {
                    path: c.path.to_path_buf(),
                    key: "imperfections.amplifier_current".into(),
                    value: "(missing)".into(),
                    allowed:
                        "a current in (0, 10] A with piezo_capacitance (alone it has no effect)"
                            .into(),
                })
            }
            (None, None) => {}
        }
        let a = self.drive.amplitude;
        c.check(
            "imperfections.softening",
            m.softening,
            (0.0..=2000.0).contains(&m.softening) && m.softening * a <= 0.5,
            "a drop per metre of drive amplitude in [0, 2000] 1/m, times drive.amplitude at most 0.5",
        )?;
        let zeta = match self.device {
            DeviceKind::Tripod => self.tripod.leg.zeta,
            DeviceKind::Stage => self.stage.stack.zeta,
        };
        c.check(
            "imperfections.damping_growth",
            m.damping_growth,
            (0.0..=1e5).contains(&m.damping_growth) && zeta * (1.0 + m.damping_growth * a) < 1.0,
            "a growth per metre of drive amplitude in [0, 1e5] 1/m, the damped ζ below 1",
        )?;
        if let Some(bw) = &m.hysteresis {
            c.check(
                "imperfections.hysteresis.alpha",
                bw.alpha,
                (0.0..1.0).contains(&bw.alpha),
                "a fraction in [0, 1)",
            )?;
            c.check(
                "imperfections.hysteresis.beta",
                bw.beta,
                bw.beta > 0.0 && bw.beta <= 1.0,
                "a rate in (0, 1] 1/V",
            )?;
            c.check(
                "imperfections.hysteresis.gamma",
                bw.gamma,
                bw.gamma.abs() <= bw.beta,
                "|gamma| ≤ beta, 1/V (the loop must dissipate)",
            )?;
            c.check(
                "imperfections.hysteresis",
                self.voltage.dac_rate,
                self.voltage.dac_rate > 0.0,
                sampled,
            )?;
        }
        Ok(())
    }

    /// Centre-of-mass offset and sphere height errors: finite, and the
    /// stage still resting on both stacks.
    fn validate_placement(&self, c: &Checker) -> Result<(), SceneError> {
        let m = &self.imperfections;
        for (i, x) in m.com_offset.iter().enumerate() {
            let key = format!("imperfections.com_offset[{i}]");
            c.check(&key, *x, x.abs() < 0.1, "an offset within ±0.1 m")?;
        }
        for (i, h) in m.sphere_height.iter().flatten().enumerate() {
            let key = format!("imperfections.sphere_height[{i}]");
            c.check(
                &key,
                *h,
                h.abs() < 0.01,
                "a height error within ±0.01 m (and below the sphere's radius)",
            )?;
        }
        if self.device == DeviceKind::Stage {
            let s = &self.stage;
            c.positive("stage.stack_spacing", s.stack_spacing, "m")?;
            let weight = s.mass * crate::rom::GRAVITY * self.track.tilt.cos();
            let loads =
                crate::rom::stage::lever_loads(s.preload, weight, m.com_offset[1], s.stack_spacing);
            c.check(
                "imperfections.com_offset[1]",
                m.com_offset[1],
                loads.iter().all(|&p| p >= 0.0),
                &format!("an offset that leaves both stacks loaded (loads {:.3e}, {:.3e} N; the lever is stage.stack_spacing = {} m)", loads[0], loads[1], s.stack_spacing),
            )?;
            self.validate_stage_geometry(c, weight, m.com_offset[1])?;
        }
        Ok(())
    }

    /// Model B's stage geometry: the travel leaves both stacks loaded, and
    /// the friction's pitch moment (`stage.com_height`) cannot unload one.
    fn validate_stage_geometry(
        &self,
        c: &Checker,
        weight: f64,
        offset: f64,
    ) -> Result<(), SceneError> {
        let s = &self.stage;
        let loads =
            crate::rom::stage::lever_loads(s.preload, weight, offset + s.travel, s.stack_spacing);
        c.check(
            "stage.travel",
            s.travel,
            s.travel.is_finite() && loads.iter().all(|&p| p >= 0.0),
            &format!("a displacement that leaves both stacks loaded (loads {:.3e}, {:.3e} N with imperfections.com_offset[1] = {offset} m over stage.stack_spacing = {} m)", loads[0], loads[1], s.stack_spacing),
        )?;
        let h = s.com_height;
        c.check(
            "stage.com_height",
            h,
            h.is_finite() && h >= 0.0,
            "a height ≥ 0 m",
        )?;
        if h == 0.0 {
            return Ok(());
        }
        // The static coefficient of the more worn stack (engine.friction_scale,
        // which model B applies per stack).
        let wear = self
            .engine
            .as_ref()
            .and_then(|e| e.friction_scale.as_ref())
            .and_then(|f| Some(f.first()?.max(*f.get(1)?)))
            .unwrap_or(1.0);
        let shift = crate::rom::stage::largest_pitch_shift(
            h,
            s.stack_spacing,
            self.friction.mu_s * wear,
            loads,
            s.contact_angle,
        );
        let least = loads[0].min(loads[1]);
        c.check(
            "stage.com_height",
            h,
            shift < least,
            &format!("a height at which the largest static friction's moment ({shift:.3e} N moved between the stacks) leaves both loaded (the lesser carries {least:.3e} N)"),
        )?;
        let coulomb = self.friction.law == crate::scene::schema::LawName::Coulomb;
        c.check(
            "stage.com_height",
            h,
            coulomb && !self.voltage_driven(),
            "0 unless stage.tip = \"kinematic\" and friction.law = \"coulomb\" (loads that follow the friction are implemented for model B's exact Coulomb integrator only)",
        )
    }

    fn validate_numerics(&self, c: &Checker) -> Result<(), SceneError> {
        let s = &self.simulation;
        c.count("simulation.max_cycles", s.max_cycles, 3, 10_000_000)?;
        c.check(
            "simulation.steady_tolerance",
            s.steady_tolerance,
            s.steady_tolerance > 0.0 && s.steady_tolerance < 1.0,
            "a fraction between 0 and 1",
        )?;
        c.count(
            "simulation.samples_per_cycle",
            s.samples_per_cycle,
            16,
            1_000_000,
        )?;
        let a = &self.analysis;
        c.count("analysis.poincare_points", a.poincare_points, 3, 100_000)?;
        c.count("analysis.poincare_shifts", a.poincare_shifts, 1, 10_000)?;
        if let Some([lo, hi]) = a.poincare_region {
            c.check(
                "analysis.poincare_region",
                hi - lo,
                lo.is_finite() && hi > lo,
                "[X_min, X_max] with X_min < X_max, m/s",
            )?;
        }
        c.check(
            "analysis.settling_threshold",
            a.settling_threshold,
            a.settling_threshold > 0.0 && a.settling_threshold < 1.0,
            "a fraction between 0 and 1",
        )?;
        c.check(
            "analysis.sensitivity_step",
            a.sensitivity_step,
            a.sensitivity_step > 0.0 && a.sensitivity_step < 0.5,
            "a relative change between 0 and 0.5",
        )
    }
}
