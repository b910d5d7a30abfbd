//! Real polynomials of low degree and exact isolation of their sign changes.
//!
//! The drive waveform is piecewise polynomial, a slipping body moves with
//! constant acceleration and a sticking body moves with a tip, so every
//! switching condition of the friction law is a polynomial in time on each
//! waveform piece. Its sign changes are isolated exactly by recursing on the
//! derivative (between two critical points a polynomial is monotone, so each
//! such interval holds at most one crossing), then refined by the Illinois
//! variant of regula falsi to machine precision. Nothing is sampled, so no
//! switch can be missed between two samples.

/// Maximum number of coefficients (degree 5, the drive waveform's degree).
pub const MAX_COEFFS: usize = 6;

/// A polynomial `p(x) = Σ c[k] x^k` of degree ≤ 5, lowest order first.
///
/// Stored inline (no allocation) because event detection builds several per
/// waveform piece.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Poly {
    c: [f64; MAX_COEFFS],
    n: usize,
}

impl Poly {
    /// Polynomial from coefficients, lowest order first (at most 6).
    pub fn new(coeffs: &[f64]) -> Self {
        assert!(
            coeffs.len() <= MAX_COEFFS,
            "degree above 5 is not supported"
        );
        let mut c = [0.0; MAX_COEFFS];
        c[..coeffs.len()].copy_from_slice(coeffs);
        Poly { c, n: coeffs.len() }.trimmed()
    }

    /// The constant polynomial `value`.
    pub fn constant(value: f64) -> Self {
        Poly::new(&[value])
    }

    /// The zero polynomial.
    pub fn zero() -> Self {
        Poly::new(&[])
    }

    /// Coefficients, lowest order first (trailing zeros removed).
    pub fn coeffs(&self) -> &[f64] {
        &self.c[..self.n]
    }

    /// Degree; the zero polynomial reports 0.
    pub fn degree(&self) -> usize {
        self.n.saturating_sub(1)
    }

    fn trimmed(mut self) -> Self {
        while self.n > 0 && self.c[self.n - 1] == 0.0 {
            self.n -= 1;
        }
        self
    }

    /// Value at `x` (Horner).
    pub fn eval(&self, x: f64) -> f64 {
        self.coeffs().iter().rev().fold(0.0, |acc, &c| acc * x + c)
    }

    /// First derivative.
    pub fn derivative(&self) -> Self {
        let mut c = [0.0; MAX_COEFFS];
        for k in 1..self.n {
            c[k - 1] = self.c[k] * k as f64;
        }
        Poly {
            c,
            n: self.n.saturating_sub(1),
        }
        .trimmed()
    }

    /// `q(x) = p(x + a)` (Taylor shift), so that a piece can be re-expanded
    /// about the current time and evaluated with small arguments.
    pub fn shifted(&self, a: f64) -> Self {
        let mut c = self.c;
        // Repeated synthetic division by (x - a): O(n²), exact for n ≤ 6.
        for i in 0..self.n {
            for k in (i..self.n - 1).rev() {
                c[k] += a * c[k + 1];
            }
        }
        Poly { c, n: self.n }.trimmed()
    }

    /// `q(x) = p(s x)`: change of time unit.
    pub fn scaled_arg(&self, s: f64) -> Self {
        let mut c = self.c;
        let mut f = 1.0;
        for ck in c.iter_mut().take(self.n) {
            *ck *= f;
            f *= s;
        }
        Poly { c, n: self.n }.trimmed()
    }

    /// `k · p(x)`.
    pub fn scaled(&self, k: f64) -> Self {
        let mut c = self.c;
        c.iter_mut().for_each(|ci| *ci *= k);
        Poly { c, n: self.n }.trimmed()
    }

