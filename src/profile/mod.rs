//! Pipe profiles: the TOML file that describes one pipe run (manholes, segments, camera,
//! detection thresholds, hardware). Owns parsing, defaults and validation, and turns every
//! problem into an error that names the file, line, column and key. It never opens a camera
//! or a bus; everything downstream takes a validated [`Profile`].

pub mod arm;
mod error;
pub mod hardware;
pub mod keys;
mod schema;

pub use error::ProfileError;
pub use schema::*;

use std::path::Path;

/// The synthetic demo pipe, compiled into the binary so `pipescout demo` needs no files.
pub const DEMO_PROFILE_TOML: &str = include_str!("../../profiles/demo.toml");

impl Profile {
    /// Read and validate a profile file.
    pub fn load(path: &Path) -> Result<Profile, ProfileError> {
        let bytes = std::fs::read(path).map_err(|source| ProfileError::Io {
            file: path.display().to_string(),
            source,
        })?;
        let text = String::from_utf8(bytes).map_err(|e| {
            let byte = e.utf8_error().valid_up_to();
            // The bytes before `valid_up_to` are valid UTF-8 by definition.
            let good = std::str::from_utf8(&e.as_bytes()[..byte]).unwrap_or_default();
            let (line, col) = error::line_col(good, byte);
            ProfileError::NotUtf8 {
                file: path.display().to_string(),
                line,
                col,
                byte,
            }
        })?;
        Profile::from_toml_str(&text, &path.display().to_string())
    }

    /// Parse and validate profile text; `origin` names it in errors (a path or `<embedded demo>`).
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Profile, ProfileError> {
        let profile: Profile =
            toml::from_str(text).map_err(|e| error::from_toml_error(e, text, origin))?;
        profile
            .validate()
            .map_err(|v| error::locate(v, text, origin))?;
        Ok(profile)
    }

    /// The embedded demo profile (a synthetic pipe with simulated hardware).
    pub fn demo() -> Profile {
        // The demo profile is compiled in and covered by `embedded_demo_profile_is_valid`.
        Profile::from_toml_str(DEMO_PROFILE_TOML, "<embedded demo profile>")
            .expect("embedded demo profile is valid (tested)")
    }

    /// Serialise back to TOML (used by `tune` and by the round-trip fuzz target).
    pub fn to_toml_string(&self) -> String {
        // Serialising plain data structs with string keys cannot fail.
        toml::to_string_pretty(self).expect("profile serialises")
    }

    /// Chainage at which a survey starts: the first manhole unless the profile says otherwise.
    pub fn start_chainage_m(&self) -> f64 {
        self.pipe
            .start_chainage_m
            .unwrap_or_else(|| self.manholes.first().map(|m| m.chainage_m).unwrap_or(0.0))
    }

    /// The segment (pair of consecutive manholes) that contains `chainage_m`, clamped to the ends.
    pub fn segment_at(&self, chainage_m: f64) -> Option<SegmentView<'_>> {
        if self.manholes.len() < 2 {
            return None;
        }
        let idx = self
            .manholes
            .windows(2)
            .position(|w| chainage_m < w[1].chainage_m)
            .unwrap_or(self.manholes.len() - 2);
        let up = &self.manholes[idx];
        let down = &self.manholes[idx + 1];
        let seg = self
            .segments
            .iter()
            .find(|s| s.from == up.id && s.to == down.id);
        Some(SegmentView {
            index: idx,
            upstream: up,
            downstream: down,
            joint_spacing_m: seg
                .and_then(|s| s.joint_spacing_m)
                .or(self.pipe.joint_spacing_m),
            diameter_mm: seg
                .and_then(|s| s.diameter_mm)
                .unwrap_or(self.pipe.diameter_mm),
            material: seg
                .and_then(|s| s.material.clone())
                .or_else(|| self.pipe.material.clone()),
        })
    }

    /// Joint spacing in force at a chainage (segment override, else the pipe's), if known.
    pub fn joint_spacing_at(&self, chainage_m: f64) -> Option<f64> {
        self.segment_at(chainage_m)
            .and_then(|s| s.joint_spacing_m)
            .or(self.pipe.joint_spacing_m)
    }
}

/// A resolved view of one segment between consecutive manholes.
#[derive(Debug, Clone)]
pub struct SegmentView<'a> {
    pub index: usize,
    pub upstream: &'a Manhole,
    pub downstream: &'a Manhole,
    pub joint_spacing_m: Option<f64>,
    pub diameter_mm: f64,
    pub material: Option<String>,
}

impl SegmentView<'_> {
    pub fn length_m(&self) -> f64 {
        self.downstream.chainage_m - self.upstream.chainage_m
    }
}

#[cfg(test)]
mod tests;
