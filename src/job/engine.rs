//! The 3-D job: plan → URDF model + actuators → Rapier run → the same
//! summary as the reduced-order job, side by side with it.

use super::voltage::{self, InputSet};
use super::{run_rom, JobError, RomReport};
use crate::analysis::series::{ObservedSettling, Series};
use crate::analysis::{settling_estimate, CycleMetrics, PoincareMap};
use crate::engine::actuation::TipDynamics;
use crate::engine::poincare::{engine_maps, MapRequest};
use crate::engine::{run_engine, Actuator, EngineRun, EngineSetup};
use crate::model::load_urdf;
use crate::piezo::{Coupling, LimitReport, SampledSignal};
use crate::plan::{ActuatorPlan, EnginePlan, Plan, ReleasePlan};
use crate::record::{CoreSummary, MapSummary, Summary};
use crate::rom::tip::VoltageInput;
use crate::scene::{DeviceKind, InputName, TipMode};
use serde::Serialize;
use std::collections::BTreeMap;

/// The engine setup of a plan (the URDF loaded, the voltages computed).
pub fn engine_setup(plan: &Plan) -> Result<EngineSetup, JobError> {
    Ok(engine_setup_with_tips(plan)?.0)
}

/// The plan's `[engine]` section, or why the 3-D engine cannot run it.
pub fn engine_plan(plan: &Plan) -> Result<&EnginePlan, JobError> {
    // The engine's contact hooks are Coulomb's (separate μ_s, μ_k); a 3-D
    // run compared against a reduced-order model under another law would
    // report the law's difference as the engine's.
    super::require_coulomb(plan, "the 3-D engine's contact hooks")?;
    let mass = |p: &crate::plan::Plant| p.mechanics.system().mass;
    if mass(&plan.device.built) != mass(&plan.device.nominal) {
        return Err(JobError::Engine(format!(
            "{}: imperfections.mass_scale acts on the reduced-order model only: the 3-D engine takes its masses from the URDF (edit the model's <mass>, or set engine.payload_mass); allowed with the 3-D engine: 1",
            plan.source.display()
        )));
    }
    plan.engine.as_ref().ok_or_else(|| JobError::Engine(format!(
        "{}: no [engine] section: the 3-D engine needs engine.model, engine.actuators and engine.dt",
        plan.source.display()
    )))
}

/// The engine setup and how its tips are driven.
pub fn engine_setup_with_tips(plan: &Plan) -> Result<(EngineSetup, TipsSummary), JobError> {
    let e = engine_plan(plan)?;
    let description = load_urdf(&e.model)?;
    let tips = TipPlan::of(plan, e)?;
    let actuators = e
        .actuators
        .iter()
        .map(|a| Actuator {
            dynamics: tips.dynamics(plan, a),
            ..a.actuator.clone()
        })
        .collect();
    let tips_summary = tips.summary(plan);
    let setup = EngineSetup {
        track: description.links[description.root].name != "world",
        description,
        actuators,
        world: e.world.clone(),
    };
    Ok((setup, tips_summary))
}

/// How a 3-D run's tips are driven.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct TipsSummary {
    /// Per actuator: "kinematic" or "voltage".
    pub modes: Vec<TipMode>,
    /// The input method of the voltage-driven tips.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub input: Option<InputName>,
    /// DAC rate, Hz (0 = continuous).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub dac_rate: Option<f64>,
    /// Input-range checks.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub limits: Vec<LimitReport>,
}

/// The voltage-driven tips of a plan: which actuators, and the inputs
/// (computed once for all of them).
struct TipPlan {
    modes: Vec<TipMode>,
    set: Option<InputSet>,
    /// Per signal: the played voltage and the coupled-in cross motion.
    signals: Vec<(SampledSignal, Option<[SampledSignal; 2]>)>,
}

