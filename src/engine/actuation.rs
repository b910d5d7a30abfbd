//! How each actuator's tip moves in the engine: along its waveform
//! (kinematic), or as the modal tip of MODEL §3/§4 driven by a voltage and
//! co-simulated with Rapier (voltage-driven).
//!
//! A voltage-driven tip is advanced once per engine step, *before* Rapier
//! solves it, with the forcing `K_a ÿ_b + K_f F` measured in the previous
//! step: `F` the friction force on the actuator's tip along its axis, `ÿ_b`
//! the change of its body's velocity along the axis over the step (zero for
//! a base that does not move). The tip velocity at the end of the step goes
//! to the contact hook.
//!
//! The contacts of the voltage-driven actuators on one signal stick and
//! slip *as a group* (the tripod's three legs; each stage stack's two
//! spheres). Their tips share one modal state, and Rapier's split of the
//! friction among rigid contacts that stick to one body is arbitrary (at
//! the start of a stick phase the three legs were seen to carry −0.044,
//! +0.018 and +0.023 N for a net −0.004 N), so per-contact break-away would
//! let single legs slip while the others hold. While a group sticks, its
//! contacts get `GROUP_STICK_MARGIN` × μ_s in the solver (so no single
//! contact is capped) and the group breaks away when the friction it must
//! supply exceeds `Σ μ_s N` over its contacts — the 1-D models' law. It
//! re-sticks when its mean sliding velocity along the axis drops below the
//! tracker's `v_tol` or reverses. The 1-D models place that instant
//! exactly; a step overshoots it by up to one step's change of sliding
//! speed (`(ÿ_p + ÿ_b) dt`, 5e-4 m/s for a slipping leg at dt = 5 µs), and
//! removing that residual through the contact in one step takes
//! `m_c × residual / dt` — over 1 N for the tripod, twenty times μ_s N, so
//! the stick would break at once and chatter. The residual is therefore
//! shared as an inelastic contact would share it, by mobility: the tip's
//! velocity is snapped by `β/(1 + β)` of it (the tip's mobility `K_f`
//! against the carried mass's `1/m_c`; 96 % for the tripod legs, 0 for a
//! tip that does not feel the contact), the body takes the rest through the
//! contact; in that first sticking step the contacts keep plain μ_s.
//!
//! `F` comes from the moving body's momentum balance, not from the stored
//! contact impulses alone: Rapier keeps the impulse of the *last* solver
//! substep, which for a slipping contact (kinetic, the same every substep)
//! times the substep count is the step's impulse, but for a sticking one is
//! not — the velocity change happens in the first substep and the last one
//! holds almost nothing (and right after a switch not even a slipping
//! contact's reading is kinetic yet: 1 N was read against μ_k N = 0.05 N).
//! So slipping contacts count with the kinetic law `μ_k N ŝ`, and the
//! sticking ones share what the body's momentum change `M (a − g)` leaves
//! over (the impulse reading missed 12 % of the tripod's friction in mixed
//! stick/slip steps). The tip step right after a group's stick/slip switch
//! is a backward step ([`TipIntegrator::restart`]): the forcing jumps there.
//!
//! While the actuator's contacts stick, the lagged force would destabilise
//! the coupling; [`crate::piezo::TipIntegrator`] predicts it with the
//! added mass `β = K_f m_c + K_a` (body-relative tips) or `K_f m_c` (tips on a
//! fixed base), `m_c` the moving body's mass shared by the sticking
//! actuators.

use super::build::World;
use super::contacts::{ContactSample, ContactTracker};
use super::EngineSetup;
use crate::piezo::{SampledSignal, TipIntegrator, TipModel, TipState};
use rapier3d_f64::math::Vector;

/// A voltage-driven tip: its model and what it is played.
#[derive(Clone, Debug)]
pub struct TipDynamics {
    /// Modal model of this actuator (the plant, possibly perturbed).
    pub model: TipModel,
    /// Input voltage over one period.
    pub volts: SampledSignal,
    /// Steady displacement and velocity coupled in from the other actuator
    /// (MODEL §1B's G₁₂, G₂₁), if any.
    pub cross: Option<[SampledSignal; 2]>,
    /// Signal the actuator is driven by (0-based). Voltage-driven actuators
    /// on one signal are identical and feel the mean of their forcing (see
    /// [`TipDrives::measure`]).
    pub signal: usize,
}

