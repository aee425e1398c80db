//! The profile's `[hardware]` section: which devices the robot has, on which bus, with which
//! register map and limits. Filled in by the hardware drivers; here it only has to parse,
//! default to the simulated robot, and validate.

use super::schema::Invalid;
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HardwareConfig {
    /// Run against the built-in simulated robot instead of real ports.
    pub simulated: bool,
}

impl Default for HardwareConfig {
    fn default() -> Self {
        HardwareConfig { simulated: true }
    }
}

impl HardwareConfig {
    pub fn validate(&self) -> Vec<Invalid> {
        Vec::new()
    }
}
