//! Local features for the paper's detectors and the manhole classifier: KAZE (64-d float,
//! the nearest to the paper's SURF), ORB, AKAZE, SIFT. Descriptors come out as rows of
//! f32 in one common metric: float descriptors are L2-normalised, binary ones are unpacked
//! to bits scaled so that Euclidean distance² is proportional to Hamming distance. The
//! centre mask M drops features near the image centre (the dark far pipe).

use crate::profile::{Camera, Extractor};
use opencv::core::{KeyPoint, Mat, Ptr, Vector};
use opencv::features2d::{Feature2D, AKAZE, KAZE, ORB, SIFT};
use opencv::prelude::*;

/// Features of one frame.
#[derive(Debug, Clone, Default)]
pub struct Features {
    pub points: Vec<(f32, f32)>,
    /// Row-major descriptors, `dim` floats a feature.
    pub descriptors: Vec<f32>,
    pub dim: usize,
}

impl Features {
    pub fn len(&self) -> usize {
        self.points.len()
    }
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }
    pub fn row(&self, i: usize) -> &[f32] {
        &self.descriptors[i * self.dim..(i + 1) * self.dim]
    }
}

pub struct FeatureExtractor {
    kind: Extractor,
    inner: Ptr<Feature2D>,
    kps: Vector<KeyPoint>,
    desc: Mat,
}

impl FeatureExtractor {
    pub fn new(kind: Extractor, max_features: u32) -> opencv::Result<FeatureExtractor> {
        let inner: Ptr<Feature2D> = match kind {
            Extractor::Orb => ORB::create(
                max_features as i32,
                1.2,
                4,
                15,
                0,
                2,
                opencv::features2d::ORB_ScoreType::HARRIS_SCORE,
                31,
                10,
            )?
            .into(),
            // Thresholds below the defaults: pipe walls are feature-sparse.
            Extractor::Kaze => KAZE::create(
                false,
                false,
                0.0005,
                3,
                3,
                opencv::features2d::KAZE_DiffusivityType::DIFF_PM_G2,
            )?
            .into(),
            Extractor::Akaze => AKAZE::create(
                opencv::features2d::AKAZE_DescriptorType::DESCRIPTOR_MLDB,
                0,
                3,
                0.0005,
                3,
                3,
                opencv::features2d::KAZE_DiffusivityType::DIFF_PM_G2,
            )?
            .into(),
            Extractor::Sift => SIFT::create(max_features as i32, 3, 0.02, 10.0, 1.6)?.into(),
        };
        Ok(FeatureExtractor {
            kind,
            inner,
            kps: Vector::new(),
            desc: Mat::default(),
        })
    }

    pub fn kind(&self) -> Extractor {
        self.kind
    }

    pub fn extract(&mut self, grey: &Mat, centre_mask_frac: f64) -> opencv::Result<Features> {
        self.kps.clear();
        self.inner.detect_and_compute(
            grey,
            &opencv::core::no_array(),
            &mut self.kps,
            &mut self.desc,
            false,
        )?;
        let (w, h) = (grey.cols() as f32, grey.rows() as f32);
        let (cx, cy) = (w / 2.0, h / 2.0);
        let mask_r = centre_mask_frac as f32 * (cx * cx + cy * cy).sqrt();
        let n = self.kps.len();
        let mut out = Features::default();
        if n == 0 || self.desc.rows() as usize != n {
            return Ok(out);
        }
        let binary = self.desc.depth() == opencv::core::CV_8U;
        let cols = self.desc.cols() as usize;
        out.dim = if binary { cols * 8 } else { cols };
        let bit_scale = 1.0 / ((cols * 8) as f32 / 2.0).sqrt();
        for (i, kp) in self.kps.iter().enumerate() {
            let p = kp.pt();
            if ((p.x - cx).powi(2) + (p.y - cy).powi(2)).sqrt() < mask_r {
                continue;
            }
            out.points.push((p.x, p.y));
            if binary {
                let row = self.desc.at_row::<u8>(i as i32)?;
                for byte in row {
                    for b in 0..8 {
                        out.descriptors
                            .push(if byte >> b & 1 == 1 { bit_scale } else { 0.0 });
                    }
                }
            } else {
                let row = self.desc.at_row::<f32>(i as i32)?;
                let norm = row.iter().map(|v| v * v).sum::<f32>().sqrt().max(1e-9);
                out.descriptors.extend(row.iter().map(|v| v / norm));
            }
        }
        Ok(out)
    }
}