/// A closed loop's drive of one interval (see [`TipDrives::set_program`]).
#[derive(Clone, Debug)]
struct LoopProgram {
    origin: f64,
    volts: Vec<SampledSignal>,
    cross: Option<Vec<SampledSignal>>,
    held: bool,
}

/// The tips of all actuators during a run.
#[derive(Clone, Debug)]
pub struct TipDrives {
    tips: Vec<Option<TipIntegrator>>,
    /// Measured forcing `K_a ÿ_b + K_f F` per actuator, m/s².
    forcing: Vec<f64>,
    /// Velocities along each actuator's axis after the last step of the body
    /// carrying it and of the body its tip touches, m/s.
    velocities: Vec<[f64; 2]>,
    /// Acceleration of the touched body relative to the carrier over the
    /// last step, along the axis, m/s².
    relative_accel: Vec<f64>,
    /// The moving body's centre-of-mass velocity after the last step, m/s.
    moving_velocity: Vector,
    /// Contact indices of each voltage-driven signal group.
    groups: Vec<Vec<usize>>,
    /// The signal of each group.
    group_signals: Vec<usize>,
    /// Steps each group has been sticking (0 = slipping).
    group_stick: Vec<usize>,
    /// Mean sliding velocity of each group along its axis after the last step, m/s.
    group_sliding: Vec<f64>,
    /// Per group: whether it switched between stick and slip in the last step.
    switched: Vec<bool>,
    /// Per group: the sliding residual to remove from its tips' velocity at
    /// the next step (a re-stick), m/s.
    snap: Vec<f64>,
    /// Per contact: the sliding direction imposed at a group break-away
    /// (world frame, unit), until the contact slides by itself.
    breakaway: Vec<Option<Vector>>,
    /// A closed loop's voltages in place of the scene's periodic inputs:
    /// the time they start at, s, one input per signal (time from that
    /// start), and each signal's coupled-in cross velocity, m/s, if any.
    /// `None`: the scene's inputs, with their cross motion.
    program: Option<LoopProgram>,
    /// Per actuator: the constraint force on its tip, N along its axis,
    /// that keeps the tips of several sticking groups moving together
    /// ([`TipDrives::hold_together`]); 0 unless two groups or more stick.
    internal: Vec<f64>,
    /// Whether the last step held several sticking groups together.
    holding: bool,
    /// Per actuator: the friction load on its tip in the last step, N along
    /// its axis (what [`tip_forces`] found).
    tip_force: Vec<f64>,
    /// Per group: its contacts' static limit `Σ μ_s N` in the last step, N.
    group_limit: Vec<f64>,
}

/// Solver friction multiplier for the contacts of a sticking group: high
/// enough that Rapier's arbitrary split never caps one contact, so the
/// group limit `Σ μ_s N` is the one that acts.
pub const GROUP_STICK_MARGIN: f64 = 3.0;

impl TipDrives {
    /// All tips at rest (kinematic ones on their waveform).
    pub fn new(setup: &EngineSetup) -> Self {
        let n = setup.actuators.len();
        TipDrives {
            tips: vec![None; n],
            forcing: vec![0.0; n],
            velocities: vec![[0.0; 2]; n],
            relative_accel: vec![0.0; n],
            moving_velocity: Vector::ZERO,
            groups: Vec::new(),
            group_signals: Vec::new(),
            group_stick: Vec::new(),
            group_sliding: Vec::new(),
            snap: Vec::new(),
            switched: Vec::new(),
            breakaway: Vec::new(),
            program: None,
            internal: vec![0.0; n],
            holding: false,
            tip_force: vec![0.0; n],
            group_limit: Vec::new(),
        }
    }

    /// Play `volts` (one per signal, time from `origin` s) from now on,
    /// with the coupled-in cross velocities `cross` (m/s, one per signal;
    /// `None`: none), instead of the scene's inputs and their cross motion
    /// (a closed loop's interval, [`super::plant`]). `held`: the interval
    /// is a slow ramp of the deflection (scan, hold, slip), where the
    /// device should stay stuck for as long as the loop wants
    /// ([`Self::held`]).
    pub fn set_program(
        &mut self,
        origin: f64,
        volts: Vec<SampledSignal>,
        cross: Option<Vec<SampledSignal>>,
        held: bool,
    ) {
        self.program = Some(LoopProgram {
            origin,
            volts,
            cross,
            held,
        });
    }

