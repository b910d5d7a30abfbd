//! Reduced-order (1-D) models of the two devices and their integrators.
//!
//! - [`system`]: the common description, a body on Coulomb contacts;
//! - [`stepper`]: model A, the tripod with body-relative tips (MODEL §3);
//! - [`stage`]: model B, the stage on two stack tips (MODEL §4);
//! - [`events`]: the exact event-driven integrator (prescribed tips);
//! - [`dynamic`]: both models with voltage-driven (modal) tips;
//! - [`friction`]: the friction laws (Coulomb, Stribeck, Dahl, LuGre,
//!   elasto-plastic);
//! - [`bristle`]: both models under a bristle law, a stiff ODE integrated
//!   by [`rosenbrock`] steps;
//! - [`tip`]: the voltages those tips are played;
//! - [`reference`](mod@reference): a plain fixed-step integrator kept for cross-checks.

pub mod bristle;
pub mod dynamic;
pub mod events;
pub mod friction;
pub mod reference;
pub mod release;
pub mod stage;
pub mod stepper;
pub mod system;
pub mod trajectory;

pub use events::{simulate, IntegrationError};
pub use system::{Contact, ContactState, FrictionSystem, GRAVITY};
pub use trajectory::{BodyState, Motion, Segment, Trajectory};
pub mod ode;
pub mod rosenbrock;
pub mod tip;

use crate::piezo::TipModel;
use dynamic::{ContactTip, ModalSystem, ModalTip, TipFrame};
use stepper::{stepper_system, StepperParams};
use tip::VoltageInput;

/// A reduced-order device: prescribed tips (exact, event-driven) or
/// voltage-driven tips (model A or B with tip dynamics).
#[derive(Clone, Debug)]
pub enum Device {
    /// Tips follow their waveforms exactly.
    Prescribed(FrictionSystem),
    /// Modal tip dynamics driven by a voltage (or prescribed tips under the
    /// static Stribeck law, whose sliding force varies within a segment).
    Voltage(Box<ModalSystem>),
    /// Prescribed or modal tips under a bristle friction law (Dahl, LuGre,
    /// elasto-plastic).
    Bristle(Box<bristle::BristleSystem>),
}

impl Device {
    /// The friction system (for the voltage model: its prescribed-tip
    /// counterpart with the same plant).
    pub fn system(&self) -> &FrictionSystem {
        match self {
            Device::Prescribed(sys) => sys,
            Device::Voltage(v) => v.system(),
            Device::Bristle(b) => b.modal().system(),
        }
    }

    /// The modal description of an integrated device (voltage-driven tips,
    /// or any law but Coulomb): its tips and inputs.
    pub fn modal(&self) -> Option<&ModalSystem> {
        match self {
            Device::Prescribed(_) => None,
            Device::Voltage(v) => Some(v),
            Device::Bristle(b) => Some(b.modal()),
        }
    }

    /// Whether some tip is voltage-driven (modal).
    pub fn voltage_driven(&self) -> bool {
        self.modal().is_some_and(|m| {
            m.tips()
                .iter()
                .any(|t| matches!(t, dynamic::ContactTip::Modal(_)))
        })
    }

    /// The friction law at the contacts.
    pub fn law(&self) -> friction::FrictionLaw {
        match self {
            Device::Prescribed(_) => friction::FrictionLaw::coulomb(),
            Device::Voltage(v) => *v.law(),
            Device::Bristle(b) => *b.law(),
        }
    }

    /// Drive period, s.
    pub fn period(&self) -> f64 {
        self.system().period()
    }

    /// Drive periods after which the whole device repeats: 1, or the
    /// length of a looped input that spans several periods (the lab's
    /// 30-period loop, MODEL §7B).
    pub fn loop_periods(&self) -> usize {
        match self.modal() {
            None => 1,
            Some(v) => v
                .tips()
                .iter()
                .filter_map(|t| match t {
                    dynamic::ContactTip::Modal(m) => match &m.input {
                        VoltageInput::Sampled(s) => {
                            Some((s.period / self.period()).round() as usize)
                        }
                        VoltageInput::Continuous(_) => None,
                    },
                    dynamic::ContactTip::Prescribed => None,
                })
                .fold(1, usize::max),
        }
    }

