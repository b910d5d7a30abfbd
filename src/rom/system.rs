//! The 1-D friction system both reduced-order models reduce to: one body of
//! mass `M` on `n` Coulomb contacts, each dragging the body toward its own
//! tip velocity, plus a constant external force (gravity on a tilted track).
//!
//! Model A (tripod, tip deflection relative to the body) and model B (stage on
//! two stack tips, deflection relative to the base) differ only in how they
//! fill this description; see [`crate::rom::stepper`] and [`crate::rom::stage`].
//!
//! A contact's normal load may follow the net friction `F` on the body,
//! `N_i(F) = N_i + c_i F` (`Contact::load_transfer`): friction acting below
//! the body's centre of mass tips it, and the moment moves load from one
//! support to the other (model B with `stage.com_height`). `F` is itself
//! the sum of the contacts' friction, so the slipping body's acceleration
//! solves `F = Σ −μ_k s_i (N_i + c_i F)`: still constant between switches,
//! and the event integrator stays exact. With every `c_i = 0` the loads are
//! fixed, as MODEL §3/§4 state them.

use crate::waveform::Waveform;

/// Standard gravity, m/s².
pub const GRAVITY: f64 = 9.81;

/// One Coulomb friction contact.
#[derive(Clone, Copy, Debug)]
pub struct Contact {
    /// The body velocity at which this contact does not slide, as a waveform:
    /// the stack tip's velocity for model B, `−ẏ_p` for model A.
    pub tip: Waveform,
    /// Normal force pressing the contact when the net friction on the body
    /// is zero, N.
    pub normal_load: f64,
    /// Change of the normal load per newton of net friction force on the
    /// body along y, N/N (0 = a fixed load; see the module docs).
    pub load_transfer: f64,
    /// Kinetic friction coefficient.
    pub mu_k: f64,
    /// Static friction coefficient (≥ `mu_k`).
    pub mu_s: f64,
}

impl Contact {
    /// Kinetic friction force on the body, N, when the body slides past the
    /// tip with `sign = sign(v − u)` (at zero net friction).
    pub fn kinetic_force(&self, sign: f64) -> f64 {
        -self.mu_k * self.normal_load * sign
    }
    /// Largest static friction force, N (at zero net friction).
    pub fn static_limit(&self) -> f64 {
        self.mu_s * self.normal_load
    }
    /// Normal load when the net friction on the body is `net_friction` N, N.
    pub fn load_at(&self, net_friction: f64) -> f64 {
        self.normal_load + self.load_transfer * net_friction
    }
    /// The Coulomb and static levels `(F_c, F_s) = (μ_k N, μ_s N)`, N, that
    /// every friction law is parameterised by ([`crate::rom::friction`]).
    pub fn levels(&self) -> (f64, f64) {
        (self.mu_k * self.normal_load, self.static_limit())
    }
}

/// Stick or slip of one contact.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ContactState {
    /// The body moves with the tip; friction is whatever holds it there.
    Stick,
    /// The body slides past the tip; the value is `sign(v − u)` (±1).
    Slip(f64),
}

impl ContactState {
    /// True while sticking.
    pub fn is_stick(&self) -> bool {
        matches!(self, ContactState::Stick)
    }
}

/// A body on Coulomb contacts driven by periodic tips.
#[derive(Clone, Debug)]
pub struct FrictionSystem {
    /// Moving mass, kg.
    pub mass: f64,
    /// Constant force along `y` other than friction, N (−M g sin θ on a track
    /// tilted up toward +y).
    pub external_force: f64,
    /// The contacts (1 for model A, 2 for model B).
    pub contacts: Vec<Contact>,
}

impl FrictionSystem {
    /// The largest friction the contacts give while sliding, Σ μ_k N (loads
    /// at zero net friction), N. A
    /// constant `external_force` at least this large keeps a sliding body
    /// accelerating: it never sticks again and has no periodic steady state.
    pub fn kinetic_capacity(&self) -> f64 {
        self.contacts.iter().map(|c| c.mu_k * c.normal_load).sum()
    }

    /// Drive period, s (all tips share one frequency).
    pub fn period(&self) -> f64 {
        self.contacts[0].tip.period()
    }

