//! The scene schema. Every field is documented with its unit; defaults are
//! the values of MODEL §1.

use serde::{Deserialize, Serialize};

/// Which device the scene describes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize, Serialize, schemars::JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum DeviceKind {
    /// Tripod T-body stepper (model A).
    Tripod,
    /// Two-stack stage rig (model B).
    Stage,
}

/// A whole scene.
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Scene {
    /// Name used for output files; defaults to the file stem.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    /// The device.
    pub device: DeviceKind,
    /// Drive waveform.
    pub drive: Drive,
    /// Friction at the tip contacts.
    pub friction: Friction,
    /// Track (or stage base) orientation.
    #[serde(default)]
    pub track: Track,
    /// Tripod parameters (device = "tripod").
    #[serde(default)]
    pub tripod: Tripod,
    /// Stage parameters (device = "stage").
    #[serde(default)]
    pub stage: Stage,
    /// Integration settings.
    #[serde(default)]
    pub simulation: Simulation,
    /// Analysis settings.
    #[serde(default)]
    pub analysis: Analysis,
    /// 3-D engine settings (`piezostep run`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub engine: Option<Engine>,
    /// Position scanning (`piezostep scan`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scan: Option<Scan>,
    /// Voltage inputs (voltage-driven tips).
    #[serde(default)]
    pub voltage: Voltage,
    /// The sweep `piezostep sweep` runs when given no `--vary` (study scenes).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub study: Option<Study>,
    /// The measurement chain the run is seen through (MODEL §7): sensor,
    /// ADC, filters, velocity estimator, or video tracking.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub instrument: Option<crate::instrument::Instrument>,
    /// The release procedure (the ramp): where and when the body is let go.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub release: Option<ReleaseSpec>,
    /// Imperfections of the real plant that the feedforward design does
    /// not know of.
    #[serde(default)]
    pub imperfections: Imperfections,
    /// Runs like the lab's repeated ones: seeded random starts and
    /// run-to-run scatter of plant keys; `rom`, `validate` and
    /// `calibrate` then predict the ensemble's mean and σ.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ensemble: Option<Ensemble>,
    /// Closed-loop control (`piezostep control`): gains, the v̄ map the
    /// feedforward inverts, the sensor delay, the run length.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub control: Option<crate::control::spec::ControlSpec>,
}

/// An ensemble of runs of the reduced-order model, each from its own seeded
/// start, each plant drawn with its own run-to-run scatter; the inputs stay
/// designed for the nominal plant (as the lab's were). Member k draws from
/// ChaCha8 stream k of `seed`, so a member's result depends on the seed
/// and k only (not on `runs` or the thread count).
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Ensemble {
    /// Number of runs, 2 … 256 (the lab ran 7 per amplitude).
    pub runs: usize,
    /// Seed of the starts and the scatter.
    #[serde(default = "default_ensemble_seed")]
    pub seed: u64,
    /// Size of the random start, 0 … 1: each state component (body
    /// velocity; each voltage-driven tip's deflection and velocity;
    /// bristle deflections) starts at its rest value ± this fraction of its
    /// scale (the tip-velocity range, the peak tip amplitude, the friction
    /// level over σ₀), uniformly. 0: every run from rest.
    #[serde(default)]
    pub initial_state: f64,
    /// Run-to-run scatter of plant keys.
    #[serde(default)]
    pub scatter: Vec<ScatterSpec>,
}

fn default_ensemble_seed() -> u64 {
    1
}

/// One key's run-to-run scatter: each run's value is the scene's times
/// `1 + sigma · z`, z standard normal clipped to ±3.
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ScatterSpec {
    /// A numeric key of the plant: under `friction.`, `track.`,
    /// `tripod.`, `stage.` or `imperfections.` (e.g. `friction.mu_k`).
    pub key: String,
    /// Relative standard deviation, 0 … 0.25 (0.02 = ±2 %).
    pub sigma: f64,
}