impl TipPlan {
    fn of(plan: &Plan, e: &EnginePlan) -> Result<Self, JobError> {
        let modes = e.tip_modes();
        if !modes.contains(&TipMode::Voltage) {
            return Ok(TipPlan {
                modes,
                set: None,
                signals: Vec::new(),
            });
        }
        let set = voltage::plan_inputs(plan, plan.inputs.method)?;
        let period = plan.period();
        let per_step = (period / e.world.solver.dt).round().max(1.0) as usize;
        let built = &plan.device.built;
        let played: Vec<SampledSignal> = super::actual_inputs(&built.playback, &set.inputs)
            .iter()
            .map(|input| match input {
                VoltageInput::Sampled(s) => s.clone(),
                // The ideal continuous input, exact at every engine step.
                VoltageInput::Continuous(c) => {
                    SampledSignal::sample(period, per_step, |t| c.voltage(t))
                }
            })
            .collect();
        // The stacks couple as built (imperfections.coupling), whatever
        // the design assumed.
        let actual = voltage::actuator_plant(&built.actuators)?;
        let cross = match actual.coupling {
            Coupling::None => vec![None; played.len()],
            _ => actual.cross_motion(&played).into_iter().map(Some).collect(),
        };
        Ok(TipPlan {
            modes,
            signals: played.into_iter().zip(cross).collect(),
            set: Some(set),
        })
    }

    fn summary(&self, plan: &Plan) -> TipsSummary {
        TipsSummary {
            modes: self.modes.clone(),
            input: self.set.as_ref().map(|_| plan.inputs.method),
            dac_rate: self.set.as_ref().map(|_| plan.inputs.dac_rate),
            limits: self.set.as_ref().map_or(Vec::new(), |p| p.limits.clone()),
        }
    }

    /// Dynamics of actuator `a` (`None` if kinematic).
    fn dynamics(&self, plan: &Plan, a: &ActuatorPlan) -> Option<TipDynamics> {
        if a.tip != TipMode::Voltage {
            return None;
        }
        let (volts, cross) = self.signals[a.signal].clone();
        Some(TipDynamics {
            model: plan.device.built.tip_model(a.signal),
            volts,
            cross,
            signal: a.signal,
        })
    }
}

/// One contact over the steady cycle.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct ContactSummary {
    /// Collider name.
    pub name: String,
    /// Actuator joint.
    pub actuator: String,
    /// Mean normal force, N.
    pub mean_normal_force: f64,
    /// Share of the total normal force.
    pub load_share: f64,
    /// Mean friction force along y, N.
    pub mean_friction_y: f64,
    /// Fraction of the cycle sticking.
    pub stick_fraction: f64,
}

/// Effects the 1-D models do not have.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct Effects3d {
    /// Sinking of the body into its contacts while settling, m.
    pub sinking: f64,
    /// Yaw at the end of the run, rad.
    pub yaw: f64,
    /// Lateral (x) drift of the centre of mass over the run, m.
    pub lateral_drift: f64,
    /// Mean pitch and roll over the steady cycle, rad.
    pub pitch: f64,
    /// Mean roll over the steady cycle, rad.
    pub roll: f64,
}

/// Where the stage sits in a 3-D run, the geometry model B's loads depend
/// on (the ROM compared with the run takes it from here).
#[derive(Clone, Copy, Debug, Serialize, PartialEq)]
pub struct StageGeometry {
    /// Height of the stage's centre of mass above its contact points at the
    /// end of the run, m.
    pub com_height: f64,
    /// Mean displacement of the stage along y over the steady cycle from
    /// where it was placed, m.
    pub travel: f64,
}