    /// Range of tip velocities over a period, over all contacts, m/s.
    pub fn tip_velocity_range(&self) -> (f64, f64) {
        self.contacts
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), c| {
                let (a, b) = c.tip.range_of_derivative(1);
                (lo.min(a), hi.max(b))
            })
    }

    /// Largest tip amplitude over all contacts, m (0 for none).
    pub fn peak_tip_amplitude(&self) -> f64 {
        self.contacts
            .iter()
            .map(|c| c.tip.amplitude())
            .fold(0.0, f64::max)
    }

    /// Largest tip acceleration magnitude over all contacts, m/s².
    pub fn peak_tip_acceleration(&self) -> f64 {
        self.contacts
            .iter()
            .map(|c| c.tip.peak_acceleration())
            .fold(0.0, f64::max)
    }

    /// Friction force needed to keep the body on the tips of `group` at time
    /// `t`, given the kinetic forces of all other contacts in `states`:
    /// `F_hold = F − Σ F_other(F)` with the net friction `F = M u̇ − F_ext`.
    pub fn holding_force(
        &self,
        lead: usize,
        group: &[usize],
        states: &[ContactState],
        t: f64,
    ) -> f64 {
        let accel = self.contacts[lead].tip.acceleration(t);
        self.holding_at(group, states, accel)
    }

    /// Friction force the contacts of `group` must give for the body to
    /// accelerate at `accel` m/s², the others slipping as in `states`, N:
    /// `F − (K₀ + K₁ F)` at the net friction `F = M a − F_ext`.
    pub fn holding_at(&self, group: &[usize], states: &[ContactState], accel: f64) -> f64 {
        let (k0, k1) = self.kinetic_sum(group, states);
        // Written so that fixed loads (k1 = 0) round as `M a − Σ − F_ext`.
        self.mass * (1.0 - k1) * accel - k0 - self.external_force * (1.0 - k1)
    }

    /// Sum of the kinetic forces of the slipping contacts not in `exclude`,
    /// as `(K₀, K₁)`: the sum is `K₀ + K₁ F` at net friction `F`, N.
    pub fn kinetic_sum(&self, exclude: &[usize], states: &[ContactState]) -> (f64, f64) {
        states
            .iter()
            .enumerate()
            .filter(|(i, _)| !exclude.contains(i))
            .fold((0.0, 0.0), |(k0, k1), (i, s)| match s {
                ContactState::Slip(sign) => {
                    let c = &self.contacts[i];
                    (
                        k0 + c.kinetic_force(*sign),
                        k1 - c.mu_k * c.load_transfer * sign,
                    )
                }
                ContactState::Stick => (k0, k1),
            })
    }

    /// Net friction on the body when every contact slips as in `states`, N:
    /// the solution of `F = K₀ + K₁ F`.
    pub fn free_friction(&self, states: &[ContactState]) -> f64 {
        let (k0, k1) = self.kinetic_sum(&[], states);
        k0 / (1.0 - k1)
    }

    /// Body acceleration when every contact slips as in `states`, m/s².
    pub fn free_acceleration(&self, states: &[ContactState]) -> f64 {
        (self.external_force + self.free_friction(states)) / self.mass
    }

    /// Net friction on the body while it accelerates at `accel` m/s², N:
    /// `M a − F_ext`.
    pub fn net_friction(&self, accel: f64) -> f64 {
        self.mass * accel - self.external_force
    }

    /// Combined static limit of a group of contacts, as `(L₀, L₁)`: the
    /// limit is `L₀ + L₁ F` at net friction `F`, N.
    pub fn static_limit(&self, group: &[usize]) -> (f64, f64) {
        group.iter().fold((0.0, 0.0), |(l0, l1), &i| {
            let c = &self.contacts[i];
            (l0 + c.static_limit(), l1 + c.mu_s * c.load_transfer)
        })
    }

    /// Combined static limit of `group` at net friction `net_friction`, N.
    pub fn static_limit_at(&self, group: &[usize], net_friction: f64) -> f64 {
        let (l0, l1) = self.static_limit(group);
        l0 + l1 * net_friction
    }

    /// Whether any contact's load follows the net friction.
    pub fn transfers_load(&self) -> bool {
        self.contacts.iter().any(|c| c.load_transfer != 0.0)
    }
}
