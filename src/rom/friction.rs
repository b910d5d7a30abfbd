//! Friction laws at the tip contacts: Coulomb (the default, exact and
//! event-driven), the static Stribeck law, and the bristle laws of Dahl,
//! LuGre and the elasto-plastic model.
//!
//! Notation, per contact: `v` the sliding velocity of the body past the tip
//! (`v_b − u`, m/s), `F_c = μ_k N` and `F_s = μ_s N` the Coulomb and static
//! levels of the contact (N), `z` the mean bristle deflection (m). Forces
//! returned are the friction force **on the body**, N (opposing `v`).
//!
//! - **Stribeck curve** `g(v) = F_c + (F_s − F_c) exp(−|v/v_s|^δ)`
//!   (Armstrong-Hélouvry 1991; `v_s` the Stribeck velocity, `δ` its exponent).
//! - **Stribeck** (static law): sticking as Coulomb's, with the static limit
//!   `F_s`; while sliding `F = −g(v) sgn v − σ₂ v`.
//! - **Dahl** (Dahl 1968, the `α = 1` form): `ż = v (1 − σ₀ z sgn(v) / F_c)`,
//!   `F = −(σ₀ z + σ₁ ż + σ₂ v)`; no static peak, its rigid limit is Coulomb
//!   with `μ_s = μ_k`.
//! - **LuGre** (Canudas de Wit, Olsson, Åström, Lischinsky 1995):
//!   `ż = v − σ₀ |v| z / g(v)`, `F = −(σ₀ z + σ₁ ż + σ₂ v)`. Steady sliding
//!   gives `F = −g(v) sgn v − σ₂ v`, the Stribeck law; a small displacement
//!   from rest gives `F = −σ₀ x`.
//! - **Elasto-plastic** (Dupont, Hayward, Armstrong, Altpeter 2002): LuGre
//!   with `ż = v (1 − α(z, v) σ₀ z / (g(v) sgn v))`, where `α = 0` (purely
//!   elastic, true stiction) for `|z| ≤ z_ba`, rises smoothly to 1 at the
//!   steady deflection `z_ss = g(v)/σ₀`, and is 0 whenever `z` and `v`
//!   differ in sign. `z_ba = r · z_ss` with `r` the break-away ratio.

use std::f64::consts::PI;

/// Which friction law acts at the contacts.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LawKind {
    /// Coulomb with separate static and kinetic coefficients (exact, event-driven).
    Coulomb,
    /// Static Stribeck law: Coulomb's stick, velocity-weakening slip.
    Stribeck,
    /// Dahl's bristle law (no static peak).
    Dahl,
    /// The LuGre bristle law.
    LuGre,
    /// The elasto-plastic bristle law (stiction below the break-away deflection).
    ElastoPlastic,
}

impl LawKind {
    /// Whether the law carries a bristle state `z` (integrated as a stiff ODE).
    pub fn has_bristles(self) -> bool {
        matches!(
            self,
            LawKind::Dahl | LawKind::LuGre | LawKind::ElastoPlastic
        )
    }

    /// The law's name as scenes spell it.
    pub fn name(self) -> &'static str {
        match self {
            LawKind::Coulomb => "coulomb",
            LawKind::Stribeck => "stribeck",
            LawKind::Dahl => "dahl",
            LawKind::LuGre => "lugre",
            LawKind::ElastoPlastic => "elastoplastic",
        }
    }
}

/// A friction law with its parameters (those a law does not use are ignored).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FrictionLaw {
    /// Which law.
    pub kind: LawKind,
    /// Bristle stiffness σ₀ per contact, N/m.
    pub sigma0: f64,
    /// Bristle damping σ₁ per contact, N s/m.
    pub sigma1: f64,
    /// Viscous coefficient σ₂ per contact, N s/m.
    pub sigma2: f64,
    /// Stribeck velocity v_s, m/s.
    pub stribeck_velocity: f64,
    /// Stribeck exponent δ, –.
    pub stribeck_exponent: f64,
    /// Elasto-plastic break-away deflection as a fraction of the steady
    /// deflection, `z_ba / z_ss`, 0 < r < 1.
    pub breakaway_ratio: f64,
}

