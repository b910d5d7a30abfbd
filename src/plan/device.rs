//! The device plant: `device`, `friction`, `track`, `tripod.*`, `stage.*`,
//! `voltage.coupling`/`voltage.frf` and `[imperfections]`. Resolved twice:
//! as designed (what the feedforward knows) and as built (what runs).

use super::{drive, Plan, PlanError};
use crate::piezo::TipModel;
use crate::rom::friction::{FrictionLaw, LawKind};
use crate::rom::stage::{stage_system, StageParams};
use crate::rom::stepper::{stepper_system, StepperParams};
use crate::rom::FrictionSystem;
use crate::scene::{DeviceKind, LawName, Scene, TipMode};
use std::path::{Path, PathBuf};

/// The mechanics of model A or B with prescribed tips.
#[derive(Clone, Copy, Debug)]
pub enum Mechanics {
    /// Model A: the tripod on its track.
    Tripod(StepperParams),
    /// Model B: the stage on its two stacks.
    Stage(StageParams),
}

impl Mechanics {
    /// Which device.
    pub fn kind(&self) -> DeviceKind {
        match self {
            Mechanics::Tripod(_) => DeviceKind::Tripod,
            Mechanics::Stage(_) => DeviceKind::Stage,
        }
    }

    /// The 1-D friction system with prescribed tip motion.
    pub fn system(&self) -> FrictionSystem {
        match self {
            Mechanics::Tripod(p) => stepper_system(p),
            Mechanics::Stage(p) => stage_system(p),
        }
    }

    /// Track tilt θ, rad.
    pub fn tilt(&self) -> f64 {
        match self {
            Mechanics::Tripod(p) => p.tilt,
            Mechanics::Stage(p) => p.tilt,
        }
    }

    /// Kinetic and static friction coefficients (μ_k, μ_s).
    pub fn friction(&self) -> (f64, f64) {
        match self {
            Mechanics::Tripod(p) => (p.mu_k, p.mu_s),
            Mechanics::Stage(p) => (p.mu_k, p.mu_s),
        }
    }
}

/// Where the actuators' cross coupling comes from.
#[derive(Clone, Debug, PartialEq)]
pub enum CouplingSource {
    /// No coupling (the tripod's one signal, or κ = 0).
    None,
    /// Inertial coupling `[κ₁₂, κ₂₁]` (`voltage.coupling`).
    Inertial([f64; 2]),
    /// A measured table (`voltage.frf`).
    Measured {
        /// The file, resolved against the scene file.
        file: PathBuf,
        /// As the scene names it (for reports).
        name: String,
    },
}

/// The actuators as a linear plant, one tip per signal.
#[derive(Clone, Debug, PartialEq)]
pub struct Actuators {
    /// Each signal's modal tip.
    pub tips: Vec<TipModel>,
    /// Cross coupling.
    pub coupling: CouplingSource,
}

/// What stands between the amplifier's command and the actuator: signal 2
/// late by `phase_error` periods, and the amplifier's output limits.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Playback {
    /// Delay of signal 2, periods.
    pub phase_error: f64,
    /// Amplifier output limits `[low, high]`, V.
    pub amplifier_limit: Option<[f64; 2]>,
    /// Each signal's slew-rate limit (amplifier current over the piezo's
    /// capacitance), V/s.
    pub slew_rate: Option<[f64; 2]>,
    /// The piezos' hysteresis.
    pub hysteresis: Option<crate::piezo::BoucWen>,
}

/// One plant: everything the reduced-order device is built from.
#[derive(Clone, Debug)]
pub struct Plant {
    /// Mechanics with prescribed tips (drive and phase included).
    pub mechanics: Mechanics,
    /// Tip mode of each contact of the reduced-order model.
    pub rom_tips: Vec<TipMode>,
    /// Each signal's tip dynamics, voltage gain included.
    pub tips: Vec<TipModel>,
    /// The actuators as the coupling model sees them (natural frequencies
    /// and coupling of this plant, gains nominal).
    pub actuators: Actuators,
    /// Amplifier delay and limits.
    pub playback: Playback,
    /// Phase of signal 2 as built, periods.
    pub phase: f64,
    /// Centre-of-mass shift [x, y] of the moving body, m (model B takes y).
    pub com_offset: [f64; 2],
    /// The friction law of the reduced-order model.
    pub law: LawPlan,
}

/// The reduced-order model's friction law (`friction.law` and its
/// parameters), and how a bristle law is integrated.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LawPlan {
    /// The law with every parameter resolved.
    pub law: FrictionLaw,
    /// Bristle laws: sticking is reported below this sliding speed, m/s.
    pub stick_velocity: f64,
    /// Bristle laws: relative error per Rosenbrock step, –.
    pub tolerance: f64,
}

impl Plant {
    /// Which device.
    pub fn kind(&self) -> DeviceKind {
        self.mechanics.kind()
    }