/// A body released at rest on the tilted track, undriven (MODEL §7A's
/// friction ramp; experiments with `procedure = "release"`). The drive is
/// not used by the 1-D release model.
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ReleaseSpec {
    /// Release time on the instrument's clock (the video's t = 0 is its
    /// first frame), s.
    #[serde(default)]
    pub time: f64,
    /// The instrument's position reading at the release, m (positions are
    /// read along the slope, increasing downhill).
    #[serde(default)]
    pub start: f64,
    /// How long the 3-D engine films the slide, s.
    #[serde(default = "default_release_duration")]
    pub duration: f64,
}

fn default_release_duration() -> f64 {
    0.5
}

/// Imperfections of the built device (MODEL §7): the plant deviates from
/// the nominal scene while the feedforward inputs stay designed for the
/// nominal one. All default to the ideal device.
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct Imperfections {
    /// Actual over nominal voltage gain of each actuator (stack gain
    /// mismatch; the tripod's legs use element 0), –.
    pub gain: [f64; 2],
    /// Actual over nominal natural frequency of each actuator, –.
    pub omega_scale: [f64; 2],
    /// Timing error of actuator 2's input against actuator 1's, periods
    /// (a phase error: φ_actual = φ + phase_error; the waveform's, for
    /// kinematic tips), within ±½.
    pub phase_error: f64,
    /// Amplifier output limits [min, max], V, applied to the played
    /// voltages (saturation; sampled inputs); omitted = none.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub amplifier_limit: Option<[f64; 2]>,
    /// The amplifier's output current limit, A, in (0, 10]: a piezo is a
    /// capacitor (i = C dV/dt), so with `piezo_capacitance` it limits the
    /// played voltage's slew rate to I/C (after the clip; sampled inputs;
    /// ROM and 3-D). Bench piezo amplifiers give 10 mA to 1 A; omitted =
    /// unlimited.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub amplifier_current: Option<f64>,
    /// The capacitance each amplifier channel drives [signal 1, signal 2],
    /// F, each in (0, 1e-4] (the tripod: element 0, its three legs in
    /// parallel, 0.14 µF from their geometry and PZT-5A's ε_r ≈ 1 800
    /// with each leg's two layers in parallel, a quarter of it in series;
    /// a 10 × 10 × 18 mm stack of 0.1 mm layers: 3–5 µF). Required with
    /// `amplifier_current`, and only with it.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub piezo_capacitance: Option<[f64; 2]>,
    /// Softening of the actuators with amplitude, 1/m: each actuator's
    /// natural frequency is its own times `1 − softening × drive.amplitude`
    /// (peak-to-peak, m), the equivalent linear plant of a run at that
    /// amplitude (ROM and 3-D; the feedforward keeps the small-signal
    /// plant). PZT's ferroelastic hysteresis makes the drop linear in the
    /// amplitude; 0 … 2 000 (up to 50 % at 250 µm), the product at most
    /// 0.5. 0 = none.
    pub softening: f64,
    /// Growth of the actuators' damping with amplitude, 1/m: ζ times
    /// `1 + damping_growth × drive.amplitude` (same equivalent
    /// linearisation; the damping of PZT cantilevers grows linearly with
    /// the amplitude, their quality factor falls with the field); 0 …
    /// 1e5, the resulting ζ below 1. 0 = none.
    pub damping_growth: f64,
    /// Rate-independent hysteresis of the piezos, Bouc–Wen (n = 1) on the
    /// played voltage: the tips are driven by `V − h`, ḣ = α V̇ − β|V̇|h −
    /// γ V̇|h| (after the clip and the slew limit; sampled inputs; ROM and
    /// 3-D; every actuator alike). The feedforward is designed without it,
    /// as a lab's linear inverse is. Omitted = none.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub hysteresis: Option<crate::piezo::BoucWen>,
    /// Coupling between the stacks that the feedforward does not know of
    /// [Δκ₁₂, Δκ₂₁], within ±1, added to `voltage.coupling` in the plant
    /// (parametric coupling `G_ij = κ_ij (w/ω_j)² G_jj`; ROM and 3-D; not
    /// with a measured `voltage.frf`), –.
    pub coupling: [f64; 2],
    /// Offset [x, y] of the moving body's centre of mass from where the
    /// model puts it, m, in the body's horizontal plane (y along the
    /// motion), within ±0.1 m. The 3-D engine moves the body's centre of
    /// mass; model B
    /// shares the weight between the stacks by the lever rule over
    /// `stage.stack_spacing` (x has no first-order effect there: a stack's
    /// two flank contacts carry the load between them). Tripod ROM: no
    /// effect (its legs are lumped into one contact). Both stacks must stay
    /// loaded.
    pub com_offset: [f64; 2],
    /// Height error of each tip sphere (wear), m, positive = taller, in the
    /// model's order (grouped by actuator, each tip's spheres as the URDF
    /// lists its collisions). 3-D engine only: the stage's four spheres on
    /// the groove's two flanks constrain four of its six degrees of freedom
    /// independently, so height errors move the stage (pitch, roll,
    /// height) and leave each stack's load — model B's friction capacity —
    /// unchanged (tested to 1 %; the roll moves ~0.6 % between a stack's
    /// two flanks per 20 µm); the tripod's three legs are statically
    /// determinate, so they tilt the body. Each below its sphere's radius;
    /// omitted = none.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub sphere_height: Option<Vec<f64>>,
    /// Actual over nominal kinetic friction coefficient `friction.mu_k`, in
    /// [0.5, 2], the actual one at most `friction.mu_s` (wear, humidity,
    /// a surface the controller was not tuned on; ROM and 3-D). μ_s is
    /// kept. 1 = none.
    pub mu_k_scale: f64,
    /// Actual over nominal moving mass (`tripod.total_mass`,
    /// `stage.mass`: a payload the controller does not know of), in
    /// [0.5, 2]. The reduced-order model only: the 3-D engine takes its
    /// masses from the URDF and refuses a scale (edit the model's
    /// `<mass>` or set `engine.payload_mass`). 1 = none.
    pub mass_scale: f64,
    /// Tilt of the track the scene does not state, rad, within ±0.2,
    /// added to `track.tilt` in the plant as built (a track levelled
    /// badly; ROM and 3-D). 0 = none.
    pub tilt: f64,
}