impl FrictionLaw {
    /// Coulomb's law (the other parameters unused).
    pub fn coulomb() -> Self {
        FrictionLaw {
            kind: LawKind::Coulomb,
            sigma0: 0.0,
            sigma1: 0.0,
            sigma2: 0.0,
            stribeck_velocity: 0.0,
            stribeck_exponent: 2.0,
            breakaway_ratio: 0.5,
        }
    }

    /// The Stribeck curve `g(v)`, N: `F_s` at rest, `F_c` fast. Dahl's law
    /// has none: its level is `F_c` at every velocity.
    pub fn stribeck_curve(&self, fc: f64, fs: f64, v: f64) -> f64 {
        match self.kind {
            LawKind::Coulomb | LawKind::Dahl => fc,
            _ => {
                let x = (v / self.stribeck_velocity).abs();
                fc + (fs - fc) * (-x.powf(self.stribeck_exponent)).exp()
            }
        }
    }

    /// Steady sliding force on the body at sliding velocity `v ≠ 0`, N:
    /// `−g(v) sgn v − σ₂ v` (Coulomb: `−F_c sgn v`).
    pub fn sliding_force(&self, fc: f64, fs: f64, v: f64) -> f64 {
        self.slip_force(fc, fs, v.signum(), v)
    }

    /// The force of a static law on a body sliding in direction `sign`
    /// (±1) at sliding velocity `v`, N: `−g(v) sign − σ₂ v` (Coulomb:
    /// `−F_c sign`). The direction is given apart from `v` for the instant
    /// of a break-away, where `v` is still zero.
    pub fn slip_force(&self, fc: f64, fs: f64, sign: f64, v: f64) -> f64 {
        let viscous = if self.kind == LawKind::Coulomb {
            0.0
        } else {
            self.sigma2 * v
        };
        -self.stribeck_curve(fc, fs, v) * sign - viscous
    }

    /// The bristle rate `ż` (m/s) at deflection `z` (m) and sliding
    /// velocity `v` (m/s); zero for laws without bristles.
    pub fn bristle_rate(&self, z: f64, v: f64, fc: f64, fs: f64) -> f64 {
        match self.kind {
            LawKind::Coulomb | LawKind::Stribeck => 0.0,
            LawKind::Dahl => v - self.sigma0 * z * v.abs() / fc,
            LawKind::LuGre => v - self.sigma0 * z * v.abs() / self.stribeck_curve(fc, fs, v),
            LawKind::ElastoPlastic => {
                let g = self.stribeck_curve(fc, fs, v);
                v - self.plastic_fraction(z, v, g) * self.sigma0 * z * v.abs() / g
            }
        }
    }

    /// The elasto-plastic `α(z, v)`: the fraction of the sliding that is
    /// plastic (bristle slip) rather than elastic (bristle deflection).
    fn plastic_fraction(&self, z: f64, v: f64, g: f64) -> f64 {
        if z * v <= 0.0 {
            return 0.0;
        }
        let z_ss = g / self.sigma0;
        let z_ba = self.breakaway_ratio * z_ss;
        let a = z.abs();
        if a <= z_ba {
            0.0
        } else if a >= z_ss {
            1.0
        } else {
            0.5 * (PI * (a - 0.5 * (z_ss + z_ba)) / (z_ss - z_ba)).sin() + 0.5
        }
    }

    /// Friction force on the body, N, from deflection `z`, its rate `zdot`
    /// and the sliding velocity `v`: `−(σ₀ z + σ₁ ż + σ₂ v)`.
    pub fn bristle_force(&self, z: f64, zdot: f64, v: f64) -> f64 {
        -(self.sigma0 * z + self.sigma1 * zdot + self.sigma2 * v)
    }

