//! # piezostep
//!
//! A simulator for piezoelectric stick-slip steppers. Data flows one way:
//! scene ([`scene`]) → plans ([`plan`], the one junction: nothing below it
//! sees a scene) → device ([`rom`] for the 1-D models; [`model`] +
//! [`engine`] for the 3-D one) → analysis ([`analysis`]) → records
//! ([`record`]); [`job`] wires them for each command, on a plan. The
//! command-line front end ([`cli`]) holds no physics.
//!
//! - [`waveform`]: the C³ 5th-order drive signal (MODEL §2);
//! - [`poly`]: polynomials and exact root isolation used for event detection;
//! - [`piezo`]: actuator tip dynamics, coupling, feedforward voltages;
//! - [`rom`]: reduced-order models A and B and their integrators;
//! - [`analysis`]: steady state, Poincaré maps, contraction, settling,
//!   sticking sets, sensitivity (MODEL §5);
//! - [`scene`]: TOML scene files, `--set` overrides and validation;
//! - [`plan`]: a scene resolved once into typed plans (device as designed
//!   and as built, drive, inputs, engine setup, analysis settings);
//! - [`model`]: URDF → checked device description (urdf-rs);
//! - [`engine`]: the Rapier world, contact hooks, stick/slip, step loop;
//! - [`control`]: closed-loop control over the physics (controllers, the
//!   sensor chain in the loop, the closed loop's step map);
//! - [`job`]: the reduced-order and 3-D jobs and their comparison;
//! - [`record`]: CSV and JSON output, Rerun recordings;
//! - [`study`]: parameter sweeps (parallel, resumable, sharded) and merging;
//! - [`text`]: numbers and names as messages show and check them.

// Every public item is documented (CI: clippy with -D warnings).
#![warn(missing_docs)]

pub mod analysis;
pub mod cli;
pub mod control;
pub mod engine;
pub mod experiment;
pub mod instrument;
pub mod job;
pub mod model;
pub mod piezo;
pub mod plan;
pub mod poly;
pub mod record;
pub mod rom;
pub mod scene;
pub mod study;
pub mod text;
pub mod waveform;