impl Default for Imperfections {
    fn default() -> Self {
        Imperfections {
            gain: [1.0, 1.0],
            omega_scale: [1.0, 1.0],
            phase_error: 0.0,
            amplifier_limit: None,
            amplifier_current: None,
            piezo_capacitance: None,
            hysteresis: None,
            softening: 0.0,
            damping_growth: 0.0,
            coupling: [0.0, 0.0],
            com_offset: [0.0, 0.0],
            sphere_height: None,
            mu_k_scale: 1.0,
            mass_scale: 1.0,
            tilt: 0.0,
        }
    }
}

impl Imperfections {
    /// True for the ideal device (nothing to apply).
    pub fn is_ideal(&self) -> bool {
        *self == Imperfections::default()
    }
}

/// A triangular position scan (MODEL §5): step toward +y_trans, reverse the
/// drive (y_p ↔ −y_p) when the position reaches it, step back to −y_trans,
/// and so on.
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Scan {
    /// Turning positions ±y_trans, m (from the start at 0).
    pub y_trans: f64,
    /// Scan legs (reversals) to run.
    #[serde(default = "default_scan_legs")]
    pub legs: usize,
}

fn default_scan_legs() -> usize {
    4
}

/// A shipped study: what to vary and with which engines.
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Study {
    /// `KEY=SPEC` axes, as for `--vary`.
    pub vary: Vec<String>,
    /// `rom`, `3d` or `both` (default `both`).
    #[serde(default = "default_study_engine")]
    pub engine: String,
}

fn default_study_engine() -> String {
    "both".into()
}

