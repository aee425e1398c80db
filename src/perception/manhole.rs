//! Manhole recognition as in Evans et al.: hard-quantise the frame's features to a visual
//! vocabulary, make a normalised bag-of-words histogram, and apply a linear soft-margin SVM
//! (w·x + b). A few global image statistics ride along with the histogram: a chamber is
//! brighter-walled, wider and less ring-like than a pipe, whatever the pipe is made of.

use super::features::{Features, SearchCentres};
use super::model::ManholeModel;
use opencv::core::Mat;
use opencv::prelude::*;

pub struct ManholeClassifier {
    model: ManholeModel,
    vocab: SearchCentres,
}

/// Number of global statistics appended to the histogram.
pub const GLOBALS: usize = 4;

/// The classifier's input vector for one frame.
pub fn frame_vector(
    f: &Features,
    grey: &Mat,
    vocab: &SearchCentres,
    max_features: usize,
) -> opencv::Result<Vec<f32>> {
    let words = vocab.k;
    let mut x = vec![0f32; words + GLOBALS];
    if f.dim > 0 && f.dim == vocab.dim {
        for i in 0..f.len() {
            let (w, _) = vocab.nearest(f, i);
            x[w] += 1.0;
        }
    }
    let n = f.len().max(1) as f32;
    for v in x.iter_mut().take(words) {
        *v /= n;
    }
    let mut mean = opencv::core::Scalar::default();
    let mut sd = opencv::core::Scalar::default();
    opencv::core::mean_std_dev(grey, &mut mean, &mut sd, &opencv::core::no_array())?;
    // Share of the image that is the dark far pipe.
    let data = grey.data_bytes()?;
    let dark = data.iter().filter(|&&v| v < 20).count() as f32 / data.len().max(1) as f32;
    x[words] = f.len() as f32 / max_features.max(1) as f32;
    x[words + 1] = (mean[0] / 255.0) as f32;
    x[words + 2] = (sd[0] / 128.0) as f32;
    x[words + 3] = dark;
    Ok(x)
}

impl ManholeClassifier {
    pub fn new(model: &ManholeModel) -> ManholeClassifier {
        let v = &model.vocabulary;
        ManholeClassifier {
            model: model.clone(),
            vocab: SearchCentres::new(v.k, v.dim, &v.data),
        }
    }

    pub fn score(&self, f: &Features, grey: &Mat) -> opencv::Result<f64> {
        let m = &self.model;
        let x = frame_vector(f, grey, &self.vocab, m.max_features)?;
        Ok(m.decide(&x))
    }
}