/// The JSON summary of `piezostep run`.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct EngineSummary {
    /// The 3-D result.
    #[serde(flatten)]
    pub core: CoreSummary,
    /// What the run from rest shows: the body velocity at the last period
    /// start and the observed per-cycle decay (not the map's γ).
    pub observed: ObservedDecay,
    /// The engine's Poincaré maps (empty when `engine.poincare = false`).
    pub poincare_maps: Vec<MapSummary>,
    /// Their velocity region `[X_min, X_max]`, m/s.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub poincare_region: Option<[f64; 2]>,
    /// Why the maps are missing, if they were asked for and failed.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub poincare_error: Option<String>,
    /// The reduced-order result for the same scene (absent if the ROM has
    /// no periodic steady state, e.g. a body sliding down a steep track).
    pub rom: Option<CoreSummary>,
    /// Why the ROM result is absent.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rom_error: Option<String>,
    /// (3-D − ROM)/|ROM| per key (keys where both are defined and ROM ≠ 0).
    pub relative_error: BTreeMap<String, f64>,
    /// Scene name.
    pub scene: String,
    /// URDF file.
    pub model: String,
    /// Time step, s.
    pub dt: f64,
    /// Driven steps of `dt` (the time grid of the series).
    pub steps: usize,
    /// Steps the engine took, rejected and refined (event location cuts
    /// base steps at stick/slip switches; without it taken = steps).
    pub step_counts: crate::engine::StepCounts,
    /// Per contact.
    pub contacts: Vec<ContactSummary>,
    /// 3-D-only effects.
    pub effects: Effects3d,
    /// Whether the last cycle (the one summarised) is steady: the last two
    /// cycles agree to `analysis.settling_threshold` of the first cycle's
    /// distance. If not, the figures describe a transient: raise
    /// `engine.cycles`.
    pub steady: bool,
    /// How the tips are driven.
    pub tips: TipsSummary,
    /// What the reduced-order model leaves out of this run, if anything.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rom_note: Option<String>,
    /// The stage's geometry in this run, at which the compared model B
    /// shares the load between the stacks (stage runs with prescribed tips).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rom_stage: Option<StageGeometry>,
    /// Wall-clock time of the engine run, s.
    pub wall_time: f64,
    /// The last (steady) cycle through the scene's instrument chain.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub measured: Option<crate::instrument::Measured>,
}

/// The settling a 3-D run from rest shows, cycle by cycle: a different
/// quantity from the map's γ (MODEL §5), kept under its own name.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct ObservedDecay {
    /// Body velocity along y at the start of the last period, m/s.
    pub fixed_point: f64,
    /// Median ratio of successive cycles' distances from the last one.
    pub decay: f64,
    /// Largest such ratio.
    pub decay_worst: f64,
}

/// Where the ROM compared with a run differs from it by construction: the
/// tripod's reduced model lumps the three legs into one, so it cannot
/// follow per-leg `engine.tips` (the stage's model B takes them per stack);
/// model B with voltage-driven stacks takes fixed loads, not the stage's
/// geometry (`travel`: the run's mean travel over its last cycle, m), and
/// so does model B when that geometry is `beyond` it (a stack unloaded).
fn rom_note(plan: &Plan, tips: &TipsSummary, travel: f64, beyond: bool) -> Option<String> {
    let lumped = plan.device.built.rom_tips[0];
    let differs = tips.modes.iter().any(|m| *m != lumped);
    match plan.device.kind() {
        DeviceKind::Stage if beyond => Some(format!(
            "the stage's geometry (travel {:.2} µm) unloads a stack in model B, which then cannot follow it: compared with fixed loads",
            travel * 1e6
        )),
        DeviceKind::Tripod if differs => Some(format!(
            "the ROM's legs follow tripod.tip = \"{}\" for all three; this run's engine.tips differ",
            if lumped == TipMode::Voltage { "voltage" } else { "kinematic" }
        )),
        DeviceKind::Stage if plan.device.built.voltage_driven() => Some(format!(
            "model B with voltage-driven stacks takes fixed loads: the stage's travel ({:.2} µm) and the friction's pitch moment, which move load between the stacks, are not in it",
            travel * 1e6
        )),
        _ => None,
    }
}