/// The 3-D engine (MODEL §6): URDF model, actuated joints, solver settings.
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Engine {
    /// URDF file, relative to the scene file.
    pub model: String,
    /// Prismatic joints driven as actuators.
    pub actuators: Vec<String>,
    /// Signal (1 or 2) driving each actuator; omitted = all 1 for the
    /// tripod (one signal), 1, 2, … for the stage.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub signals: Option<Vec<u32>>,
    /// Tip model per actuator, "kinematic" or "voltage"; omitted = the
    /// device's `tip` for all.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tips: Option<Vec<TipMode>>,
    /// Time step, s: at most T/200 of the drive period with fixed steps;
    /// with `min_dt` (event location) the largest (base) step, at most T/50;
    /// with voltage-driven tips also at most 0.05/ω, ω their fastest mode.
    /// Shipped: tripod 1e-4 and stage 1e-5 with event location; the voltage
    /// scenes 1e-5 and 1e-6, fixed (see docs/engine.md).
    pub dt: f64,
    /// Event location: a stick/slip switch inside a step is located by
    /// rollback to steps of at most 1.5 × this, s (dt/1000 ≤ min_dt < dt);
    /// omitted or 0 = fixed steps of `dt`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub min_dt: Option<f64>,
    /// Drive cycles simulated; the last one is analysed.
    #[serde(default = "default_engine_cycles")]
    pub cycles: usize,
    /// Time the device rests on its contacts before driving, s.
    #[serde(default = "default_settle")]
    pub settle_time: f64,
    /// Velocity solver iterations (substeps) per step.
    #[serde(default = "default_iterations")]
    pub solver_iterations: usize,
    /// Contact spring natural frequency, Hz.
    #[serde(default = "default_contact_frequency")]
    pub contact_frequency: f64,
    /// Contact spring damping ratio.
    #[serde(default = "one")]
    pub contact_damping: f64,
    /// Gap below which Rapier makes (speculative) contact points, m, in
    /// (0, 0.02]. The default 1e-4 is ours: Rapier's own 0.02 turned every
    /// part within 2 cm of the track into a force-free solver constraint.
    #[serde(default = "default_prediction_distance")]
    pub prediction_distance: f64,
    /// CSV and recording decimation: write every N-th base step (shipped:
    /// 100 frames per period).
    #[serde(default = "default_log_every")]
    pub log_every: usize,
    /// Build the engine's own Poincaré maps (MODEL §5: the steady world's
    /// body velocity set to X, one period driven) over the ROM's region,
    /// points and offsets; they give the 3-D `fixed_point`, `contraction`,
    /// `contraction_worst` and κ_est. Each map sample is one simulated
    /// period, so `false` saves `poincare_points × poincare_shifts`
    /// periods (sweeps that do not need γ).
    #[serde(default = "yes")]
    pub poincare: bool,
    /// Wear: friction multiplier per actuator (1 = new); model B (the
    /// stage's ROM) applies it too.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub friction_scale: Option<Vec<f64>>,
    /// Wear: sphere-radius multiplier per actuator (1 = new).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub radius_scale: Option<Vec<f64>>,
    /// Extra point mass on the moving body, kg.
    #[serde(default)]
    pub payload_mass: f64,
    /// Offset of the payload from the moving body's centre of mass, m.
    #[serde(default)]
    pub payload_offset: [f64; 3],
}

impl Engine {
    /// The event-location floor, s, if event location is on
    /// (`min_dt` given and not 0).
    pub fn event_location(&self) -> Option<f64> {
        self.min_dt.filter(|&m| m != 0.0)
    }
}

fn default_engine_cycles() -> usize {
    20
}
fn default_settle() -> f64 {
    0.02
}
fn default_iterations() -> usize {
    4
}
fn default_contact_frequency() -> f64 {
    3000.0
}
fn default_prediction_distance() -> f64 {
    1e-4
}
fn yes() -> bool {
    true
}
fn default_log_every() -> usize {
    10
}

/// Waveform family.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize, Serialize, schemars::JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum WaveformKind {
    /// The C³ piecewise 5th-order waveform of MODEL §2.
    Poly5,
}

/// Drive waveform (MODEL §2).
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Drive {
    /// Waveform family.
    #[serde(default = "default_waveform")]
    pub waveform: WaveformKind,
    /// Frequency, Hz.
    pub frequency: f64,
    /// Skew `t_n/T`: fraction of the period spent on the rising stroke,
    /// 0.2638 … 0.7362 (outside, the C³ strokes are not monotone).
    pub skew: f64,
    /// Peak-to-peak tip amplitude, m.
    pub amplitude: f64,
    /// +1 or −1 (reverses the waveform, hence the motion).
    #[serde(default = "one")]
    pub direction: f64,
    /// Phase of actuator 2 in periods, `ẏ₂(t) = ẏ₁(t + φT)`, 0 ≤ φ ≤ 1.
    #[serde(default)]
    pub phase: f64,
}

