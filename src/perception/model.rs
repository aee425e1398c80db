//! The trained model file (JSON): the extractor and parameters it was trained with, the
//! K-means joint keypoints, and the manhole vocabulary and linear SVM with their
//! cross-validation figures. A survey configured for another extractor refuses it.

use super::PerceptionError;
use crate::profile::{Extractor, Profile};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// K cluster centres of `dim` floats, row-major.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct Centres {
    pub k: usize,
    pub dim: usize,
    pub data: Vec<f32>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct ClassifierMetrics {
    pub folds: usize,
    pub samples: usize,
    pub accuracy: f64,
    pub precision: f64,
    pub recall: f64,
    pub f1: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ManholeModel {
    pub vocabulary: Centres,
    pub max_features: usize,
    /// Feature standardisation (mean, 1/std) applied before w·x + b.
    pub mean: Vec<f64>,
    pub inv_std: Vec<f64>,
    pub w: Vec<f64>,
    pub b: f64,
    pub cross_validation: ClassifierMetrics,
}

impl ManholeModel {
    pub fn decide(&self, x: &[f32]) -> f64 {
        x.iter()
            .zip(&self.mean)
            .zip(&self.inv_std)
            .zip(&self.w)
            .map(|(((v, m), s), w)| (*v as f64 - m) * s * w)
            .sum::<f64>()
            + self.b
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Model {
    pub format: String,
    pub tool_version: String,
    pub extractor: Extractor,
    pub max_features: u32,
    pub centre_mask_frac: f64,
    pub joint_keypoints: Centres,
    pub manhole: Option<ManholeModel>,
    pub trained_on: Vec<String>,
    pub joint_frames: usize,
    #[serde(default)]
    pub notes: Vec<String>,
    /// Where labelled joint rings appear (from `boxes/` labels), when the runs had them.
    #[serde(default)]
    pub ring_prior: Option<super::ring_prior::RingPrior>,
}

pub const MODEL_FORMAT: &str = "pipescout-model-1";

#[derive(Debug, thiserror::Error)]
pub enum ModelFileError {
    #[error("{file}: cannot read model: {source}")]
    Io {
        file: String,
        #[source]
        source: std::io::Error,
    },
    #[error("{file}: not a pipescout model: {message}")]
    Format { file: String, message: String },
}

impl Model {
    pub fn load(path: &Path) -> Result<Model, ModelFileError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| ModelFileError::Io {
            file: file.clone(),
            source,
        })?;
        let m: Model = serde_json::from_str(&text).map_err(|e| ModelFileError::Format {
            file: file.clone(),
            message: e.to_string(),
        })?;
        if m.format != MODEL_FORMAT {
            return Err(ModelFileError::Format {
                file,
                message: format!(
                    "format {:?}, this pipescout reads {MODEL_FORMAT:?}",
                    m.format
                ),
            });
        }
        let bad = |what: &str| ModelFileError::Format {
            file: path.display().to_string(),
            message: what.to_string(),
        };
        if m.joint_keypoints.data.len() != m.joint_keypoints.k * m.joint_keypoints.dim {
            return Err(bad("joint_keypoints size does not match k × dim"));
        }
        if let Some(mh) = &m.manhole {
            let n = mh.vocabulary.k + super::manhole::GLOBALS;
            if mh.vocabulary.data.len() != mh.vocabulary.k * mh.vocabulary.dim
                || mh.w.len() != n
                || mh.mean.len() != n
                || mh.inv_std.len() != n
            {
                return Err(bad("manhole classifier sizes do not match its vocabulary"));
            }
        }
        Ok(m)
    }

    pub fn save(&self, path: &Path) -> std::io::Result<()> {
        let text = serde_json::to_string(self).map_err(std::io::Error::other)?;
        std::fs::write(path, text)
    }

    /// Refuse a model trained with another extractor than the survey is configured for.
    pub fn check_compatible(&self, profile: &Profile) -> Result<(), PerceptionError> {
        let want = profile.detection.features.extractor;
        if want != self.extractor {
            return Err(PerceptionError::Model {
                model: format!("trained on {}", self.trained_on.join(", ")),
                message: format!(
                    "was trained with {} features but the profile's detection.features.extractor is {}; retrain with this profile or set extractor = \"{}\"",
                    self.extractor.name(),
                    want.name(),
                    self.extractor.name()
                ),
            });
        }
        Ok(())
    }
}