    /// Whether a closed loop's held interval is playing: then stuck
    /// stacks are held together (`TipDrives::hold_together`) and stuck
    /// contacts keep their anchors
    /// ([`super::contacts::ContactTracker::anchor_velocity`]).
    ///
    /// Both are left out of stepping, open-loop and closed-loop alike:
    /// there the engine is the one validated against the ROM, and both
    /// moved it. On `stage_voltage` in single mode, 3-D v̄ against model B
    /// with stack dynamics went from +0.68 % to +2.25 % with the stacks
    /// held together, and to +4.47 % with the anchors (dual mode −2.1 %
    /// and −1.6 % against −1.55 %). Why a stepping cycle's short sticks
    /// react so strongly is not yet understood (docs/control.md).
    pub fn held(&self) -> bool {
        self.program.as_ref().is_some_and(|p| p.held)
    }

    /// Start driving at t = 0 from the settled state: each voltage-driven
    /// tip at rest under `V(0)` and the settled friction.
    pub fn start(
        &mut self,
        setup: &EngineSetup,
        world: &World,
        tracker: &ContactTracker,
        settled: &[ContactSample],
    ) {
        for a in 0..setup.actuators.len() {
            self.velocities[a] = axis_velocities(world, settled, a);
        }
        let signals: Vec<usize> = setup
            .actuators
            .iter()
            .filter_map(|a| a.dynamics.as_ref().map(|d| d.signal))
            .fold(Vec::new(), |mut v, s| {
                if !v.contains(&s) {
                    v.push(s);
                }
                v
            });
        self.groups = signals
            .iter()
            .map(|&s| {
                (0..world.driven.len())
                    .filter(|&i| {
                        let a = &setup.actuators[world.driven[i].actuator];
                        a.dynamics.as_ref().is_some_and(|d| d.signal == s)
                    })
                    .collect()
            })
            .collect();
        self.group_signals = signals.clone();
        self.group_stick = vec![2; self.groups.len()];
        self.group_sliding = vec![0.0; self.groups.len()];
        self.snap = vec![0.0; self.groups.len()];
        self.switched = vec![false; self.groups.len()];
        self.breakaway = vec![None; world.driven.len()];
        self.group_limit = vec![f64::INFINITY; self.groups.len()];
        self.moving_velocity = world.bodies[world.moving].linvel();
        let at_rest = vec![0.0; setup.actuators.len()];
        self.update_forcing(setup, world, tracker, settled, Vector::ZERO, &at_rest);
        for (a, act) in setup.actuators.iter().enumerate() {
            let Some(dyn_) = &act.dynamics else { continue };
            self.tips[a] = Some(TipIntegrator::at_rest(
                dyn_.model,
                dyn_.volts.at(0.0),
                self.forcing[a],
            ));
        }
    }

    /// Put each voltage-driven tip at rest under its signal's voltage
    /// `volts[signal]` (V) and the forcing it feels now: a closed loop
    /// starts from its own voltages, not the scene's input at t = 0. (Left
    /// at the scene's, the lab stage's stacks started 0.25–0.5 µm off their
    /// static deflection, rang at up to 36 mm/s, and slid the stage 35 nm
    /// before the first command.)
    pub fn rest_under(&mut self, setup: &EngineSetup, volts: &[f64]) {
        for (a, act) in setup.actuators.iter().enumerate() {
            let Some(dyn_) = &act.dynamics else { continue };
            self.tips[a] = Some(TipIntegrator::at_rest(
                dyn_.model,
                volts[dyn_.signal],
                self.forcing[a],
            ));
        }
    }