/// Friction at the tip contacts: the coefficients, and the law of the
/// reduced-order models (the 3-D engine is Coulomb).
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Friction {
    /// Kinetic coefficient μ_k (the Coulomb level `F_c = μ_k N`).
    pub mu_k: f64,
    /// Static coefficient μ_s ≥ μ_k (the static level `F_s = μ_s N`).
    pub mu_s: f64,
    /// Friction law of the reduced-order models: "coulomb" (exact,
    /// event-driven), "stribeck" (Coulomb's stick, Stribeck-curve slip),
    /// "dahl", "lugre" or "elastoplastic" (bristle laws, a stiff ODE).
    #[serde(default, skip_serializing_if = "LawName::is_coulomb")]
    pub law: LawName,
    /// Bristle stiffness σ₀ per contact (model A: the three legs together;
    /// model B: one stack's sphere pair), N/m; default 1e5 (Canudas de Wit
    /// et al. 1995).
    #[serde(default = "default_sigma0")]
    pub sigma0: f64,
    /// Bristle damping σ₁ per contact, N s/m; omitted = √(σ₀ M) (Canudas de
    /// Wit et al.'s √σ₀ for their 1 kg mass: a bristle damping ratio of ½ on
    /// the moving mass M), for Dahl too (Dahl's own law is σ₁ = 0: set it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sigma1: Option<f64>,
    /// Viscous coefficient σ₂ per contact, N s/m; default 0 (keeps the
    /// rigid limit Coulomb's).
    #[serde(default = "zero_f64")]
    pub sigma2: f64,
    /// Stribeck velocity v_s of `g(v) = F_c + (F_s − F_c) exp(−|v/v_s|^δ)`,
    /// m/s; default 1e-3 (Canudas de Wit et al. 1995).
    #[serde(default = "default_stribeck_velocity")]
    pub stribeck_velocity: f64,
    /// Stribeck exponent δ, –; default 2 (Armstrong-Hélouvry's Gaussian).
    #[serde(default = "two")]
    pub stribeck_exponent: f64,
    /// Elasto-plastic break-away deflection as a fraction of the steady
    /// deflection, z_ba / z_ss, 0 < r < 1; default 0.5.
    #[serde(default = "half")]
    pub breakaway_ratio: f64,
    /// Bristle laws: the sliding speed below which a contact is reported
    /// stuck (the bristle carries it in pre-sliding), m/s; omitted = the
    /// Stribeck velocity.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stick_velocity: Option<f64>,
}

/// The friction laws a scene can choose (`friction.law`).
#[derive(
    Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize, Serialize, schemars::JsonSchema,
)]
#[serde(rename_all = "lowercase")]
pub enum LawName {
    /// Coulomb with μ_s and μ_k, true stick and slip.
    #[default]
    Coulomb,
    /// Static Stribeck law.
    Stribeck,
    /// Dahl's bristle law.
    Dahl,
    /// The LuGre bristle law.
    Lugre,
    /// The elasto-plastic bristle law.
    Elastoplastic,
}

impl LawName {
    /// True for the default law (skipped when a scene is written).
    pub fn is_coulomb(&self) -> bool {
        *self == LawName::Coulomb
    }
}

/// Track orientation.
#[derive(Clone, Debug, PartialEq, Default, Deserialize, Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Track {
    /// Tilt about the horizontal axis normal to y, rad; positive raises the
    /// +y end, so motion toward +y goes uphill.
    #[serde(default)]
    pub tilt: f64,
    /// Roll about the y axis, rad; positive raises the +x side (3-D engine
    /// only: the 1-D models have no lateral direction).
    #[serde(default)]
    pub roll: f64,
}

