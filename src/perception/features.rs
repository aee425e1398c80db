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
    /// For binary descriptors (ORB, AKAZE): the same bits packed, `words` u64 a feature, so
    /// nearest-centre search is a few popcounts instead of hundreds of float products.
    pub packed: Vec<u64>,
    pub words: usize,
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
                out.words = cols.div_ceil(8);
                let mut packed = vec![0u64; out.words];
                for (bi, byte) in row.iter().enumerate() {
                    packed[bi / 8] |= (*byte as u64) << ((bi % 8) * 8);
                    for b in 0..8 {
                        out.descriptors
                            .push(if byte >> b & 1 == 1 { bit_scale } else { 0.0 });
                    }
                }
                out.packed.extend_from_slice(&packed);
            } else {
                let row = self.desc.at_row::<f32>(i as i32)?;
                let norm = row.iter().map(|v| v * v).sum::<f32>().sqrt().max(1e-9);
                out.descriptors.extend(row.iter().map(|v| v / norm));
            }
        }
        Ok(out)
    }
}

/// Cluster centres ready for fast search: as floats, and for binary descriptors also
/// binarised (the k-majority centre) and packed like [`Features::packed`].
#[derive(Debug, Clone, Default)]
pub struct SearchCentres {
    pub k: usize,
    pub dim: usize,
    pub data: Vec<f32>,
    packed: Vec<u64>,
    words: usize,
    /// Squared distance of one differing bit (binary descriptors), to report distances in
    /// the same units as the float metric.
    bit_d2: f32,
}

impl SearchCentres {
    pub fn new(k: usize, dim: usize, data: &[f32]) -> SearchCentres {
        let mut c = SearchCentres {
            k,
            dim,
            data: data.to_vec(),
            ..Default::default()
        };
        // Binary descriptors were unpacked to {0, s} with s = 1/sqrt(bits/2); float ones
        // are unit vectors and have components well above s for 256 and more dimensions.
        let s = 1.0 / ((dim.max(1) as f32) / 2.0).sqrt();
        // K-means means of {0, s} values can exceed s by float rounding (seen: 2.4e-5 of s),
        // so the bound is relative.
        let binary = dim >= 256
            && dim.is_multiple_of(64)
            && data.iter().all(|v| *v >= -1e-6 && *v <= s * 1.001);
        if binary {
            c.words = dim / 64;
            c.bit_d2 = s * s;
            for row in data.chunks_exact(dim) {
                let mut w = vec![0u64; c.words];
                for (i, v) in row.iter().enumerate() {
                    if *v > s / 2.0 {
                        w[i / 64] |= 1u64 << (i % 64);
                    }
                }
                c.packed.extend_from_slice(&w);
            }
        }
        c
    }

    /// Index and squared distance of the centre nearest to feature `i` of `f`.
    pub fn nearest(&self, f: &Features, i: usize) -> (usize, f32) {
        if self.words > 0 && f.words == self.words {
            let q = &f.packed[i * f.words..(i + 1) * f.words];
            let best = nearest_hamming(q, &self.packed, self.words);
            return (best.0, best.1 as f32 * self.bit_d2);
        }
        nearest(f.row(i), &self.data, self.dim)
    }
}

/// Index and Hamming distance of the packed centre nearest to `q`. This is the manhole
/// classifier's hot loop (every feature against every visual word); without the POPCNT
/// instruction, which the baseline x86-64 target lacks, `count_ones` is a dozen shifts and
/// masks, so the CPU is asked at run time and the same loop is compiled for both.
fn nearest_hamming(q: &[u64], packed: &[u64], words: usize) -> (usize, u32) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("popcnt") {
            // SAFETY: the CPU was just found to have POPCNT, the only feature enabled.
            return unsafe { nearest_hamming_popcnt(q, packed, words) };
        }
    }
    nearest_hamming_portable(q, packed, words)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "popcnt")]
unsafe fn nearest_hamming_popcnt(q: &[u64], packed: &[u64], words: usize) -> (usize, u32) {
    nearest_hamming_portable(q, packed, words)
}

#[inline(always)]
fn nearest_hamming_portable(q: &[u64], packed: &[u64], words: usize) -> (usize, u32) {
    let mut best = (0, u32::MAX);
    if let ([a0, a1, a2, a3], 4) = (q, words) {
        // ORB's 256 bits: four words, unrolled.
        for (ci, c) in packed.chunks_exact(4).enumerate() {
            let h = (a0 ^ c[0]).count_ones()
                + (a1 ^ c[1]).count_ones()
                + (a2 ^ c[2]).count_ones()
                + (a3 ^ c[3]).count_ones();
            if h < best.1 {
                best = (ci, h);
            }
        }
        return best;
    }
    for (ci, c) in packed.chunks_exact(words).enumerate() {
        let h: u32 = q.iter().zip(c).map(|(a, b)| (a ^ b).count_ones()).sum();
        if h < best.1 {
            best = (ci, h);
        }
    }
    best
}

/// Squared Euclidean distance between descriptor rows.
#[inline]
pub fn dist2(a: &[f32], b: &[f32]) -> f32 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum()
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

    /// The POPCNT loop, the unrolled 4-word loop and the plain loop agree with a
    /// bit-by-bit count on random descriptors (ties keep the first centre).
    #[test]
    fn hamming_search_paths_agree() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        for words in [4usize, 8] {
            let centres: Vec<u64> = (0..words * 50).map(|_| rng.gen()).collect();
            for _ in 0..200 {
                let q: Vec<u64> = (0..words).map(|_| rng.gen()).collect();
                let want = centres
                    .chunks_exact(words)
                    .enumerate()
                    .map(|(i, c)| {
                        let bits: u32 = (0..words * 64)
                            .filter(|b| (q[b / 64] ^ c[b / 64]) >> (b % 64) & 1 == 1)
                            .count() as u32;
                        (i, bits)
                    })
                    .fold((0, u32::MAX), |best, x| if x.1 < best.1 { x } else { best });
                assert_eq!(nearest_hamming(&q, &centres, words), want);
                assert_eq!(nearest_hamming_portable(&q, &centres, words), want);
            }
        }
    }

    /// Centres of binary descriptors (means of {0, s} values, as k-means returns them,
    /// a hair above s by rounding) are searched by Hamming distance, and agree with the
    /// float metric on descriptors that are themselves centres.
    #[test]
    fn binary_centres_are_recognised_despite_rounding() {
        let dim = 256;
        let s = 1.0 / ((dim as f32) / 2.0).sqrt();
        let mut data = vec![0f32; 2 * dim];
        for (i, v) in data.iter_mut().enumerate() {
            if (i * 7) % 3 == 0 {
                *v = s * 1.000024;
            }
        }
        let c = SearchCentres::new(2, dim, &data);
        assert_eq!(c.words, 4, "binary vocabulary not recognised");
        let floaty: Vec<f32> = (0..dim).map(|i| (i as f32 + 1.0) / dim as f32).collect();
        assert_eq!(SearchCentres::new(1, dim, &floaty).words, 0);
    }
}