    /// Tip speed along each actuator's axis at the end of the step of
    /// `dt` s ending at `t`, advancing the voltage-driven tips.
    pub fn speeds(
        &mut self,
        setup: &EngineSetup,
        world: &World,
        tracker: &ContactTracker,
        t: f64,
        dt: f64,
    ) -> Vec<f64> {
        let sticking: Vec<bool> = (0..setup.actuators.len())
            .map(|a| actuator_sticks(world, tracker, a))
            .collect();
        let stuck = sticking.iter().filter(|&&s| s).count().max(1);
        let carried = world.bodies[world.moving].mass() / stuck as f64;
        let speeds = setup
            .actuators
            .iter()
            .enumerate()
            .map(|(a, act)| {
                let (Some(dyn_), Some(tip)) = (&act.dynamics, self.tips[a].as_mut()) else {
                    return act.drive.velocity(t);
                };
                let m = &dyn_.model;
                let beta = if sticking[a] {
                    m.force_gain * carried
                        + if carries_moving(world, a) {
                            m.accel_gain
                        } else {
                            0.0
                        }
                } else {
                    0.0
                };
                if let Some(g) = self.group_signals.iter().position(|&s| s == dyn_.signal) {
                    // Shared by mobility: the tip takes β/(1 + β) of the
                    // residual, the body the rest (through the contact).
                    tip.state.v -= self.snap[g] * beta / (1.0 + beta);
                    if self.switched[g] {
                        tip.restart();
                    }
                }
                let (volts, cross) = match &self.program {
                    Some(p) => (
                        p.volts[dyn_.signal].at(t - p.origin),
                        p.cross
                            .as_ref()
                            .map_or(0.0, |c| c[dyn_.signal].at(t - p.origin)),
                    ),
                    None => (
                        dyn_.volts.at(t),
                        dyn_.cross.as_ref().map_or(0.0, |c| c[1].at(t)),
                    ),
                };
                let s = tip.step(dt, volts, self.forcing[a], beta, self.relative_accel[a]);
                s.v + cross
            })
            .collect();
        self.clear_snaps();
        self.hold_together(setup, world, speeds)
    }

    /// The tips of several sticking groups, standing on the base and stuck
    /// to one rigid body, move with it, so with each other: the stiffness
    /// of their stacks, not the solver, fixes how they share the load
    /// (the ROM's "for each sticking contact: body acceleration = contact
    /// acceleration", [`crate::rom::dynamic`]). After the tips' own steps
    /// the constraint forces `λ_a` (on the tips, `Σ λ_a = 0`, so the body
    /// feels none) that bring every stuck contact to one common velocity
    /// are added to each step as extra forcing `K_f λ_a`
    /// ([`crate::piezo::modal::TipIntegrator::nudge`]), and kept in
    /// [`Self::internal`]: they carry into the forcing of the next step
    /// and into the group's break-away check.
    ///
    /// Without them each stack rang on its own. On the lab stage held still
    /// after a scan the two stuck tips moved at −0.24 and +1.17 µm/s: the
    /// rigid stage could follow neither, the solver held it with friction
    /// at its limit (±1.8e-2 N per contact, opposite on the two stacks),
    /// and it walked 0.1–0.25 µm/s.
    fn hold_together(
        &mut self,
        setup: &EngineSetup,
        world: &World,
        mut speeds: Vec<f64>,
    ) -> Vec<f64> {
        if !self.held() {
            // Stepping (open-loop runs always): nothing held, nothing to
            // allocate in the step.
            if self.holding {
                self.internal.iter_mut().for_each(|l| *l = 0.0);
                self.holding = false;
            }
            return speeds;
        }
        let group_of = |a: usize| -> Option<usize> {
            let d = setup.actuators[a].dynamics.as_ref()?;
            self.group_signals.iter().position(|&s| s == d.signal)
        };
        let stuck: Vec<usize> = (0..setup.actuators.len())
            .filter(|&a| {
                self.tips[a].is_some()
                    && !carries_moving(world, a)
                    && group_of(a).is_some_and(|g| self.group_stick[g] > 0)
            })
            .collect();
        let mut groups: Vec<usize> = stuck.iter().filter_map(|&a| group_of(a)).collect();
        groups.sort_unstable();
        groups.dedup();
        self.holding = false;
        if groups.len() < 2 {
            self.internal.iter_mut().for_each(|l| *l = 0.0);
            return speeds;
        }
        // Velocity v_a + r_a K_a λ_a after the push (r_a the step's velocity
        // reach, K_a the force gain): one common v* with Σ λ = 0.
        let weight = |a: usize| -> f64 {
            let (Some(tip), Some(d)) = (&self.tips[a], &setup.actuators[a].dynamics) else {
                return 0.0;
            };
            1.0 / (tip.velocity_reach() * d.model.force_gain)
        };
        let total: f64 = stuck.iter().map(|&a| weight(a)).sum();
        if !(total.is_finite() && total > 0.0) {
            self.internal.iter_mut().for_each(|l| *l = 0.0);
            return speeds;
        }
        let common = stuck.iter().map(|&a| weight(a) * speeds[a]).sum::<f64>() / total;
        let push: Vec<f64> = stuck
            .iter()
            .map(|&a| weight(a) * (common - speeds[a]))
            .collect();
        // Held only within static friction: a group whose tips would need
        // more than Σ μ_s N to stay with the others parts from them, and the
        // solver's fight shows it the way out (group_friction).
        let within = groups.iter().all(|&g| {
            let load: f64 = stuck
                .iter()
                .zip(&push)
                .filter(|(&a, _)| group_of(a) == Some(g))
                .map(|(&a, &p)| self.tip_force[a] + self.internal[a] + p)
                .sum();
            load.abs() <= self.group_limit[g]
        });
        if !within {
            self.internal.iter_mut().for_each(|l| *l = 0.0);
            return speeds;
        }
        for (&a, &p) in stuck.iter().zip(&push) {
            let (Some(tip), Some(d)) = (self.tips[a].as_mut(), &setup.actuators[a].dynamics) else {
                continue;
            };
            tip.nudge(p * d.model.force_gain);
            self.internal[a] += p;
            speeds[a] = common;
        }
        for a in 0..self.internal.len() {
            if !stuck.contains(&a) {
                self.internal[a] = 0.0;
            }
        }
        self.holding = true;
        speeds
    }