/// How the tripod's tips move.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize, Serialize, schemars::JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum TipMode {
    /// The tips follow the waveform exactly.
    Kinematic,
    /// The tips obey the modal leg dynamics driven by a voltage.
    Voltage,
}

/// Feedforward input for voltage-driven tips (`tripod.input`, `stage.input`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize, Serialize, schemars::JsonSchema)]
pub enum InputName {
    /// `V_DC = y_p/K_DC`.
    #[serde(rename = "dc")]
    Dc,
    /// `V_piezo`, dynamics inversion.
    #[serde(rename = "inverse")]
    Inverse,
    /// `V_piezo + V_friction`.
    #[serde(rename = "inverse+friction")]
    InverseFriction,
    /// The optimal inverse with coupling (MODEL §4).
    #[serde(rename = "optimal")]
    Optimal,
    /// Samples from `voltage.file` (e.g. written by `piezostep feedforward`).
    #[serde(rename = "file")]
    File,
    /// The optimal inverse prepared as in the lab (MODEL §7B; `voltage.lab`).
    #[serde(rename = "lab")]
    Lab,
}

/// Tripod T-body stepper (MODEL §1A).
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct Tripod {
    /// Total moving mass M_t (body + 3 legs), kg.
    pub total_mass: f64,
    /// Mass of one leg M_l, kg.
    pub leg_mass: f64,
    /// Tip motion: "kinematic" (prescribed) or "voltage".
    pub tip: TipMode,
    /// Feedforward input when `tip = "voltage"`.
    pub input: InputName,
    /// First bending mode of the legs (MODEL §1A).
    pub leg: Leg,
}

impl Default for Tripod {
    fn default() -> Self {
        Tripod {
            total_mass: 0.0276,
            leg_mass: 0.00281,
            tip: TipMode::Kinematic,
            input: InputName::InverseFriction,
            leg: Leg::default(),
        }
    }
}

/// First bending mode of a bimorph leg (MODEL §1A, §3).
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct Leg {
    /// Natural frequency ω₁, rad/s.
    pub omega: f64,
    /// Damping ratio ζ₁.
    pub zeta: f64,
    /// Body-acceleration coupling K₁.
    pub k1: f64,
    /// Tip-force coupling K₂, 1/kg.
    pub k2: f64,
    /// Voltage gain K₃, m/(V s²).
    pub k3: f64,
}

impl Default for Leg {
    fn default() -> Self {
        Leg {
            omega: 1501.0,
            zeta: 0.045,
            k1: -1.57,
            k2: 2.8e3,
            k3: 5.22,
        }
    }
}

/// Two-stack stage rig (MODEL §1B).
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct Stage {
    /// Stage mass M, kg.
    pub mass: f64,
    /// Contact angle γ_c of the groove flanks from horizontal, rad.
    pub contact_angle: f64,
    /// Vertical load on each actuator [P₁, P₂], N; omitted = half the
    /// stage's weight normal to the track each.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub preload: Option<[f64; 2]>,
    /// Tip motion: "kinematic" (prescribed) or "voltage" (stack dynamics).
    pub tip: TipMode,
    /// Feedforward input when `tip = "voltage"`.
    pub input: InputName,
    /// First resonance of each stack (MODEL §1B).
    pub stack: Stack,
    /// Distance between the two stacks along y, m (the URDF's stack
    /// mounts, ±6 mm): the lever over which model B shares the weight when
    /// the centre of mass is off (`imperfections.com_offset`).
    pub stack_spacing: f64,
    /// Height of the stage's centre of mass above its contact points, m.
    /// Friction at the contacts then tips the stage, and the moment moves
    /// load between the stacks by the lever rule: model B with loads that
    /// follow the net friction. 0 (the default) = fixed loads, MODEL §1B.
    /// `piezostep run` takes it from the 3-D model for its comparison.
    pub com_height: f64,
    /// The stage's displacement along y from where it was placed, m: model
    /// B shares the weight between the stacks at this position (the lever
    /// rule, as for `imperfections.com_offset`). 0 (the default) = centred.
    /// `piezostep run` compares at the 3-D stage's mean position over its
    /// last cycle.
    pub travel: f64,
}