    /// `p(x) + q(x)`.
    pub fn add(&self, q: &Poly) -> Self {
        let mut c = [0.0; MAX_COEFFS];
        let n = self.n.max(q.n);
        for (k, ck) in c.iter_mut().enumerate().take(n) {
            *ck = self.c[k] + q.c[k];
        }
        Poly { c, n }.trimmed()
    }

    /// `p(x) − q(x)`.
    pub fn sub(&self, q: &Poly) -> Self {
        self.add(&q.scaled(-1.0))
    }

    /// `p(x) + a + b x`.
    pub fn add_linear(&self, a: f64, b: f64) -> Self {
        self.add(&Poly::new(&[a, b]))
    }

    /// Same polynomial with the constant term set to exactly zero: used when
    /// the caller knows the value at `x = 0` is zero (a contact that has
    /// just switched), so rounding cannot create a spurious root at the start.
    pub fn with_zero_constant(&self) -> Self {
        let mut p = *self;
        if p.n > 0 {
            p.c[0] = 0.0;
        }
        p.trimmed()
    }

    /// Sign of `p` just to the right of `x`: the sign of the first
    /// non-vanishing derivative at `x` (0 only for the zero polynomial).
    pub fn sign_right_of(&self, x: f64) -> f64 {
        let mut p = *self;
        loop {
            let v = p.eval(x);
            if v != 0.0 {
                return v.signum();
            }
            if p.n <= 1 {
                return 0.0;
            }
            p = p.derivative();
        }
    }

    /// All points in `(lo, hi]` where `p` changes sign, ascending.
    pub fn sign_changes(&self, lo: f64, hi: f64) -> Roots {
        self.crossings(lo, hi, false)
    }

    /// The first point in `(lo, hi]` where `p` changes sign (a crossing that
    /// reaches zero exactly at `hi` counts).
    pub fn first_sign_change(&self, lo: f64, hi: f64) -> Option<f64> {
        self.crossings(lo, hi, true).first()
    }

    fn crossings(&self, lo: f64, hi: f64, first_only: bool) -> Roots {
        let mut out = Roots::default();
        if self.n <= 1 || hi <= lo {
            return out;
        }
        if self.n == 2 {
            let r = -self.c[0] / self.c[1];
            if r > lo && r <= hi {
                out.push(r);
            }
            return out;
        }
        if self.cannot_vanish(lo, hi) {
            return out;
        }
        if self.n == 3 {
            self.quadratic_crossings(lo, hi, &mut out);
            return out;
        }
        // Monotone pieces between the critical points.
        let crit = self.derivative().sign_changes(lo, hi);
        let mut a = lo;
        let mut sa = self.sign_right_of(lo);
        for b in crit.iter().chain(std::iter::once(hi)) {
            if b <= a {
                continue;
            }
            let fb = self.eval(b);
            if fb == 0.0 {
                // An exact zero counts only if the sign really changes there.
                let after = self.sign_right_of(b);
                if after != sa {
                    out.push(b);
                    if first_only {
                        return out;
                    }
                }
                sa = after;
            } else if fb.signum() != sa && sa != 0.0 {
                out.push(self.refine(a, b));
                if first_only {
                    return out;
                }
                sa = fb.signum();
            } else {
                sa = fb.signum();
            }
            a = b;
        }
        out
    }

    /// Cheap exclusion (for `lo ≥ 0`): `|p(x) − p(lo)| ≤ Σ |c_k| (hi^k − lo^k)`
    /// on `[lo, hi]`, so if `|p(lo)|` exceeds that, `p` has no root there.
    /// Most waveform windows hold no switch; this skips their root isolation.
    fn cannot_vanish(&self, lo: f64, hi: f64) -> bool {
        if lo < 0.0 {
            return false;
        }
        let (mut lo_k, mut hi_k) = (1.0, 1.0);
        let mut reach = 0.0;
        for k in 1..self.n {
            lo_k *= lo;
            hi_k *= hi;
            reach += self.c[k].abs() * (hi_k - lo_k);
        }
        self.eval(lo).abs() > reach * (1.0 + 1e-12)
    }