    /// After a Rapier step of `dt` s: measure each voltage-driven
    /// actuator's forcing (`tracker` already updated with `samples`).
    ///
    /// Actuators on one signal get the mean over that signal's actuators.
    /// Rapier's contacts are rigid, so how friction splits among contacts
    /// that stick to one rigid body is statically indeterminate, and the
    /// solver locks in a self-equilibrated pattern (measured on the tripod
    /// at rest: +0.041, −0.020, −0.020 N along y, ±0.052 N across, against
    /// μ_s N = 0.056 N). Real legs would settle that split by their own
    /// compliance; fed leg by leg, the arbitrary split would drive each leg
    /// by up to 110 m/s² of spurious forcing. The mean is free of it and is
    /// MODEL §3's `K₂ F/3` for the tripod; on the stage each signal has one
    /// actuator, so nothing is averaged there.
    pub fn measure(
        &mut self,
        setup: &EngineSetup,
        world: &World,
        tracker: &mut ContactTracker,
        samples: &mut [ContactSample],
        dt: f64,
    ) {
        let mut carrier_accel = vec![0.0; setup.actuators.len()];
        for (a, accel) in carrier_accel.iter_mut().enumerate() {
            let v = axis_velocities(world, samples, a);
            let [carrier, other] = [0, 1].map(|k| (v[k] - self.velocities[a][k]) / dt);
            self.velocities[a] = v;
            self.relative_accel[a] = other - carrier;
            *accel = carrier;
        }
        let v = world.bodies[world.moving].linvel();
        let moving_accel = (v - self.moving_velocity) / dt;
        self.moving_velocity = v;
        self.group_friction(setup, world, tracker, samples, moving_accel);
        self.update_forcing(setup, world, tracker, samples, moving_accel, &carrier_accel);
    }

    fn update_forcing(
        &mut self,
        setup: &EngineSetup,
        world: &World,
        tracker: &ContactTracker,
        samples: &[ContactSample],
        moving_accel: Vector,
        carrier_accel: &[f64],
    ) {
        let forces = tip_forces(setup, world, tracker, samples, moving_accel);
        for (a, act) in setup.actuators.iter().enumerate() {
            let Some(dyn_) = &act.dynamics else { continue };
            let inertial = if carries_moving(world, a) {
                dyn_.model.accel_gain * carrier_accel[a]
            } else {
                0.0
            };
            self.tip_force[a] = forces[a];
            self.forcing[a] = dyn_.model.force_gain * (forces[a] + self.internal[a]) + inertial;
        }
        self.average_over_signals(setup);
    }

