//! A defect model's side file (`MODEL.classes.toml`): the network's input size and channel
//! order, and per class output its name, EN 13508-2 main code and NASSCO PACP code. Data,
//! not code, so a crew's own model brings its own table. Parsing only; no OpenCV here.

use serde::Deserialize;
use std::path::Path;

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DefectClass {
    pub name: String,
    /// EN 13508-2 main code, e.g. "BBA".
    pub en13508: String,
    /// NASSCO PACP code, e.g. "RMB".
    pub pacp: String,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Channels {
    Rgb,
    Bgr,
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InputSpec {
    pub width: u32,
    pub height: u32,
    pub channels: Channels,
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ClassTable {
    pub input: InputSpec,
    #[serde(rename = "class")]
    pub classes: Vec<DefectClass>,
}

#[derive(Debug, thiserror::Error)]
pub enum ClassTableError {
    #[error("{path}: cannot read: {source}")]
    Read {
        path: String,
        source: std::io::Error,
    },
    #[error("{path}: {message}")]
    Parse { path: String, message: String },
}

impl ClassTable {
    /// Parse a side file's text; `origin` names it in errors (a path, or "<built-in>").
    pub fn from_toml_str(text: &str, origin: &str) -> Result<ClassTable, ClassTableError> {
        let bad = |message: String| ClassTableError::Parse {
            path: origin.to_string(),
            message,
        };
        let t: ClassTable = toml::from_str(text).map_err(|e| {
            let at = e
                .span()
                .map(|s| {
                    let line = text[..s.start].matches('\n').count() + 1;
                    format!("line {line}: ")
                })
                .unwrap_or_default();
            bad(format!("{at}{}", e.message()))
        })?;
        if t.classes.is_empty() {
            return Err(bad("no [[class]] entries".into()));
        }
        if t.input.width < 32 || t.input.height < 32 {
            return Err(bad(format!(
                "input.width and input.height must be at least 32, found {}x{}",
                t.input.width, t.input.height
            )));
        }
        for (i, c) in t.classes.iter().enumerate() {
            for (field, v) in [
                ("name", &c.name),
                ("en13508", &c.en13508),
                ("pacp", &c.pacp),
            ] {
                if v.trim().is_empty() {
                    return Err(bad(format!("class {} ({:?}): {field} is empty", i, c.name)));
                }
            }
        }
        Ok(t)
    }

    pub fn load(path: &Path) -> Result<ClassTable, ClassTableError> {
        let text = std::fs::read_to_string(path).map_err(|source| ClassTableError::Read {
            path: path.display().to_string(),
            source,
        })?;
        ClassTable::from_toml_str(&text, &path.display().to_string())
    }

    /// The side file of a model file: `defects.onnx` → `defects.classes.toml`.
    pub fn side_file_of(model: &Path) -> std::path::PathBuf {
        model.with_extension("classes.toml")
    }

    pub fn len(&self) -> usize {
        self.classes.len()
    }

    pub fn is_empty(&self) -> bool {
        self.classes.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_shipped_table_parses_with_six_classes_and_both_codes() {
        let t = ClassTable::from_toml_str(super::super::SHIPPED_CLASSES, "shipped").unwrap();
        assert_eq!(t.len(), 6);
        assert_eq!(t.classes[0].name, "roots");
        assert_eq!(t.classes[0].en13508, "BBA");
        let codes = crate::survey::codes::CodeTable::en13508_2();
        for c in &t.classes {
            assert!(
                codes.lookup(&c.en13508).is_ok(),
                "{} not in EN 13508-2",
                c.en13508
            );
        }
        // The synthetic renderer's classes, in its order: the model's outputs follow them.
        let synth: Vec<&str> = crate::profile::DEFECT_CLASSES.iter().map(|c| c.0).collect();
        let model: Vec<&str> = t.classes.iter().map(|c| c.name.as_str()).collect();
        assert_eq!(synth, model);
    }

    #[test]
    fn a_bad_side_file_names_its_line_and_field() {
        let text = "[input]\nwidth = 320\nheight = 256\nchannels = \"rgb\"\n[[class]]\nname = \"roots\"\nen13508 = \"BBA\"\n";
        let e = ClassTable::from_toml_str(text, "m.classes.toml").unwrap_err();
        let msg = e.to_string();
        assert!(msg.starts_with("m.classes.toml: line"), "{msg}");
        assert!(msg.contains("pacp"), "{msg}");
        let text = "[input]\nwidth = 320\nheight = 256\nchannels = \"yuv\"\n[[class]]\nname = \"a\"\nen13508 = \"BBA\"\npacp = \"RMB\"\n";
        let msg = ClassTable::from_toml_str(text, "m")
            .unwrap_err()
            .to_string();
        assert!(msg.contains("line 4"), "{msg}");
    }

    #[test]
    fn the_side_file_sits_beside_the_model() {
        let p = ClassTable::side_file_of(Path::new("models/defects.onnx"));
        assert_eq!(p, Path::new("models/defects.classes.toml"));
    }
}
