//! Results as files a user can load: CSV time series (csv crate) and a JSON
//! summary (serde_json).

mod csv_out;
mod summary;

pub use csv_out::{
    write_engine_body, write_engine_contacts, write_poincare, write_switches, write_timeseries,
    TimeSeriesSpec,
};
pub use summary::{CoreSummary, MapSummary, Summary};
