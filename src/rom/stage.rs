//! Reduced-order model B (MODEL §4): a stage resting on two stack tips.
//!
//! Each actuator's tip moves relative to the fixed base, so the stage sticks
//! to actuator `i` when `ẏ_s = ẏ_i`. The groove wedges each contact pair: with
//! contact angle `γ_c` (normal from horizontal) a vertical load `P_i` on
//! actuator `i` presses its two spheres with `P_i / (2 sin γ_c)` each, so the
//! friction available is `μ P_i / sin γ_c`.

use super::system::{Contact, FrictionSystem, GRAVITY};
use crate::waveform::Waveform;

/// Parameters of model B with prescribed tip motion.
#[derive(Clone, Copy, Debug)]
pub struct StageParams {
    /// Stage mass, kg.
    pub mass: f64,
    /// Kinetic friction coefficient.
    pub mu_k: f64,
    /// Static friction coefficient.
    pub mu_s: f64,
    /// Track tilt about the axis normal to y and gravity, rad; positive
    /// raises the +y end.
    pub tilt: f64,
    /// Contact angle of the groove flanks from horizontal, rad.
    pub contact_angle: f64,
    /// Vertical load carried by each actuator, N; `None` shares the stage's
    /// weight normal to the track equally, `M g cos θ / 2`.
    pub preload: Option<[f64; 2]>,
    /// Offset of the stage's centre of mass along y from midway between
    /// the stacks, m (moves weight onto stack 2 when positive).
    pub com_offset_y: f64,
    /// Distance between the stacks along y, m (stack 1 at −s/2).
    pub stack_spacing: f64,
    /// Height of the centre of mass above the contact points, m: the net
    /// friction `F` at the contacts tips the stage and moves `h F / s` of
    /// vertical load from stack 2 to stack 1 (0 = fixed loads).
    pub com_height: f64,
    /// Displacement of the stage along y from where it was placed, m: moves
    /// weight onto stack 2 by the lever rule when positive.
    pub travel: f64,
    /// Multiplies μ_s and μ_k at each stack's contacts (wear; 1 = new).
    pub friction_scale: [f64; 2],
    /// Drive of actuator 1 (tip position relative to the base).
    pub drive: Waveform,
    /// Phase of actuator 2 in periods: `ẏ₂(t) = ẏ₁(t + φT)`.
    pub phase: f64,
}

impl StageParams {
    /// Vertical load on each actuator, N: the preload (or half the weight
    /// normal to the track each), with the weight re-shared by the lever
    /// rule when the centre of mass is off centre (imperfection plus the
    /// stage's travel), at zero net friction.
    pub fn loads(&self) -> [f64; 2] {
        let weight = self.mass * GRAVITY * self.tilt.cos();
        let offset = self.com_offset_y + self.travel;
        lever_loads(self.preload, weight, offset, self.stack_spacing)
    }

    /// Whether model B holds at this geometry: both stacks loaded at zero
    /// friction, and the largest static friction's pitch moment (with the
    /// larger wear scale) unloading neither.
    pub fn geometry_holds(&self) -> bool {
        let loads = self.loads();
        let mu_s = self.mu_s * self.friction_scale[0].max(self.friction_scale[1]);
        let shift = largest_pitch_shift(
            self.com_height,
            self.stack_spacing,
            mu_s,
            loads,
            self.contact_angle,
        );
        let loaded = loads.iter().all(|&p| p >= 0.0);
        loaded && (self.com_height == 0.0 || shift < loads[0].min(loads[1]))
    }

    /// Vertical load moved onto stack 1 (from stack 2) per newton of net
    /// friction on the stage along y, N/N: the moment balance about the
    /// centre of mass, `(s/2)(P₂ − P₁) = δ W − h F`.
    pub fn pitch_transfer(&self) -> f64 {
        self.com_height / self.stack_spacing
    }
}

/// The vertical loads on stacks 1 and 2 (at y = ∓s/2), N: `preload` (or
/// half the `weight` each) with the weight's share moved by the lever rule
/// when the centre of mass sits `com_offset_y` from midway (m, toward
/// stack 2 when positive) over the stack spacing `s` (m).
pub fn lever_loads(preload: Option<[f64; 2]>, weight: f64, com_offset_y: f64, s: f64) -> [f64; 2] {
    let shift = weight * com_offset_y / s;
    let base = preload.unwrap_or([0.5 * weight; 2]);
    [base[0] - shift, base[1] + shift]
}

/// Vertical load, N, that the largest static friction the stage can take,
/// `μ_s (P₁ + P₂) / sin γ_c` (`loads` at zero friction), moves between the
/// stacks through its pitch moment when the centre of mass is `com_height`
/// m above the contacts and the stacks `spacing` m apart. Model B's
/// geometry holds while this stays below the lesser of the loads.
pub fn largest_pitch_shift(
    com_height: f64,
    spacing: f64,
    mu_s: f64,
    loads: [f64; 2],
    contact_angle: f64,
) -> f64 {
    com_height / spacing * mu_s * (loads[0] + loads[1]) / contact_angle.sin()
}

/// The wedge factor `1 / sin γ_c` by which the groove multiplies the friction
/// available per unit vertical load.
pub fn wedge_factor(contact_angle: f64) -> f64 {
    1.0 / contact_angle.sin()
}

/// The 1-D friction system of model B.
pub fn stage_system(p: &StageParams) -> FrictionSystem {
    let tips = [p.drive, p.drive.with_phase(p.phase)];
    let contacts = tips
        .iter()
        .zip(p.loads())
        .zip(p.friction_scale)
        .zip([1.0, -1.0])
        .map(|(((tip, load), scale), side)| Contact {
            tip: *tip,
            normal_load: load * wedge_factor(p.contact_angle),
            load_transfer: side * p.pitch_transfer() * wedge_factor(p.contact_angle),
            mu_k: p.mu_k * scale,
            mu_s: p.mu_s * scale,
        })
        .collect();
    FrictionSystem {
        mass: p.mass,
        external_force: -p.mass * GRAVITY * p.tilt.sin(),
        contacts,
    }
}

/// The constant stage velocity that φ = 1/2 sustains (MODEL §4): the level
/// `Ẏ` with `ẏ₁ > Ẏ` on exactly half of the period, i.e. the median of the
/// tip velocity over time. Found by bisection on the exact time measure.
pub fn half_period_velocity(tip: &Waveform) -> f64 {
    let (mut lo, mut hi) = tip.range_of_derivative(1);
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if time_fraction_above(tip, mid) > 0.5 {
            lo = mid;
        } else {
            hi = mid;
        }
        if hi - lo <= 4.0 * f64::EPSILON * hi.abs().max(lo.abs()) {
            break;
        }
    }
    0.5 * (lo + hi)
}

/// Fraction of a period during which the tip velocity exceeds `level`.
pub fn time_fraction_above(tip: &Waveform, level: f64) -> f64 {
    let period = tip.period();
    let mut t = 0.0;
    let mut above = 0.0;
    while t < period {
        let piece = tip.piece_after(t);
        let end = piece.end.min(period);
        let vel = piece.position.derivative();
        let (a, b) = (t - piece.start, end - piece.start);
        let mut cuts: Vec<f64> = vec![a];
        cuts.extend(vel.add_linear(-level, 0.0).sign_changes(a, b).iter());
        cuts.push(b);
        for w in cuts.windows(2) {
            if vel.eval(0.5 * (w[0] + w[1])) > level {
                above += w[1] - w[0];
            }
        }
        t = end;
    }
    above / period
}