/// A finished 3-D job.
pub struct EngineReport {
    /// What was run.
    pub setup: EngineSetup,
    /// The run.
    pub run: EngineRun,
    /// The reduced-order job of the same scene (`None` if it failed; the
    /// reason is in `summary.rom_error`).
    pub rom: Option<RomReport>,
    /// The reduced-order model's velocity from rest at each frame's time
    /// (aligned with `run.frames`), m/s.
    pub rom_velocity: Option<Vec<f64>>,
    /// Steady-cycle figures.
    pub metrics: CycleMetrics,
    /// Settling from rest.
    pub settling: ObservedSettling,
    /// The engine's Poincaré maps (`maps[0]` at τ = 0; empty when not built).
    pub maps: Vec<PoincareMap>,
    /// The summary.
    pub summary: EngineSummary,
    /// The last cycle seen through the scene's instrument chain.
    pub measured: Option<super::measure::MeasuredRun>,
}

/// Run the 3-D engine on a scene and compare with its reduced-order model.
/// With `engine.poincare` (the default) the engine's own Poincaré maps give
/// the 3-D fixed point, γ, γ* and κ_est; `progress` gets the fraction done.
pub fn run_3d(plan: &Plan, mut progress: impl FnMut(f64)) -> Result<EngineReport, JobError> {
    super::check_held_on_track(plan)?;
    let (setup, tips) = engine_setup_with_tips(plan)?;
    let e = engine_plan(plan)?;
    let a = &plan.analysis;
    // Share of the work in the run: its cycles against one period per map
    // sample, spread over the threads.
    let map_periods = if e.poincare {
        (a.poincare_points * a.poincare_shifts) as f64 / rayon::current_num_threads() as f64
    } else {
        0.0
    };
    let run_share = e.cycles as f64 / (e.cycles as f64 + map_periods);
    let started = std::time::Instant::now();
    let run = run_engine(&setup, e.log_every, |f| progress(run_share * f))?;
    let wall_time = started.elapsed().as_secs_f64();
    let (y, v) = along_y(&run);
    let series = series_of(&run, plan, &y, &v);
    let per_cycle = series.steps_per_cycle();
    let measured_geometry = stage_geometry(plan, &run, per_cycle);
    let compared = measured_geometry.and_then(|g| plan.at_stage_geometry(g.com_height, g.travel));
    // Reported where it was used; a geometry beyond model B gets a note.
    let geometry = measured_geometry.filter(|_| compared.is_some());
    let beyond = measured_geometry.is_some() && compared.is_none();
    let rom_report = run_rom(compared.as_ref().unwrap_or(plan), |_| {});
    let rom = rom_report.as_ref().map(|r| Summary::new(r, &plan.name, ""));
    let rom_velocity = match &rom_report {
        Ok(r) => Some(rom_velocity_at_frames(r, &run)?),
        Err(_) => None,
    };
    let metrics = series.last_cycle();
    let settling = series.settling(a.settling_threshold);
    let maps = if e.poincare {
        let last_cycle = &v[v.len() - 1 - per_cycle..];
        let region = map_region(plan, rom_report.as_ref().ok(), &setup, last_cycle);
        let mut done = 0;
        let shifts = a.poincare_shifts;
        engine_poincare(&setup, plan, region, || {
            done += 1;
            progress(run_share + (1.0 - run_share) * done as f64 / shifts as f64)
        })
    } else {
        EngineMaps::default()
    };
    let core = CoreSummary {
        mean_velocity: metrics.mean_velocity,
        p2p_velocity: metrics.p2p_velocity,
        p2p_position: metrics.p2p_position,
        fixed_point: maps.fixed_point().unwrap_or(series.fixed_point()),
        contraction: maps.contraction(),
        contraction_worst: maps.contraction_worst(),
        settling_cycles: settling.cycles,
        settling_cycles_estimate: maps
            .contraction_worst()
            .and_then(|g| settling_estimate(g, a.settling_threshold)),
        stick_fraction: metrics.stick_fraction,
    };
    let rom_core = rom.as_ref().ok().map(|s| s.core.clone());
    let drive = &setup.actuators[0].drive;
    let relative_error = rom_core.as_ref().map_or_else(BTreeMap::new, |rom_core| {
        relative_errors(&core, rom_core, drive.peak_velocity(), drive.amplitude())
    });
    let measured = measure_last(plan, &series);
    let summary = EngineSummary {
        measured: measured.as_ref().map(|m| m.summary.clone()),
        contacts: contact_summaries(&run, &setup, &metrics, per_cycle),
        effects: effects(&run, per_cycle),
        core,
        observed: ObservedDecay {
            fixed_point: series.fixed_point(),
            decay: settling.rate,
            decay_worst: settling.worst_rate,
        },
        poincare_region: maps.region.map(|(lo, hi)| [lo, hi]),
        poincare_maps: maps.maps.iter().map(MapSummary::of).collect(),
        poincare_error: maps.error.clone(),
        rom: rom_core,
        rom_error: rom.as_ref().err().map(|e| e.to_string()),
        relative_error,
        scene: plan.name.clone(),
        model: setup.description.file.display().to_string(),
        dt: run.dt,
        steps: run.records.len() - 1,
        step_counts: run.steps,
        steady: settling.steady,
        rom_note: rom_note(plan, &tips, travel(&run, per_cycle), beyond),
        rom_stage: geometry,
        tips,
        wall_time,
    };
    Ok(EngineReport {
        setup,
        run,
        rom: rom_report.ok(),
        rom_velocity,
        metrics,
        settling,
        maps: maps.maps,
        summary,
        measured,
    })
}

