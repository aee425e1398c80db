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
        let mut profile: Profile =
            toml::from_str(text).map_err(|e| error::from_toml_error(e, text, origin))?;
        // Parsing succeeded, so the text is valid TOML; only the keys' presence is asked.
        let doc: toml::Value = toml::from_str(text).unwrap_or(toml::Value::Boolean(false));
        let cam = doc.get("camera");
        profile.camera.size_given =
            cam.is_some_and(|c| c.get("width").is_some() || c.get("height").is_some());
        profile
            .validate()
            .map_err(|v| error::locate(v, text, origin))?;
        Ok(profile)
    }

    /// This profile for frames of `size` (width, height): when it gave no camera size, its
    /// intrinsics are the frames' own and the size becomes theirs. None when nothing changes.
    pub fn adopting_frame_size(&self, size: (u32, u32)) -> Option<Profile> {
        let cam = &self.camera;
        if cam.size_given || (cam.width, cam.height) == size {
            return None;
        }
        let mut p = self.clone();
        (p.camera.width, p.camera.height) = size;
        p.camera.size_given = true;
        Some(p)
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
        let mut doc = toml::Value::try_from(self).expect("profile serialises");
        if !self.camera.size_given {
            // A size the profile did not give stays ungiven (the frames' own).
            if let Some(cam) = doc.get_mut("camera").and_then(|c| c.as_table_mut()) {
                cam.remove("width");
                cam.remove("height");
            }
        }
        toml::to_string_pretty(&doc).expect("profile serialises")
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