impl Default for Stage {
    fn default() -> Self {
        Stage {
            mass: 0.006,
            contact_angle: 0.908,
            preload: None,
            tip: TipMode::Kinematic,
            input: InputName::Optimal,
            stack: Stack::default(),
            stack_spacing: 0.012,
            com_height: 0.0,
            travel: 0.0,
        }
    }
}

/// First resonance of the two stacks (MODEL §1B, §4:
/// `ÿ_i + 2ζω ẏ_i + ω² y_i = K₁ F_i + K₂ V_i`).
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct Stack {
    /// Natural frequency of each stack [ω₁, ω₂], rad/s (MODEL §1B: 4147
    /// and 6150 Hz).
    pub omega: [f64; 2],
    /// Damping ratio ζ.
    pub zeta: f64,
    /// Static gain K_DC = K₂/ω², m/V (MODEL §1B: −18.76 dB re 1 µm/V).
    pub dc_gain: f64,
    /// Tip-force coupling K₁ (1 / effective tip mass), 1/kg; F is the
    /// friction force the stage exerts on the tip. 1000 (1 g) is assumed:
    /// MODEL gives none.
    pub force_gain: f64,
}

impl Default for Stack {
    fn default() -> Self {
        Stack {
            omega: [
                2.0 * std::f64::consts::PI * 4147.0,
                2.0 * std::f64::consts::PI * 6150.0,
            ],
            zeta: 0.0159,
            dc_gain: 10f64.powf(-18.76 / 20.0) * 1e-6,
            force_gain: 1.0e3,
        }
    }
}

/// Voltage inputs of voltage-driven tips (both devices): DAC, limits,
/// coupling between the actuators and the optimal inverse's settings.
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct Voltage {
    /// DAC sample rate, Hz; rounded to a whole number of samples per
    /// period, samples linearly interpolated. 0 = the ideal continuous
    /// input (dc/inverse/inverse+friction on the tripod only).
    pub dac_rate: f64,
    /// Allowed input range [min, max], V (the stacks: −20 … 130 V);
    /// out-of-range inputs are reported, and clipped if `clip`; omitted =
    /// unlimited.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub range: Option<[f64; 2]>,
    /// Clip inputs to `range` (otherwise out-of-range inputs are only reported).
    pub clip: bool,
    /// Input CSV for `input = "file"` (relative to the scene): `time_s,
    /// v1_V[, v2_V]`, one period.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub file: Option<String>,
    /// Parametric coupling between the two stacks [κ₁₂, κ₂₁], –:
    /// `G_ij = κ_ij (w/ω_j)² G_jj`, zero at DC, growing with frequency.
    pub coupling: [f64; 2],
    /// Measured 2×2 frequency response CSV (relative to the scene; columns
    /// `frequency_hz, g11_re, g11_im, g12_re, …, g22_im`, m/V); replaces
    /// `coupling` and is what the optimal inverse is designed from.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub frf: Option<String>,
    /// Optimal inverse settings.
    pub optimal: Optimal,
    /// The lab's preparation of the optimal inverse (`input = "lab"`).
    pub lab: crate::piezo::feedforward::LabPipeline,
}

impl Default for Voltage {
    fn default() -> Self {
        Voltage {
            dac_rate: 200e3,
            range: None,
            clip: false,
            file: None,
            coupling: [0.0, 0.0],
            frf: None,
            optimal: Optimal::default(),
            lab: Default::default(),
        }
    }
}

/// The optimal inverse's weights and window (MODEL §4).
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct Optimal {
    /// Tracking weight gain K (for µm and µm/V; MODEL §4: 1e5).
    pub q_gain: f64,
    /// ω_c/2π: weight corner and tracking cut-off, Hz (MODEL §4: 3 kHz).
    pub cutoff: f64,
    /// Periods of zero trajectory before the drive (pre-actuation).
    pub pre_periods: usize,
    /// Periods of desired trajectory in the window (odd: the central one is played).
    pub periods: usize,
    /// Periods of zero trajectory after it (post-actuation).
    pub post_periods: usize,
}