/// The engine's Poincaré maps of a run, or why there are none.
#[derive(Default)]
struct EngineMaps {
    maps: Vec<PoincareMap>,
    region: Option<(f64, f64)>,
    error: Option<String>,
}

impl EngineMaps {
    fn fixed_point(&self) -> Option<f64> {
        self.maps.first().map(|m| m.fixed_point)
    }
    fn contraction(&self) -> Option<f64> {
        self.maps.first().map(|m| m.contraction)
    }
    fn contraction_worst(&self) -> Option<f64> {
        (!self.maps.is_empty()).then(|| self.maps.iter().map(|m| m.contraction).fold(0.0, f64::max))
    }
}

/// The engine's maps at the scene's `poincare_shifts` offsets and
/// `poincare_points` samples over `region` (a map without a fixed point
/// there is reported, not fatal: the run's other figures stand).
fn engine_poincare(
    setup: &EngineSetup,
    plan: &Plan,
    region: (f64, f64),
    progress: impl FnMut(),
) -> EngineMaps {
    let a = &plan.analysis;
    let period = plan.period();
    let request = MapRequest::evenly(period, a.poincare_shifts, region, a.poincare_points);
    match engine_maps(setup, &request, progress) {
        Ok(maps) => EngineMaps {
            maps,
            region: Some(region),
            error: None,
        },
        Err(err) => EngineMaps {
            maps: Vec::new(),
            region: Some(region),
            error: Some(err.to_string()),
        },
    }
}

/// The region the engine's maps sample: the scene's `poincare_region`, else
/// the ROM's (the same region, so the two maps compare point by point),
/// else the ROM's rule applied to the run: the tip velocities and the last
/// cycle's body velocities, widened by a quarter on each side.
fn map_region(
    plan: &Plan,
    rom: Option<&RomReport>,
    setup: &EngineSetup,
    last_cycle: &[f64],
) -> (f64, f64) {
    if let Some(region) = plan.analysis.poincare_region {
        return region;
    }
    if let Some(r) = rom {
        return r.region;
    }
    let (mut lo, mut hi) = last_cycle
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &v| {
            (lo.min(v), hi.max(v))
        });
    for act in &setup.actuators {
        let (a, b) = act.drive.range_of_derivative(1);
        lo = lo.min(a);
        hi = hi.max(b);
    }
    let pad = 0.25 * (hi - lo);
    (lo - pad, hi + pad)
}