    /// Sign changes of a quadratic in `(lo, hi]`, from the closed form
    /// (the cancellation-free variant of the quadratic formula).
    fn quadratic_crossings(&self, lo: f64, hi: f64, out: &mut Roots) {
        let (c, b, a) = (self.c[0], self.c[1], self.c[2]);
        let disc = b * b - 4.0 * a * c;
        if disc <= 0.0 {
            return; // no real root, or a double root (no sign change)
        }
        let q = -0.5 * (b + if b >= 0.0 { disc.sqrt() } else { -disc.sqrt() });
        let (r1, r2) = (q / a, c / q);
        let (r1, r2) = if r1 <= r2 { (r1, r2) } else { (r2, r1) };
        for r in [r1, r2] {
            if r > lo && r <= hi {
                out.push(r);
            }
        }
    }

    /// Root in the monotone bracket `[a, b]` (signs differ).
    fn refine(&self, mut a: f64, b: f64) -> f64 {
        let mut fa = self.eval(a);
        if fa == 0.0 {
            // `a` is an exact root from the previous interval: nudge inward.
            a += (b - a) * 1e-15;
            fa = self.eval(a);
        }
        let tol = 2.0 * f64::EPSILON * a.abs().max(b.abs());
        illinois(
            |x| self.eval(x),
            Bracket {
                a,
                fa,
                b,
                fb: self.eval(b),
            },
            tol,
        )
        .root()
    }
}

/// A sign-change bracket: `f(a)` and `f(b)` have opposite signs (or one is 0).
#[derive(Clone, Copy, Debug)]
pub struct Bracket {
    /// One end.
    pub a: f64,
    /// `f(a)`.
    pub fa: f64,
    /// The other end.
    pub b: f64,
    /// `f(b)`.
    pub fb: f64,
}

impl Bracket {
    /// Best estimate of the root: an exact zero, else the secant point.
    pub fn root(&self) -> f64 {
        if self.fb == 0.0 {
            return self.b;
        }
        if self.fa == 0.0 {
            return self.a;
        }
        let x = (self.a * self.fb - self.b * self.fa) / (self.fb - self.fa);
        x.clamp(self.a.min(self.b), self.a.max(self.b))
    }
}

/// Shrink a sign-change bracket of `f` with the Illinois variant of regula
/// falsi (superlinear, never leaves the bracket) until its width is at most
/// `tol` or `f` vanishes. Used for polynomial roots, Poincaré fixed points
/// and switching instants of the integrated tip model.
pub fn illinois(mut f: impl FnMut(f64) -> f64, mut br: Bracket, tol: f64) -> Bracket {
    let mut side = 0i8;
    for _ in 0..200 {
        if br.fa == 0.0 || br.fb == 0.0 || (br.b - br.a).abs() <= tol {
            break;
        }
        let x = (br.a * br.fb - br.b * br.fa) / (br.fb - br.fa);
        let (lo, hi) = (br.a.min(br.b), br.a.max(br.b));
        let x = if x > lo && x < hi {
            x
        } else {
            0.5 * (br.a + br.b)
        };
        let fx = f(x);
        if fx.signum() == br.fb.signum() {
            br.b = x;
            br.fb = fx;
            if side == -1 {
                br.fa *= 0.5;
            }
            side = -1;
        } else {
            br.a = x;
            br.fa = fx;
            if side == 1 {
                br.fb *= 0.5;
            }
            side = 1;
        }
    }
    br
}

/// Up to five roots, ascending, stored inline.
#[derive(Clone, Copy, Debug, Default)]
pub struct Roots {
    r: [f64; MAX_COEFFS - 1],
    n: usize,
}