    /// The group stick/slip law (module docs): overrides the per-contact
    /// states of each voltage-driven group in `tracker` and `samples`.
    fn group_friction(
        &mut self,
        setup: &EngineSetup,
        world: &World,
        tracker: &mut ContactTracker,
        samples: &mut [ContactSample],
        moving_accel: Vector,
    ) {
        for (g, members) in self.groups.iter().enumerate() {
            let touching: Vec<usize> = members
                .iter()
                .copied()
                .filter(|&i| samples[i].touching)
                .collect();
            let Some(&first) = touching.first() else {
                continue;
            };
            let a = world.driven[first].actuator;
            let Some(axis) = axis_of(world, a) else {
                continue;
            };
            let sliding = touching
                .iter()
                .map(|&i| Vector::from(samples[i].sliding).dot(axis))
                .sum::<f64>()
                / touching.len() as f64;
            self.group_limit[g] = touching
                .iter()
                .map(|&i| static_limit(setup, world, i, samples[i].normal_force))
                .sum();
            let previous = self.group_sliding[g];
            if sliding.abs() > tracker.v_tol() {
                self.group_sliding[g] = sliding;
            }
            let stick = if self.group_stick[g] > 0 {
                let force = group_force(
                    setup,
                    world,
                    tracker,
                    samples,
                    &touching,
                    moving_accel,
                    axis,
                );
                let on_tip_sign = force.sign;
                let needed = if self.holding {
                    // The constraint force on the group's tips, on the body.
                    let mut actuators: Vec<usize> =
                        touching.iter().map(|&i| world.driven[i].actuator).collect();
                    actuators.dedup();
                    let internal: f64 = actuators.iter().map(|&a| self.internal[a]).sum();
                    force.unshared * stuck_share(world, tracker, samples, &touching)
                        + on_tip_sign * internal
                } else {
                    force.measured
                };
                let limit = self.group_limit[g];
                if needed.abs() > limit {
                    // Kinetic friction continues the static one: the tip
                    // surface slides against the force on the tip's body.
                    let on_tip = on_tip_sign * needed;
                    let dir = axis * -on_tip.signum();
                    touching.iter().for_each(|&i| self.breakaway[i] = Some(dir));
                    // The sliding to come is along `dir`: a reversal is
                    // judged against it, not against the pre-stick sliding.
                    self.group_sliding[g] = -on_tip.signum() * 2.0 * tracker.v_tol();
                    false
                } else {
                    true
                }
            } else {
                sliding.abs() <= tracker.v_tol() || sliding * previous < 0.0
            };
            self.switched[g] = stick != (self.group_stick[g] > 0);
            if stick {
                touching.iter().for_each(|&i| self.breakaway[i] = None);
                if self.group_stick[g] == 0 {
                    self.snap[g] = sliding;
                }
                self.group_stick[g] += 1;
            } else {
                // Once a contact slides by itself, its own direction rules.
                for &i in &touching {
                    if Vector::from(samples[i].sliding).length() > tracker.v_tol() {
                        self.breakaway[i] = None;
                    }
                }
                self.group_stick[g] = 0;
            }
            for &i in &touching {
                tracker.set_stick(i, stick);
                samples[i].stick = stick;
            }
        }
    }

    /// Clear the re-stick snaps once every tip has taken them.
    fn clear_snaps(&mut self) {
        self.snap.iter_mut().for_each(|s| *s = 0.0);
    }

    /// Solver friction multiplier and imposed sliding direction of contact `i`.
    pub fn contact_terms(&self, i: usize) -> (f64, Option<Vector>) {
        for (g, members) in self.groups.iter().enumerate() {
            if members.contains(&i) {
                let margin = if self.group_stick[g] >= 2 {
                    GROUP_STICK_MARGIN
                } else {
                    1.0
                };
                return (margin, self.breakaway[i]);
            }
        }
        (1.0, None)
    }