/// The 3-D run alone (no reduced-order job beside it): the last cycle's
/// figures and what the scene's instrument makes of it. Calibration and
/// validation repeat this.
pub fn run_3d_only(
    plan: &Plan,
    progress: impl FnMut(f64),
) -> Result<(CycleMetrics, Option<super::measure::MeasuredRun>), JobError> {
    let setup = engine_setup(plan)?;
    let run = run_engine(&setup, engine_plan(plan)?.log_every, progress)?;
    let (y, v) = along_y(&run);
    let series = series_of(&run, plan, &y, &v);
    Ok((series.last_cycle(), measure_last(plan, &series)))
}

/// The moving body's position and velocity along y at every step.
fn along_y(run: &EngineRun) -> (Vec<f64>, Vec<f64>) {
    run.records
        .iter()
        .map(|r| (r.position[1], r.velocity[1]))
        .unzip()
}

fn series_of<'a>(run: &'a EngineRun, plan: &Plan, y: &'a [f64], v: &'a [f64]) -> Series<'a> {
    Series {
        dt: run.dt,
        period: plan.period(),
        y,
        v,
        stick: &run.stick_share,
        v_range: &run.velocity_range,
        contacts: run.contact_names.len(),
    }
}

/// The run's end seen through the scene's instrument (its last cycle
/// repeated when the run is shorter than the record).
fn measure_last(plan: &Plan, series: &Series) -> Option<super::measure::MeasuredRun> {
    let per = series.steps_per_cycle();
    let last = (series.y.len() - 1) / per * per - per;
    super::measure::measure_samples(plan, series.y, series.dt, last, per)
}

/// The release in 3-D (MODEL §7A's ramp): the device settles on its track
/// held against the downhill pull, its tips still (zero stroke), and is let
/// go at `release.time`; the returned function is the distance its centre of
/// mass has travelled down the slope by time t (on the instrument's clock),
/// linear between engine steps, m.
pub fn release_3d(plan: &Plan, spec: &ReleasePlan) -> Result<Box<dyn Fn(f64) -> f64>, JobError> {
    let spec = *spec;
    let mut setup = engine_setup(plan)?;
    setup.world.release = true;
    setup.world.duration = spec.duration;
    for a in &mut setup.actuators {
        a.drive = plan.drive.still;
        a.dynamics = None;
    }
    let run = run_engine(&setup, usize::MAX, |_| {})?;
    // Downhill is −y for a positive tilt.
    let downhill = -plan.device.nominal.mechanics.tilt().signum();
    let y0 = run.records[0].position[1];
    let d: Vec<f64> = run
        .records
        .iter()
        .map(|r| downhill * (r.position[1] - y0))
        .collect();
    let dt = run.dt;
    Ok(Box::new(move |t: f64| {
        let x = ((t - spec.time) / dt).max(0.0);
        let k = (x.floor() as usize).min(d.len() - 2);
        let w = (x - k as f64).min(1.0);
        d[k] * (1.0 - w) + d[k + 1] * w
    }))
}

/// (3-D − ROM)/|ROM| per summary key, for keys where the ROM value is
/// above rounding level: 1e-9 of the peak tip speed for velocities, of the
/// tip amplitude for positions, 1e-12 for the dimensionless keys. (The
/// stage's p2p velocity at φ = ½ is ~1e-12 m/s of rounding: no relative
/// error is defined against it.)
fn relative_errors(
    core: &CoreSummary,
    rom: &CoreSummary,
    peak_tip_speed: f64,
    amplitude: f64,
) -> BTreeMap<String, f64> {
    let floor = |key: &str| match key {
        "mean_velocity" | "p2p_velocity" | "fixed_point" => 1e-9 * peak_tip_speed,
        "p2p_position" => 1e-9 * amplitude,
        _ => 1e-12,
    };
    core.fields()
        .into_iter()
        .zip(rom.fields())
        .filter_map(|((k, a), (_, b))| match (a, b) {
            (Some(a), Some(b)) if b.abs() > floor(k) => Some((k.to_string(), (a - b) / b.abs())),
            _ => None,
        })
        .collect()
}