impl Roots {
    fn push(&mut self, x: f64) {
        if self.n < self.r.len() {
            self.r[self.n] = x;
            self.n += 1;
        }
    }
    /// The roots, ascending.
    pub fn iter(&self) -> impl Iterator<Item = f64> + '_ {
        self.r[..self.n].iter().copied()
    }
    /// The smallest root, if any.
    pub fn first(&self) -> Option<f64> {
        self.r[..self.n].first().copied()
    }
    /// Number of roots.
    pub fn len(&self) -> usize {
        self.n
    }
    /// True when there is no root.
    pub fn is_empty(&self) -> bool {
        self.n == 0
    }
}

/// Sub-intervals of `[lo, hi]` on which `|p(x)| < limit`, as `(start, end)`.
pub fn intervals_below(p: &Poly, limit: f64, lo: f64, hi: f64) -> Vec<(f64, f64)> {
    let mut cuts: Vec<f64> = vec![lo];
    cuts.extend(p.add_linear(-limit, 0.0).sign_changes(lo, hi).iter());
    cuts.extend(p.add_linear(limit, 0.0).sign_changes(lo, hi).iter());
    cuts.push(hi);
    cuts.sort_by(f64::total_cmp);
    let mut out: Vec<(f64, f64)> = Vec::new();
    for w in cuts.windows(2) {
        let (a, b) = (w[0], w[1]);
        if b > a && p.eval(0.5 * (a + b)).abs() < limit {
            match out.last_mut() {
                Some(last) if last.1 == a => last.1 = b,
                _ => out.push((a, b)),
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn from_roots(roots: &[f64]) -> Poly {
        roots.iter().fold(Poly::constant(1.0), |p, &r| {
            // p · (x − r)
            let mut c = [0.0; MAX_COEFFS];
            let pc = p.coeffs();
            for (k, &v) in pc.iter().enumerate() {
                c[k + 1] += v;
                c[k] -= r * v;
            }
            Poly::new(&c[..pc.len() + 1])
        })
    }

    #[test]
    fn isolates_close_roots_of_a_quintic() {
        let roots = [0.1, 0.1001, 0.5, 0.7, 0.9];
        let p = from_roots(&roots);
        let found: Vec<f64> = p.sign_changes(0.0, 1.0).iter().collect();
        assert_eq!(found.len(), 5);
        for (f, r) in found.iter().zip(roots) {
            assert!((f - r).abs() < 1e-12, "{f} vs {r}");
        }
        assert!((p.first_sign_change(0.2, 1.0).unwrap() - 0.5).abs() < 1e-12);
    }

    #[test]
    fn double_root_is_not_a_sign_change() {
        let p = from_roots(&[0.3, 0.3, 0.6]);
        let found: Vec<f64> = p.sign_changes(0.0, 1.0).iter().collect();
        assert_eq!(found.len(), 1);
        assert!((found[0] - 0.6).abs() < 1e-12);
    }

    #[test]
    fn root_at_the_start_is_excluded() {
        let p = from_roots(&[0.0, 0.4]);
        assert_eq!(p.sign_changes(0.0, 1.0).len(), 1);
        assert_eq!(p.sign_right_of(0.0), -1.0);
    }

    #[test]
    fn taylor_shift_preserves_values() {
        let p = Poly::new(&[1.0, -2.0, 0.5, 3.0, -1.0, 0.25]);
        let q = p.shifted(0.7);
        for x in [-1.0, 0.0, 0.3, 2.0] {
            assert!((q.eval(x) - p.eval(x + 0.7)).abs() < 1e-12);
        }
    }

    #[test]
    fn intervals_below_a_limit() {
        // p = x on [-2, 2]: |x| < 1 on (-1, 1).
        let iv = intervals_below(&Poly::new(&[0.0, 1.0]), 1.0, -2.0, 2.0);
        assert_eq!(iv.len(), 1);
        assert!((iv[0].0 + 1.0).abs() < 1e-15 && (iv[0].1 - 1.0).abs() < 1e-15);
    }
}
