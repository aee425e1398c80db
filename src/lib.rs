//! pipescout: one binary that surveys a sewer pipe with a robot. The library holds every
//! stage as a plain type; `main.rs` only parses the command line.
//!
//! Data flows one way: [`source`] → [`perception`] → [`estimate`] → [`surveylog`] → views
//! (`tui`, headless progress, reports). Operator intent → safety gate → device drivers → buses.

pub mod bench;
pub mod commands;
pub mod estimate;
pub mod eval;
pub mod hw;
pub mod perception;
pub mod profile;
pub mod report;
pub mod source;
pub mod survey;
pub mod surveylog;
pub mod synth;
pub mod train;
pub mod tui;
pub mod tune;
