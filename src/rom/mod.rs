//! Reduced-order (1-D) models of the two devices and their integrators.
//!
//! - [`system`]: the common description, a body on Coulomb contacts;
//! - [`stepper`]: model A, the tripod with body-relative tips (MODEL §3);
//! - [`stage`]: model B, the stage on two stack tips (MODEL §4);
//! - [`events`]: the exact event-driven integrator (prescribed tips);
//! - [`dynamic`]: both models with voltage-driven (modal) tips;
//! - [`tip`]: the voltages those tips are played;
//! - [`reference`](mod@reference): a plain fixed-step integrator kept for cross-checks.

pub mod dynamic;
pub mod events;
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
    /// Modal tip dynamics driven by a voltage.
    Voltage(Box<ModalSystem>),
}

impl Device {
    /// The friction system (for the voltage model: its prescribed-tip
    /// counterpart with the same plant).
    pub fn system(&self) -> &FrictionSystem {
        match self {
            Device::Prescribed(sys) => sys,
            Device::Voltage(v) => v.system(),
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
        match self {
            Device::Prescribed(_) => 1,
            Device::Voltage(v) => v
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
        match self {
            Device::Prescribed(sys) => simulate(sys, t0, t1, v0),
            Device::Voltage(v) => v.simulate(t0, t1, v0, &start_tips(v, t0, reference)),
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
