//! # piezostep
//!
//! A simulator for piezoelectric stick-slip steppers. Data flows one way:
//! scene ([`scene`]) → device model ([`rom`]) → analysis ([`analysis`]) →
//! records ([`record`]). The command-line front end ([`cli`]) holds no physics.
//!
//! - [`waveform`]: the C³ 5th-order drive signal (MODEL §2);
//! - [`poly`]: polynomials and exact root isolation used for event detection;
//! - [`rom`]: reduced-order models A and B and their integrators;
//! - [`analysis`]: steady state, Poincaré maps, contraction, settling,
//!   sticking sets, sensitivity (MODEL §5);
//! - [`scene`]: TOML scene files, `--set` overrides and validation;
//! - [`record`]: CSV and JSON output.

pub mod analysis;
pub mod cli;
pub mod engine;
pub mod job;
pub mod model;
pub mod poly;
pub mod record;
pub mod rom;
pub mod scene;
pub mod waveform;