    fn average_over_signals(&mut self, setup: &EngineSetup) {
        let signal = |a: usize| setup.actuators[a].dynamics.as_ref().map(|d| d.signal);
        let n = setup.actuators.len();
        let mean = |x: &[f64], a: usize| {
            let group: Vec<usize> = (0..n).filter(|&b| signal(b) == signal(a)).collect();
            group.iter().map(|&b| x[b]).sum::<f64>() / group.len() as f64
        };
        let (forcing, relative): (Vec<f64>, Vec<f64>) = (0..n)
            .map(|a| match signal(a) {
                Some(_) => (mean(&self.forcing, a), mean(&self.relative_accel, a)),
                None => (self.forcing[a], self.relative_accel[a]),
            })
            .unzip();
        self.forcing = forcing;
        self.relative_accel = relative;
    }

    /// Current state of each voltage-driven tip (`None` for kinematic ones).
    pub fn states(&self) -> Vec<Option<TipState>> {
        self.tips
            .iter()
            .map(|t| t.as_ref().map(|t| t.state))
            .collect()
    }
}

/// Whether any touching contact of actuator `a` sticks.
fn actuator_sticks(world: &World, tracker: &ContactTracker, a: usize) -> bool {
    world
        .driven
        .iter()
        .enumerate()
        .any(|(i, d)| d.actuator == a && tracker.sticks(i))
}

/// Whether actuator `a` is carried by the moving body (the tripod's legs)
/// rather than pushing it from a fixed base (the stage's stacks).
fn carries_moving(world: &World, a: usize) -> bool {
    world
        .driven
        .iter()
        .any(|d| d.actuator == a && d.body == world.moving)
}

/// World-frame axis of actuator `a`.
fn axis_of(world: &World, a: usize) -> Option<Vector> {
    let d = world.driven.iter().find(|d| d.actuator == a)?;
    Some(world.bodies[d.body].rotation() * Vector::new(d.axis.x, d.axis.y, d.axis.z))
}

/// Velocities along actuator `a`'s axis of the body carrying it and of the
/// body its tip touches (zero for no contact), m/s.
fn axis_velocities(world: &World, samples: &[ContactSample], a: usize) -> [f64; 2] {
    let Some(axis) = axis_of(world, a) else {
        return [0.0; 2];
    };
    let mut velocities = [0.0; 2];
    for (i, d) in world
        .driven
        .iter()
        .enumerate()
        .filter(|(_, d)| d.actuator == a)
    {
        velocities[0] = world.bodies[d.body].linvel().dot(axis);
        if let Some(other) = samples[i].other_body {
            velocities[1] = world.bodies[other].linvel().dot(axis);
        }
    }
    velocities
}

/// The friction force the contacts `group` must put on the moving body
/// along `axis`, N, two ways, and the sign that turns a force on the body
/// into the force on the tips' body:
///
/// - `measured`: the momentum balance less every other driven contact's
///   force, kinetic where it slips and as the solver left it where it
///   sticks;
/// - `unshared`: the balance less the slipping contacts' kinetic friction,
///   the load all sticking actuators share; [`stuck_share`] is this
///   group's part of it (the load [`tip_forces`] feeds the tips).
///
/// With one sticking group (the tripod's legs on one signal) the two are
/// the same number. With several, how the solver splits the load between
/// rigid contacts is arbitrary: `measured` sees the fight of tips that
/// part (how a group breaks away while stepping), the share plus the
/// constraint force of [`TipDrives::hold_together`] is the load of tips
/// held together.
fn group_force(
    setup: &EngineSetup,
    world: &World,
    tracker: &ContactTracker,
    samples: &[ContactSample],
    group: &[usize],
    moving_accel: Vector,
    axis: Vector,
) -> GroupForce {
    let mass = world.bodies[world.moving].mass();
    let total = mass * (moving_accel - Vector::from(setup.world.gravity)).dot(axis);
    let mut others = 0.0;
    let mut slipping = 0.0;
    let mut sign = 1.0;
    for (i, d) in world.driven.iter().enumerate() {
        let f = contact_force(setup, world, tracker, samples, i, axis);
        let on_body = if d.body == world.moving {
            f
        } else if samples[i].other_body == Some(world.moving) {
            -f
        } else {
            0.0
        };
        if group.contains(&i) {
            sign = if d.body == world.moving { 1.0 } else { -1.0 };
        } else {
            others += on_body;
            if !tracker.sticks(i) {
                slipping += on_body;
            }
        }
    }
    GroupForce {
        measured: total - others,
        unshared: total - slipping,
        sign,
    }
}

