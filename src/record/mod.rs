//! Results as files a user can load: CSV time series (csv crate), a JSON
//! summary (serde_json), and Rerun recordings ([`rerun_log`]).

mod csv_out;
pub mod rerun_log;
mod summary;

pub use csv_out::{
    write_engine_body, write_engine_contacts, write_poincare, write_switches, write_table,
    write_timeseries, TimeSeriesSpec, TimeSeriesTable,
};
pub use summary::{CoreSummary, MapSummary, Summary};
