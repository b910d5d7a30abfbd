//! Rerun recordings of runs (the `rerun` crate, logging SDK only).
//!
//! A recording goes to any combination of destinations ([`Destination`]): a
//! `.rrd` file (the default, written by Rerun's `FileSink`; no viewer or
//! server needed), a viewer started on this machine (`--spawn`, the `rerun`
//! executable from the `rerun-sdk` Python package of the same version), and a
//! running viewer or server over gRPC (`--connect URL`).
//!
//! What is logged is documented per entity in [`engine`] (3-D runs) and
//! [`rom`] (reduced-order runs); the default layouts are in [`layout`].
//! Values are SI (m, m/s, N, s) except where an entity's docs say otherwise.
//! Everything is logged after the run, column by column
//! (`RecordingStream::send_columns`), so the engine's step loop carries no
//! logging cost and a recording holds exactly the values of the CSV files.

mod columns;
pub mod engine;
mod geometry;
pub mod layout;
mod results;
pub mod rom;

pub use engine::log_engine_report;
pub use rom::log_rom_report;

use rerun::sink::{FileSink, GrpcSink, LogSink};
use rerun::{RecordingStream, RecordingStreamBuilder};
use std::path::PathBuf;
use thiserror::Error;

/// The `rerun` crate version recordings are written with; read them with
/// the `rerun-sdk` Python package (and viewer) of the same minor version.
pub const RERUN_VERSION: &str = "0.36.3";

/// Where a recording goes.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Destination {
    /// Write a `.rrd` file here.
    pub file: Option<PathBuf>,
    /// Start a local Rerun viewer and stream to it.
    pub spawn: bool,
    /// Stream to a running viewer or server, e.g. `rerun+http://127.0.0.1:9876/proxy`.
    pub connect: Option<String>,
}

impl Destination {
    /// Whether nothing is to be recorded.
    pub fn is_empty(&self) -> bool {
        self.file.is_none() && !self.spawn && self.connect.is_none()
    }
}

/// Why a recording could not be made.
#[derive(Debug, Error)]
pub enum RecordError {
    /// The `.rrd` file cannot be created.
    #[error("cannot write recording {path}: {message}")]
    File {
        /// The file.
        path: String,
        /// The reason.
        message: String,
    },
    /// `--connect` got something that is not a Rerun proxy URL.
    #[error("--connect {url}: {message}; expected rerun+http://HOST:PORT/proxy")]
    Url {
        /// The URL given.
        url: String,
        /// The parser's complaint.
        message: String,
    },
    /// `--spawn` could not start a viewer.
    #[error("--spawn: cannot start the Rerun viewer: {0} (install it with: pip install rerun-sdk=={RERUN_VERSION})")]
    Spawn(String),
    /// The SDK refused some data (a bug in the recorder).
    #[error("recording: {0}")]
    Log(String),
}

impl RecordError {
    /// Whether the fault is in the user's input (a bad URL) rather than the
    /// environment.
    pub fn is_input(&self) -> bool {
        matches!(self, RecordError::Url { .. })
    }
}

/// A name usable as one entity-path part (letters, digits, `_`, `-`; any
/// other character becomes `_`).
pub(crate) fn path_part(name: &str) -> String {
    name.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '_' || c == '-' {
                c
            } else {
                '_'
            }
        })
        .collect()
}

pub(crate) fn log_error(e: impl std::fmt::Display) -> RecordError {
    RecordError::Log(e.to_string())
}

/// Open a recording named `name` with the default layout `blueprint`, to
/// every destination in `dest` (`None` if `dest` is empty).
pub fn open(
    dest: &Destination,
    name: &str,
    blueprint: rerun::blueprint::Blueprint,
) -> Result<Option<RecordingStream>, RecordError> {
    if dest.is_empty() {
        return Ok(None);
    }
    let mut sinks: Vec<Box<dyn LogSink>> = Vec::new();
    if let Some(path) = &dest.file {
        let sink = FileSink::new(path).map_err(|e| RecordError::File {
            path: path.display().to_string(),
            message: e.to_string(),
        })?;
        sinks.push(Box::new(sink));
    }
    if dest.spawn {
        let info = rerun::spawn(&rerun::SpawnOptions::default())
            .map_err(|e| RecordError::Spawn(e.to_string()))?;
        let url = format!("rerun+http://127.0.0.1:{}/proxy", info.port);
        sinks.push(Box::new(grpc_sink(&url)?));
    }
    if let Some(url) = &dest.connect {
        sinks.push(Box::new(grpc_sink(url)?));
    }
    RecordingStreamBuilder::new("piezostep")
        .recording_name(name)
        .with_blueprint(blueprint)
        .set_sinks(sinks)
        .map(Some)
        .map_err(log_error)
}

fn grpc_sink(url: &str) -> Result<GrpcSink, RecordError> {
    let uri: rerun::external::re_uri::ProxyUri = url.parse().map_err(|e| RecordError::Url {
        url: url.to_string(),
        message: format!("{e}"),
    })?;
    Ok(GrpcSink::new(uri))
}

/// Flush everything to the destinations and close the recording (a `.rrd`
/// file is complete when this returns).
pub fn close(rec: RecordingStream) -> Result<(), RecordError> {
    rec.flush_blocking().map_err(log_error)?;
    drop(rec);
    Ok(())
}
