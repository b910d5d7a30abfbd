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
pub mod control;
pub mod diagram;
pub mod engine;
mod geometry;
pub mod layout;
mod results;
pub mod rom;

pub use control::log_control;
pub use diagram::log_diagram;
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
    /// No viewer or server accepts the connection.
    #[error("cannot stream the recording to {url}: {message}; start a viewer first (rerun, from pip install rerun-sdk=={RERUN_VERSION}) or use --spawn")]
    Connect {
        /// The URL.
        url: String,
        /// What happened.
        message: String,
    },
    /// A viewer did not take the recording in time.
    #[error("the recording did not reach the viewer within {secs} s ({0}); is a viewer listening at the --connect URL? (any .rrd file is complete)", secs = DELIVERY_TIMEOUT.as_secs())]
    Delivery(String),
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

/// A gRPC sink to `url`, once something answers there. The SDK's sink
/// queues (and then blocks the logging calls) while it waits for a
/// connection, so a URL where nothing listens must fail here, within
/// [`CONNECT_TIMEOUT`], rather than stall the run.
fn grpc_sink(url: &str) -> Result<GrpcSink, RecordError> {
    use rerun::sink::GrpcSinkConnectionState as State;
    let uri: rerun::external::re_uri::ProxyUri = url.parse().map_err(|e| RecordError::Url {
        url: url.to_string(),
        message: format!("{e}"),
    })?;
    let sink = GrpcSink::new(uri);
    let started = std::time::Instant::now();
    loop {
        match sink.status() {
            State::Connected => return Ok(sink),
            State::Disconnected(reason) => {
                return Err(RecordError::Connect {
                    url: url.to_string(),
                    message: format!("{reason:?}"),
                })
            }
            State::Connecting { .. } if started.elapsed() > CONNECT_TIMEOUT => {
                return Err(RecordError::Connect {
                    url: url.to_string(),
                    message: format!("nothing answered within {} s", CONNECT_TIMEOUT.as_secs()),
                })
            }
            State::Connecting { .. } => std::thread::sleep(std::time::Duration::from_millis(20)),
        }
    }
}

/// How long [`open`] waits for a viewer or server to accept the connection.
pub const CONNECT_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(10);

/// How long [`close`] waits for a viewer to take the recording.
pub const DELIVERY_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(20);

/// Flush everything to the destinations and close the recording (a `.rrd`
/// file is complete when this returns). A viewer that does not take the data
/// within [`DELIVERY_TIMEOUT`] (none listening at `--connect`, say) is an
/// error, not a hang.
pub fn close(rec: RecordingStream) -> Result<(), RecordError> {
    let flushed = rec.flush_with_timeout(DELIVERY_TIMEOUT);
    if flushed.is_err() {
        // Drop the live sinks so dropping the stream does not wait again.
        rec.disconnect();
    }
    flushed.map_err(|e| RecordError::Delivery(e.to_string()))
}