/// What [`group_force`] finds.
struct GroupForce {
    measured: f64,
    unshared: f64,
    sign: f64,
}

/// The part of the sticking load that the contacts `group` carry: their
/// actuators over all the touching actuators that stick ([`group_force`]).
fn stuck_share(
    world: &World,
    tracker: &ContactTracker,
    samples: &[ContactSample],
    group: &[usize],
) -> f64 {
    let mut mine: Vec<usize> = Vec::new();
    let mut all: Vec<usize> = Vec::new();
    for (i, d) in world.driven.iter().enumerate() {
        let counts = group.contains(&i) || (samples[i].touching && tracker.sticks(i));
        if counts && !all.contains(&d.actuator) {
            all.push(d.actuator);
        }
        if group.contains(&i) && !mine.contains(&d.actuator) {
            mine.push(d.actuator);
        }
    }
    mine.len() as f64 / all.len() as f64
}

/// Friction force on driven contact `i`'s tip body along `axis`, N: the
/// kinetic law `−μ_k N ŝ` while it slips (the stored impulses are those of
/// the last substep, which right after a switch is not yet the kinetic
/// value: readings of 1 N against μ_k N = 0.05 N were seen), the measured
/// impulse otherwise.
fn contact_force(
    setup: &EngineSetup,
    world: &World,
    tracker: &ContactTracker,
    samples: &[ContactSample],
    i: usize,
    axis: Vector,
) -> f64 {
    let s = &samples[i];
    let sliding = Vector::from(s.sliding);
    if !s.touching {
        return 0.0;
    }
    if tracker.sticks(i) || sliding.length() == 0.0 {
        return Vector::from(s.friction).dot(axis);
    }
    let scale = setup.actuators[world.driven[i].actuator].friction_scale;
    -setup.world.mu_k * scale * s.normal_force * sliding.normalize().dot(axis)
}

/// The static friction limit `μ_s N` of driven contact `i` at a normal
/// force of `normal_force` N, with its tip's wear scale, N.
pub(super) fn static_limit(setup: &EngineSetup, world: &World, i: usize, normal_force: f64) -> f64 {
    let scale = setup.actuators[world.driven[i].actuator].friction_scale;
    setup.world.mu_s * scale * normal_force
}

/// Friction force on each actuator's tip along its axis, N: kinetic for
/// slipping actuators ([`contact_force`]), the momentum balance of the moving body shared
/// equally by the sticking ones (module docs); `moving_accel` is the moving
/// body's acceleration over the step, m/s².
fn tip_forces(
    setup: &EngineSetup,
    world: &World,
    tracker: &ContactTracker,
    samples: &[ContactSample],
    moving_accel: Vector,
) -> Vec<f64> {
    let n = setup.actuators.len();
    let body = &world.bodies[world.moving];
    let mass = body.mass();
    let gravity = Vector::from(setup.world.gravity);
    // Force on the moving body from actuator a's contacts, along a's axis,
    // and the sign that turns it into the force on a's tip.
    let mut on_body = vec![0.0; n];
    let mut sign = vec![0.0; n];
    for (i, d) in world.driven.iter().enumerate() {
        let Some(axis) = axis_of(world, d.actuator) else {
            continue;
        };
        let f = contact_force(setup, world, tracker, samples, i, axis);
        if d.body == world.moving {
            on_body[d.actuator] += f;
            sign[d.actuator] = 1.0;
        } else if samples[i].other_body == Some(world.moving) {
            on_body[d.actuator] -= f;
            sign[d.actuator] = -1.0;
        }
    }
    let stuck: Vec<usize> = (0..n)
        .filter(|&a| sign[a] != 0.0 && actuator_sticks(world, tracker, a))
        .collect();
    if !stuck.is_empty() {
        let axis = axis_of(world, stuck[0]).unwrap_or(Vector::Y);
        let total = mass * (moving_accel - gravity).dot(axis);
        let slipping: f64 = (0..n)
            .filter(|a| !stuck.contains(a))
            .map(|a| on_body[a])
            .sum();
        for &a in &stuck {
            on_body[a] = (total - slipping) / stuck.len() as f64;
        }
    }
    (0..n).map(|a| sign[a] * on_body[a]).collect()
}