    /// Tip dynamics on signal index `signal` (the tripod's three legs share
    /// one signal and one model).
    pub fn tip_model(&self, signal: usize) -> TipModel {
        self.tips[signal.min(self.tips.len() - 1)]
    }

    /// Whether any reduced-order tip is voltage-driven.
    pub fn voltage_driven(&self) -> bool {
        self.rom_tips.contains(&TipMode::Voltage)
    }
}

/// The device as designed and as built.
#[derive(Clone, Debug)]
pub struct DevicePlan {
    /// The nominal plant: what the feedforward is designed for.
    pub nominal: Plant,
    /// The plant with its `[imperfections]`: what is simulated.
    pub built: Plant,
    /// The device's tip mode (`tripod.tip` / `stage.tip`), the default of
    /// every engine actuator.
    pub tip: TipMode,
    /// Height error of each tip sphere, m (3-D only).
    pub sphere_height: Option<Vec<f64>>,
}

impl DevicePlan {
    /// Which device.
    pub fn kind(&self) -> DeviceKind {
        self.nominal.kind()
    }
}

/// Resolve the device of `scene` (read from `path`).
pub fn resolve(scene: &Scene, path: &Path) -> Result<DevicePlan, PlanError> {
    let m = &scene.imperfections;
    let built = built_plant(scene, path)?;
    Ok(DevicePlan {
        nominal: nominal_plant(&built, scene, path)?,
        tip: device_tip(scene),
        sphere_height: m.sphere_height.clone(),
        built,
    })
}

/// The plant as designed: the scene without the imperfections of its
/// actuators and amplifier, and without the friction, mass and tilt
/// errors (what a controller designed on it does not know). The mass
/// distribution (`com_offset`) is kept:
/// model B's steady loads, from which `V_friction` is designed, and the
/// held-on-track check see the body as built.
fn nominal_plant(built: &Plant, scene: &Scene, path: &Path) -> Result<Plant, PlanError> {
    let mut nominal = scene.clone();
    nominal.imperfections = crate::scene::Imperfections {
        com_offset: built.com_offset,
        ..Default::default()
    };
    built_plant(&nominal, path)
}

/// The plant as built: the natural frequency and voltage gain of each
/// actuator and the coupling changed by `[imperfections]`, and for
/// prescribed tips the phase error added to the drive's phase (voltage
/// tips get it as a late signal 2, see [`Playback`]).
pub fn built_plant(scene: &Scene, path: &Path) -> Result<Plant, PlanError> {
    let m = &scene.imperfections;
    let rom_tips = rom_tip_modes(scene);
    let drive = drive::resolve(scene)?;
    let com_offset = m.com_offset;
    let phase = if rom_tips.contains(&TipMode::Voltage) || m.phase_error == 0.0 {
        drive.phase
    } else {
        (drive.phase + m.phase_error).rem_euclid(1.0)
    };
    Ok(Plant {
        mechanics: mechanics(scene, drive.waveform, phase, com_offset[1]),
        com_offset,
        tips: tip_models(scene, m.gain),
        actuators: Actuators {
            tips: tip_models(scene, [1.0, 1.0]),
            coupling: coupling(scene, path),
        },
        rom_tips,
        phase,
        law: law(scene),
        playback: Playback {
            phase_error: m.phase_error,
            amplifier_limit: m.amplifier_limit,
            slew_rate: m
                .amplifier_current
                .zip(m.piezo_capacitance)
                .map(|(i, c)| c.map(|c| crate::piezo::amplifier::slew_rate(i, c))),
            hysteresis: m.hysteresis,
        },
    })
}

/// `friction.law` with its parameters, defaults filled in (see the keys'
/// documentation for their sources).
fn law(scene: &Scene) -> LawPlan {
    let f = &scene.friction;
    let kind = match f.law {
        LawName::Coulomb => LawKind::Coulomb,
        LawName::Stribeck => LawKind::Stribeck,
        LawName::Dahl => LawKind::Dahl,
        LawName::Lugre => LawKind::LuGre,
        LawName::Elastoplastic => LawKind::ElastoPlastic,
    };
    let mass = match scene.device {
        DeviceKind::Tripod => scene.tripod.total_mass,
        DeviceKind::Stage => scene.stage.mass,
    };
    let sigma0 = f.sigma0;
    // Dahl's own law has no σ₁; undamped, the bristle rings at √(σ₀/M)
    // between transitions (the lab stage under Dahl took minutes to settle
    // instead of 15 s), so every bristle law gets the same default.
    let default_damping = (sigma0 * mass).sqrt();
    let stribeck_velocity = f.stribeck_velocity;
    LawPlan {
        law: FrictionLaw {
            kind,
            sigma0,
            sigma1: f.sigma1.unwrap_or(default_damping),
            sigma2: f.sigma2,
            stribeck_velocity,
            stribeck_exponent: f.stribeck_exponent,
            breakaway_ratio: f.breakaway_ratio,
        },
        stick_velocity: f.stick_velocity.unwrap_or(stribeck_velocity),
        tolerance: scene.simulation.bristle_tolerance,
    }
}