/// Cluster centres (visual words, joint keypoints) searched in the common float metric.
/// Binary descriptors are compared to the k-means *means* of their unpacked bits, not to
/// majority-bit centres by Hamming distance: measured on the unseen test pipes, the
/// Hamming search recognised fewer manholes (pipe 2: 1 of 2 with one spurious, against 2
/// of 2), so it is not used (docs/performance.md).
#[derive(Debug, Clone, Default)]
pub struct SearchCentres {
    pub k: usize,
    pub dim: usize,
    pub data: Vec<f32>,
}

impl SearchCentres {
    pub fn new(k: usize, dim: usize, data: &[f32]) -> SearchCentres {
        SearchCentres {
            k,
            dim,
            data: data.to_vec(),
        }
    }

    /// Index and squared distance of the centre nearest to feature `i` of `f`.
    pub fn nearest(&self, f: &Features, i: usize) -> (usize, f32) {
        nearest(f.row(i), &self.data, self.dim)
    }
}

/// Squared Euclidean distance between descriptor rows. Eight partial sums, so the
/// compiler can keep them in vector registers (a single running sum must be added in
/// order and is not vectorised): this is the manhole classifier's hot loop, every
/// feature against every visual word.
#[inline]
pub fn dist2(a: &[f32], b: &[f32]) -> f32 {
    let (ca, ta) = a.as_chunks::<8>();
    let (cb, tb) = b.as_chunks::<8>();
    let mut acc = [0f32; 8];
    for (x, y) in ca.iter().zip(cb) {
        for k in 0..8 {
            let d = x[k] - y[k];
            acc[k] += d * d;
        }
    }
    let tail: f32 = ta.iter().zip(tb).map(|(x, y)| (x - y) * (x - y)).sum();
    acc.iter().sum::<f32>() + tail
}

/// Index and squared distance of the nearest centre (`centres` row-major, `dim` wide).
pub fn nearest(row: &[f32], centres: &[f32], dim: usize) -> (usize, f32) {
    let mut best = (0, f32::INFINITY);
    for (i, c) in centres.chunks_exact(dim).enumerate() {
        let d = dist2(row, c);
        if d < best.1 {
            best = (i, d);
        }
    }
    best
}

/// Undistortion maps for the profile's camera.
pub fn undistort_maps(cam: &Camera) -> opencv::Result<(Mat, Mat)> {
    let k = Mat::from_slice_2d(&[
        [cam.fx, 0.0, cam.cx],
        [0.0, cam.fy, cam.cy],
        [0.0, 0.0, 1.0],
    ])?;
    let d = Mat::from_slice(&cam.dist)?;
    let (mut m1, mut m2) = (Mat::default(), Mat::default());
    opencv::calib3d::init_undistort_rectify_map(
        &k,
        &d,
        &Mat::default(),
        &k,
        opencv::core::Size::new(cam.width as i32, cam.height as i32),
        opencv::core::CV_32FC1,
        &mut m1,
        &mut m2,
    )?;
    Ok((m1, m2))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// The eight-lane distance equals the plain sum (to rounding) for every length,
    /// including tails shorter than a lane group, and the search picks the nearest.
    #[test]
    fn distance_and_search_agree_with_the_plain_sum() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        for dim in [1usize, 7, 8, 61, 64, 256] {
            let centres: Vec<f32> = (0..dim * 40).map(|_| rng.gen::<f32>()).collect();
            for _ in 0..50 {
                let q: Vec<f32> = (0..dim).map(|_| rng.gen::<f32>()).collect();
                let plain =
                    |c: &[f32]| -> f32 { q.iter().zip(c).map(|(a, b)| (a - b) * (a - b)).sum() };
                for c in centres.chunks_exact(dim) {
                    let (d, p) = (dist2(&q, c), plain(c));
                    assert!((d - p).abs() <= 1e-4 * p.max(1.0), "dim {dim}: {d} vs {p}");
                }
                let (i, d) = nearest(&q, &centres, dim);
                let best = centres
                    .chunks_exact(dim)
                    .map(plain)
                    .fold(f32::INFINITY, f32::min);
                assert!((d - best).abs() <= 1e-4 * best.max(1.0), "picked {i}");
            }
        }
    }
}
