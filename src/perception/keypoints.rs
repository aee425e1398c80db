//! Algorithm 1 of Evans et al. as published: keep features within β of a K-means joint
//! keypoint, and if at least γ remain, fit a circle by mean centre and mean radius and
//! accept it when the centre is within δ1 of the image centre and the radius within δ2.

use super::features::{Features, SearchCentres};
use super::model::Centres;
use super::ring::Circle;
use crate::profile::{Extractor, KeypointParams};

pub struct KeypointJointDetector {
    params: KeypointParams,
    centres: SearchCentres,
    _extractor: Extractor,
}

pub struct KeypointResult {
    pub joint: bool,
    pub circle: Option<Circle>,
    pub kept: usize,
}

impl KeypointJointDetector {
    pub fn new(
        params: &KeypointParams,
        centres: &Centres,
        extractor: Extractor,
    ) -> KeypointJointDetector {
        KeypointJointDetector {
            params: params.clone(),
            centres: SearchCentres::new(centres.k, centres.dim, &centres.data),
            _extractor: extractor,
        }
    }

    pub fn detect(&self, f: &Features, width: f64, height: f64) -> KeypointResult {
        let beta2 = (self.params.beta * self.params.beta) as f32;
        let kept: Vec<(f32, f32)> = (0..f.len())
            .filter(|&i| self.centres.dim == f.dim && self.centres.nearest(f, i).1 <= beta2)
            .map(|i| f.points[i])
            .collect();
        let mut res = KeypointResult {
            joint: false,
            circle: None,
            kept: kept.len(),
        };
        if kept.len() < self.params.gamma as usize || kept.is_empty() {
            return res;
        }
        let n = kept.len() as f64;
        let (mx, my) = kept
            .iter()
            .fold((0.0, 0.0), |(a, b), (x, y)| (a + *x as f64, b + *y as f64));
        let (mx, my) = (mx / n, my / n);
        let r = kept
            .iter()
            .map(|(x, y)| ((*x as f64 - mx).powi(2) + (*y as f64 - my).powi(2)).sqrt())
            .sum::<f64>()
            / n;
        let scale = width / 320.0;
        let centre_off = ((mx - width / 2.0).powi(2) + (my - height / 2.0).powi(2)).sqrt();
        res.circle = Some(Circle { cx: mx, cy: my, r });
        res.joint = centre_off <= self.params.delta1_px * scale
            && r >= self.params.delta2_px[0] * scale
            && r <= self.params.delta2_px[1] * scale;
        res
    }
}