    /// Steady bristle deflection at sliding velocity `v`, m: `g(v) sgn v / σ₀`.
    pub fn steady_deflection(&self, fc: f64, fs: f64, v: f64) -> f64 {
        self.stribeck_curve(fc, fs, v) * v.signum() / self.sigma0
    }
}

/// The quasi-static pre-sliding loop of a contact: the friction force
/// opposing a prescribed displacement `x(s) = A sin(2π s)` (m, `A` =
/// `amplitude`) over 1¼ cycles from rest with relaxed bristles, as
/// `(x, force)` pairs (m, N), `samples` per cycle. Quasi-static: the
/// rate-independent part of the law (`σ₀ z` for the bristle laws; the
/// velocity-dependent terms `σ₁ ż`, `σ₂ v` and the Stribeck dip vanish
/// as the rate goes to zero). The static laws are rigid-plastic: no
/// displacement until `F_s`, then `F_c` (Coulomb) or `g(0⁺) = F_s`
/// (Stribeck) while sliding, reversing at each turning point.
pub fn presliding_loop(
    law: &FrictionLaw,
    fc: f64,
    fs: f64,
    amplitude: f64,
    samples: usize,
) -> Vec<(f64, f64)> {
    let n = samples * 5 / 4;
    let ds = 1.0 / samples as f64;
    let x = |s: f64| amplitude * (2.0 * PI * s).sin();
    // Quasi-static: the law evaluated at a vanishing speed of the right sign.
    let quasi = FrictionLaw {
        sigma1: 0.0,
        sigma2: 0.0,
        ..*law
    };
    let tiny = 1e-12 * amplitude;
    let mut z = 0.0;
    let mut out = vec![(0.0, 0.0)];
    // Substeps per sample keep the explicit update of z far inside its
    // stability limit (the rate is ∝ σ₀ A / F_c per unit s).
    let sub = 200;
    for k in 0..n {
        for j in 0..sub {
            let s0 = (k as f64 + j as f64 / sub as f64) * ds;
            let s1 = s0 + ds / sub as f64;
            let dx = x(s1) - x(s0);
            let v = if dx >= 0.0 { tiny } else { -tiny };
            z = match law.kind {
                LawKind::Coulomb | LawKind::Stribeck => 0.0,
                _ => z + dx * quasi.bristle_rate(z, v, fc, fs) / v,
            };
        }
        let s = (k + 1) as f64 * ds;
        let force = match law.kind {
            LawKind::Coulomb | LawKind::Stribeck => {
                let v = 2.0 * PI * amplitude * (2.0 * PI * s).cos();
                let level = if law.kind == LawKind::Coulomb { fc } else { fs };
                level * v.signum()
            }
            _ => law.sigma0 * z,
        };
        out.push((x(s), force));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lugre() -> FrictionLaw {
        FrictionLaw {
            kind: LawKind::LuGre,
            sigma0: 1e5,
            sigma1: 50.0,
            sigma2: 0.01,
            stribeck_velocity: 1e-3,
            stribeck_exponent: 2.0,
            breakaway_ratio: 0.5,
        }
    }

    #[test]
    fn lugre_steady_sliding_is_its_stribeck_law() {
        // At ż = 0, z = g(v) sgn v / σ₀ and F = −g(v) sgn v − σ₂ v exactly.
        let law = lugre();
        let (fc, fs) = (0.1, 0.15);
        for v in [-3e-2, -1e-3, -2e-4, 5e-5, 1e-3, 4e-2] {
            let z = law.steady_deflection(fc, fs, v);
            let zdot = law.bristle_rate(z, v, fc, fs);
            assert!(zdot.abs() <= 1e-12 * v.abs(), "ż = {zdot} at v = {v}");
            let f = law.bristle_force(z, zdot, v);
            let expected = law.sliding_force(fc, fs, v);
            assert!((f - expected).abs() <= 1e-12 * fs, "{f} vs {expected}");
        }
        // The curve itself: F_s at rest, F_c fast, (F_s − F_c)/e at v_s.
        assert_eq!(law.stribeck_curve(fc, fs, 0.0), fs);
        assert!((law.stribeck_curve(fc, fs, 1.0) - fc).abs() < 1e-15);
        let at_vs = law.stribeck_curve(fc, fs, 1e-3);
        assert!((at_vs - fc - (fs - fc) / std::f64::consts::E).abs() < 1e-15);
    }

    #[test]
    fn elastoplastic_is_purely_elastic_below_breakaway() {
        let law = FrictionLaw {
            kind: LawKind::ElastoPlastic,
            ..lugre()
        };
        let (fc, fs) = (0.1, 0.15);
        let z_ss = fs / law.sigma0;
        // Below z_ba the whole sliding deflects the bristle: ż = v.
        for z in [0.0, 0.2 * z_ss, 0.49 * z_ss] {
            assert_eq!(law.bristle_rate(z, 1e-6, fc, fs), 1e-6);
        }
        // Unloading (z, v opposite) is elastic too.
        assert_eq!(law.bristle_rate(0.9 * z_ss, -1e-6, fc, fs), -1e-6);
        // At the steady deflection it is LuGre's rate.
        let v = 2e-3;
        let z = law.steady_deflection(fc, fs, v);
        assert!(law.bristle_rate(z, v, fc, fs).abs() < 1e-15);
    }

    #[test]
    fn a_small_displacement_gives_the_presliding_stiffness() {
        // From rest, x ≪ z_ss: F = σ₀ x (1 − σ₀ x / (2 g)) for Dahl and
        // LuGre, exactly σ₀ x for the elasto-plastic law below z_ba.
        let (fc, fs) = (0.1, 0.15);
        for kind in [LawKind::Dahl, LawKind::LuGre, LawKind::ElastoPlastic] {
            let law = FrictionLaw { kind, ..lugre() };
            let amplitude = 1e-2 * fc / law.sigma0;
            let lp = presliding_loop(&law, fc, fs, amplitude, 4000);
            let (x, f) = lp[20];
            let stiffness = f / x;
            // The loop's own curvature bound: σ₀ x / (2 F_c) ≤ 0.5 %.
            let bound = law.sigma0 * x / (2.0 * fc) + 1e-6;
            assert!(
                (stiffness / law.sigma0 - 1.0).abs() <= bound,
                "{kind:?}: {stiffness:e} N/m vs σ₀ = {:e}",
                law.sigma0
            );
        }
    }

    #[test]
    fn the_loop_saturates_at_the_law_level() {
        // A = 10 z_ss: the bristle force reaches the steady level at the
        // turning point (F_c for Dahl; F_s for LuGre at vanishing speed).
        let (fc, fs) = (0.1, 0.15);
        for (kind, level) in [(LawKind::Dahl, fc), (LawKind::LuGre, fs)] {
            let law = FrictionLaw { kind, ..lugre() };
            let lp = presliding_loop(&law, fc, fs, 10.0 * level / law.sigma0, 4000);
            let peak = lp.iter().map(|p| p.1).fold(0.0, f64::max);
            assert!(
                (peak / level - 1.0).abs() < 1e-3,
                "{kind:?}: {peak} vs {level}"
            );
        }
    }

    #[test]
    fn dahl_saturates_at_the_coulomb_level() {
        let law = FrictionLaw {
            kind: LawKind::Dahl,
            ..lugre()
        };
        let (fc, fs) = (0.1, 0.15);
        let z = fc / law.sigma0;
        assert!(law.bristle_rate(z, 0.3, fc, fs).abs() < 1e-15);
        assert_eq!(law.stribeck_curve(fc, fs, 0.0), fc);
    }
}