    /// Simulate `[t0, t1]` from body velocity `v0`. For voltage-driven tips
    /// the tip starts in the state `reference` has at `t0` (a previous run),
    /// or at rest under the voltage at `t0` when `reference` is `None`.
    pub fn simulate(
        &self,
        t0: f64,
        t1: f64,
        v0: f64,
        reference: Option<&Trajectory>,
    ) -> Result<Trajectory, IntegrationError> {
        self.simulate_within(t0, t1, v0, reference, trajectory::MAX_SEGMENTS)
    }

    /// [`Device::simulate`] keeping at most `limit` steps: a run continued
    /// in pieces gives each piece what is left of the memory budget
    /// ([`trajectory::MAX_SEGMENTS`]) beside the run so far.
    pub fn simulate_within(
        &self,
        t0: f64,
        t1: f64,
        v0: f64,
        reference: Option<&Trajectory>,
        limit: usize,
    ) -> Result<Trajectory, IntegrationError> {
        match self {
            Device::Prescribed(sys) => events::simulate_within(sys, t0, t1, v0, limit),
            Device::Voltage(v) => {
                v.simulate_within(t0, t1, v0, &start_tips(v, t0, reference), limit)
            }
            Device::Bristle(b) => {
                let (tips, z) = start_bristles(b, t0, reference);
                Ok(b.simulate_within(t0, t1, v0, &tips, &z, limit)?.0)
            }
        }
    }

    /// The body velocity at `t1` of [`Device::simulate`], m/s, without
    /// keeping the trajectory of a voltage-driven device (the Poincaré
    /// maps need only the end).
    pub fn end_velocity(
        &self,
        t0: f64,
        t1: f64,
        v0: f64,
        reference: Option<&Trajectory>,
    ) -> Result<f64, IntegrationError> {
        match self {
            Device::Prescribed(_) => Ok(self.simulate(t0, t1, v0, reference)?.state(t1).v),
            Device::Voltage(v) => Ok(v.end_state(t0, t1, v0, &start_tips(v, t0, reference))?.0),
            Device::Bristle(b) => {
                let (tips, z) = start_bristles(b, t0, reference);
                b.end_velocity(t0, t1, v0, &tips, &z)
            }
        }
    }
}

/// The tip states a run of `v` from `t0` starts in: those of `reference`
/// at `t0` (a previous run), or at rest under the voltage at `t0`.
fn start_tips(v: &ModalSystem, t0: f64, reference: Option<&Trajectory>) -> Vec<BodyState> {
    reference
        .and_then(|r| r.tip_states(t0))
        .unwrap_or_else(|| v.rest_tips(t0))
}

/// The tip states and bristle deflections a run of `b` from `t0` starts
/// in: those of `reference` at `t0`, or tips at rest and relaxed bristles.
fn start_bristles(
    b: &bristle::BristleSystem,
    t0: f64,
    reference: Option<&Trajectory>,
) -> (Vec<BodyState>, Vec<f64>) {
    let tips = start_tips(b.modal(), t0, reference);
    let z = reference
        .and_then(|r| r.bristle_states(t0))
        .unwrap_or_else(|| vec![0.0; tips.len()]);
    (tips, z)
}

/// Model A with the legs' modal dynamics (MODEL §3): `plant` (its `drive`
/// is the desired deflection), leg model `leg`, playing `input`.
pub fn voltage_stepper(plant: &StepperParams, leg: TipModel, input: VoltageInput) -> Device {
    let tip = ModalTip {
        model: leg,
        input,
        frame: TipFrame::Body,
        load_share: 1.0 / 3.0,
        cross: None,
    };
    Device::Voltage(Box::new(ModalSystem::new(
        stepper_system(plant),
        vec![ContactTip::Modal(Box::new(tip))],
    )))
}
