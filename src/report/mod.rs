//! Survey reports: what the crew hands the client, made from a finished survey log and the
//! profile. [`build_report`] turns log records into a plain [`Report`] (segment headers and
//! observation rows, no I/O); one module per export writes it out (ISYBAU XML, the EN 13508-2
//! exchange text, PACP tables, CSV, GeoJSON, HTML). The `report` command reads and writes
//! the files (`commands::report`).

mod build;
pub mod codes;
mod en13508_text;
mod geo;
mod html;
mod isybau;
mod model;
mod tables;

pub use build::{build_report, ReportError, ReportOptions, AT_JOINT_TOLERANCE_M};
pub use en13508_text::write_en13508_text;
pub use geo::{along, write_geojson};
pub use html::{write_html, SnapshotReader};
pub use isybau::{material_code, write_isybau};
pub use model::*;
pub use tables::{write_observations_csv, write_pacp_tables};