/// Model A or B of the scene, signal 2 at `phase`, the centre of mass
/// `com_offset_y` off centre (model B).
fn mechanics(
    scene: &Scene,
    drive: crate::waveform::Waveform,
    phase: f64,
    com_offset_y: f64,
) -> Mechanics {
    let (f, t) = (&scene.friction, &scene.track);
    // The friction, mass and tilt errors of `[imperfections]` (1, 1 and 0
    // for the nominal plant).
    let m = &scene.imperfections;
    let (mu_k, tilt) = (f.mu_k * m.mu_k_scale, t.tilt + m.tilt);
    match scene.device {
        DeviceKind::Tripod => Mechanics::Tripod(StepperParams {
            total_mass: scene.tripod.total_mass * m.mass_scale,
            mu_k,
            mu_s: f.mu_s,
            tilt,
            drive,
        }),
        DeviceKind::Stage => Mechanics::Stage(StageParams {
            mass: scene.stage.mass * m.mass_scale,
            mu_k,
            mu_s: f.mu_s,
            tilt,
            contact_angle: scene.stage.contact_angle,
            preload: scene.stage.preload,
            com_offset_y,
            stack_spacing: scene.stage.stack_spacing,
            com_height: scene.stage.com_height,
            travel: scene.stage.travel,
            friction_scale: super::engine::friction_scale(scene)
                .and_then(|s| Some([*s.first()?, *s.get(1)?]))
                .unwrap_or([1.0, 1.0]),
            drive,
            phase,
        }),
    }
}

/// Each signal's tip model: the tripod's bimorph leg (MODEL §3) or the two
/// stacks (MODEL §4), natural frequencies scaled by
/// `imperfections.omega_scale` (and the softening at the drive's
/// amplitude), damping by the damping growth, and voltage gains by `gain`.
fn tip_models(scene: &Scene, gain: [f64; 2]) -> Vec<TipModel> {
    let m = &scene.imperfections;
    // The equivalent linear plant at the drive's amplitude (1 and 1 for
    // the nominal plant, whose imperfections are the defaults).
    let amplitude = scene.drive.amplitude;
    let soft = 1.0 - m.softening * amplitude;
    let scale = m.omega_scale.map(|w| w * soft);
    let damping = 1.0 + m.damping_growth * amplitude;
    match scene.device {
        DeviceKind::Tripod => {
            let l = &scene.tripod.leg;
            vec![TipModel {
                omega: l.omega * scale[0],
                zeta: l.zeta * damping,
                accel_gain: l.k1,
                force_gain: l.k2,
                voltage_gain: l.k3 * gain[0],
            }]
        }
        DeviceKind::Stage => {
            let s = &scene.stage.stack;
            (0..2)
                .map(|i| {
                    let omega = s.omega[i] * scale[i];
                    TipModel {
                        omega,
                        zeta: s.zeta * damping,
                        accel_gain: 0.0,
                        force_gain: s.force_gain,
                        // One shared dc_gain in the schema: the mismatch
                        // enters through each stack's gain.
                        voltage_gain: s.dc_gain * omega * omega * gain[i],
                    }
                })
                .collect()
        }
    }
}

/// The coupling of the stage's stacks: a measured table (`voltage.frf`),
/// else `voltage.coupling` plus `imperfections.coupling`.
fn coupling(scene: &Scene, path: &Path) -> CouplingSource {
    let v = &scene.voltage;
    let m = &scene.imperfections;
    let k = [v.coupling[0] + m.coupling[0], v.coupling[1] + m.coupling[1]];
    match (scene.device, &v.frf) {
        (DeviceKind::Tripod, _) => CouplingSource::None,
        (DeviceKind::Stage, Some(f)) => CouplingSource::Measured {
            file: Plan::relative(path, f),
            name: f.clone(),
        },
        (DeviceKind::Stage, None) if k == [0.0, 0.0] => CouplingSource::None,
        (DeviceKind::Stage, None) => CouplingSource::Inertial(k),
    }
}

/// The tip mode of each contact of the reduced-order model: the tripod's
/// lumped legs follow `tripod.tip`; each of the stage's stacks follows
/// `engine.tips` where the scene sets it, else `stage.tip`.
fn rom_tip_modes(scene: &Scene) -> Vec<TipMode> {
    match scene.device {
        DeviceKind::Tripod => vec![device_tip(scene)],
        DeviceKind::Stage => super::engine::tip_modes(scene)
            .filter(|t| t.len() == 2)
            .unwrap_or(vec![device_tip(scene); 2]),
    }
}

/// `tripod.tip` or `stage.tip`.
fn device_tip(scene: &Scene) -> TipMode {
    match scene.device {
        DeviceKind::Tripod => scene.tripod.tip,
        DeviceKind::Stage => scene.stage.tip,
    }
}