impl Default for Optimal {
    fn default() -> Self {
        Optimal {
            q_gain: 1e5,
            cutoff: 3000.0,
            pre_periods: 20,
            periods: 11,
            post_periods: 20,
        }
    }
}

/// Integration settings.
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct Simulation {
    /// Drive cycles simulated from rest to reach the steady state.
    pub max_cycles: usize,
    /// Two consecutive cycles count as steady when their velocities differ
    /// by at most this fraction of the tip-velocity range (a friction law
    /// other than Coulomb is held to at least 1e-7: its adaptive steps'
    /// grid changes from cycle to cycle).
    pub steady_tolerance: f64,
    /// Output samples per drive cycle in the CSV time series.
    pub samples_per_cycle: usize,
    /// Relative error allowed per Rosenbrock step of a bristle friction
    /// law (`friction.law` = dahl, lugre, elastoplastic), –.
    pub bristle_tolerance: f64,
}

impl Default for Simulation {
    fn default() -> Self {
        Simulation {
            max_cycles: 200,
            steady_tolerance: 1e-9,
            samples_per_cycle: 500,
            bristle_tolerance: 1e-7,
        }
    }
}

/// Analysis settings (MODEL §5).
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct Analysis {
    /// Initial velocities sampled per Poincaré map.
    pub poincare_points: usize,
    /// Offsets τ of the shifted maps, evenly spread over the period.
    pub poincare_shifts: usize,
    /// Velocity region [X_min, X_max] of the maps, m/s; omitted = the
    /// tip-velocity range and the steady body velocity, widened by ¼ of the
    /// width on each side.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub poincare_region: Option<[f64; 2]>,
    /// Settling threshold, fraction of the first cycle's distance (MODEL
    /// §5: 0.02).
    pub settling_threshold: f64,
    /// Relative parameter error of the sensitivity study (±), –.
    pub sensitivity_step: f64,
    /// Scene keys perturbed by the sensitivity study; omitted = the
    /// device's defaults: ω₁, ζ₁, M_t, μ_k for voltage legs; M_t, μ_k for
    /// kinematic legs; stack ω₁ (`stage.stack.omega[0]`), ζ, M, μ_k for
    /// voltage stacks; M, μ_k for kinematic stacks.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub sensitivity_keys: Option<Vec<String>>,
}

impl Default for Analysis {
    fn default() -> Self {
        Analysis {
            poincare_points: 41,
            poincare_shifts: 10,
            poincare_region: None,
            settling_threshold: 0.02,
            sensitivity_step: 0.05,
            sensitivity_keys: None,
        }
    }
}

impl Scene {
    /// Keys perturbed by the sensitivity study.
    pub fn sensitivity_keys(&self) -> Vec<String> {
        if let Some(keys) = &self.analysis.sensitivity_keys {
            return keys.clone();
        }
        let tip = match self.device {
            DeviceKind::Tripod => self.tripod.tip,
            DeviceKind::Stage => self.stage.tip,
        };
        let keys: &[&str] = match (self.device, tip) {
            (DeviceKind::Tripod, TipMode::Voltage) => &[
                "tripod.leg.omega",
                "tripod.leg.zeta",
                "tripod.total_mass",
                "friction.mu_k",
            ],
            (DeviceKind::Tripod, TipMode::Kinematic) => &["tripod.total_mass", "friction.mu_k"],
            (DeviceKind::Stage, TipMode::Voltage) => &[
                "stage.stack.omega[0]",
                "stage.stack.zeta",
                "stage.mass",
                "friction.mu_k",
            ],
            (DeviceKind::Stage, TipMode::Kinematic) => &["stage.mass", "friction.mu_k"],
        };
        keys.iter().map(|s| s.to_string()).collect()
    }
}

fn default_waveform() -> WaveformKind {
    WaveformKind::Poly5
}
fn default_sigma0() -> f64 {
    1e5
}
fn zero_f64() -> f64 {
    0.0
}
fn default_stribeck_velocity() -> f64 {
    1e-3
}
fn two() -> f64 {
    2.0
}
fn half() -> f64 {
    0.5
}
fn one() -> f64 {
    1.0
}