/// The reduced-order model run from rest over the engine's driven time,
/// sampled at the frames' times: the same start (at rest, t = 0 at the
/// first drive sample) as the 3-D run, so the two can be overlaid.
fn rom_velocity_at_frames(rom: &RomReport, run: &EngineRun) -> Result<Vec<f64>, JobError> {
    let t_end = run.records.last().map_or(0.0, |r| r.t);
    let tr = rom.device.simulate(0.0, t_end, 0.0, None)?;
    Ok(run
        .frames
        .iter()
        .map(|f| tr.state(run.records[f.step].t).v)
        .collect())
}

fn contact_summaries(
    run: &EngineRun,
    setup: &EngineSetup,
    m: &CycleMetrics,
    per_cycle: usize,
) -> Vec<ContactSummary> {
    let steps = run.records.len() - 1;
    let in_last: Vec<&Vec<crate::engine::contacts::ContactSample>> = run
        .frames
        .iter()
        .filter(|f| f.step > steps - per_cycle)
        .map(|f| &f.contacts)
        .collect();
    let count = in_last.len().max(1) as f64;
    let normal: Vec<f64> = (0..run.contact_names.len())
        .map(|i| in_last.iter().map(|s| s[i].normal_force).sum::<f64>() / count)
        .collect();
    let total: f64 = normal.iter().sum();
    (0..run.contact_names.len())
        .filter(|&i| run.contact_touched[i])
        .map(|i| ContactSummary {
            name: run.contact_names[i].clone(),
            actuator: setup.actuators[run.contact_actuators[i]].joint.clone(),
            mean_normal_force: normal[i],
            load_share: if total > 0.0 { normal[i] / total } else { 0.0 },
            mean_friction_y: in_last.iter().map(|s| s[i].friction[1]).sum::<f64>() / count,
            stick_fraction: m.contact_stick_fraction[i],
        })
        .collect()
}

/// The stage's geometry in `run` for model B (`None` for the tripod and
/// for voltage-driven stacks, whose reduced model takes fixed loads): the
/// centre of mass above the mean point of the touching contacts in the
/// last frame, and its mean travel along y over the last cycle.
fn stage_geometry(plan: &Plan, run: &EngineRun, per_cycle: usize) -> Option<StageGeometry> {
    if plan.device.kind() != DeviceKind::Stage || plan.device.built.voltage_driven() {
        return None;
    }
    let frame = run.frames.last()?;
    let touching: Vec<f64> = frame
        .contacts
        .iter()
        .filter(|c| c.touching)
        .map(|c| c.point[2])
        .collect();
    if touching.is_empty() {
        return None;
    }
    let contact_z = touching.iter().sum::<f64>() / touching.len() as f64;
    let com_z = run.records[frame.step].position[2];
    Some(StageGeometry {
        com_height: com_z - contact_z,
        travel: travel(run, per_cycle),
    })
}

/// Mean displacement of the moving body along y over the last cycle of
/// `run` (`per_cycle` steps) from where it was placed, m.
fn travel(run: &EngineRun, per_cycle: usize) -> f64 {
    let cycle = &run.records[run.records.len().saturating_sub(per_cycle + 1)..];
    let mean_y = cycle.iter().map(|r| r.position[1]).sum::<f64>() / cycle.len() as f64;
    mean_y - run.initial_position[1]
}

fn effects(run: &EngineRun, per_cycle: usize) -> Effects3d {
    let first = &run.records[0];
    let last = &run.records[run.records.len() - 1];
    let cycle = &run.records[run.records.len() - 1 - per_cycle..];
    let mean = |f: &dyn Fn(&crate::engine::StepRecord) -> f64| {
        cycle.iter().map(f).sum::<f64>() / cycle.len() as f64
    };
    Effects3d {
        sinking: run.initial_position[2] - run.settled_position[2],
        yaw: last.attitude[0],
        lateral_drift: last.position[0] - first.position[0],
        pitch: mean(&|r| r.attitude[1]),
        roll: mean(&|r| r.attitude[2]),
    }
}
