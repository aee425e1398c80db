//! Where a ring's centre may be, from the image's edges rather than its darkness: every
//! strong gradient votes along its own direction (both ways, a groove and a socket edge
//! point opposite ways) at the distances a ring of the searched radii would be, as the
//! first stage of a gradient Hough transform. A joint's edge and the wall's fall-off
//! towards the far pipe both point at the ring's centre; a dark, wet invert or debris pulls
//! a darkness centroid down, but its edges vote for no common centre.

use opencv::core::{Mat, Size, CV_16S};
use opencv::prelude::*;

/// Votes are cast on an image this many times smaller than the working image.
const DOWN: f64 = 2.0;
/// Share of pixels, the strongest gradients, that vote.
const VOTING_SHARE: f64 = 0.15;

/// Reusable buffers for [`CentreVoter::propose`].
#[derive(Default)]
pub struct CentreVoter {
    small: Mat,
    gx: Mat,
    gy: Mat,
    acc: Vec<f32>,
    smooth: Vec<f32>,
    mags: Vec<u32>,
}

/// A proposed centre in working-image pixels, with its share of the votes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Proposal {
    pub x: f64,
    pub y: f64,
    pub votes: f32,
}

impl CentreVoter {
    /// Up to `max` centres, strongest first, for rings of radius `r_min..r_max` working pixels.
    pub fn propose(
        &mut self,
        grey: &Mat,
        r_min: f64,
        r_max: f64,
        max: usize,
    ) -> opencv::Result<Vec<Proposal>> {
        let (w0, h0) = (grey.cols(), grey.rows());
        let (w, h) = (
            ((w0 as f64 / DOWN).round() as i32).max(8),
            ((h0 as f64 / DOWN).round() as i32).max(8),
        );
        opencv::imgproc::resize(
            grey,
            &mut self.small,
            Size::new(w, h),
            0.0,
            0.0,
            opencv::imgproc::INTER_AREA,
        )?;
        let border = opencv::core::BORDER_REPLICATE;
        opencv::imgproc::sobel(&self.small, &mut self.gx, CV_16S, 1, 0, 3, 1.0, 0.0, border)?;
        opencv::imgproc::sobel(&self.small, &mut self.gy, CV_16S, 0, 1, 3, 1.0, 0.0, border)?;
        let gx = self.gx.data_typed::<i16>()?;
        let gy = self.gy.data_typed::<i16>()?;
        let (wu, hu) = (w as usize, h as usize);
        // The voting threshold: the magnitude the strongest VOTING_SHARE of pixels exceed.
        self.mags.clear();
        self.mags.extend(
            gx.iter()
                .zip(gy)
                .map(|(a, b)| (*a as i32 * *a as i32 + *b as i32 * *b as i32) as u32),
        );
        let cut_at = ((1.0 - VOTING_SHARE) * self.mags.len() as f64) as usize;
        let mut sorted = self.mags.clone();
        let cut = *sorted
            .select_nth_unstable(cut_at.min(self.mags.len().saturating_sub(1)))
            .1;
        // A flat image (a lens cap, a black frame) has no edges to vote with.
        let cut = cut.max(16 * 16);
        self.acc.clear();
        self.acc.resize(wu * hu, 0.0);
        let (t0, t1) = ((r_min / DOWN).max(1.0), (r_max / DOWN).max(2.0));
        for y in 1..hu - 1 {
            for x in 1..wu - 1 {
                let i = y * wu + x;
                if self.mags[i] < cut {
                    continue;
                }
                let m = (self.mags[i] as f64).sqrt();
                let (ux, uy) = (gx[i] as f64 / m, gy[i] as f64 / m);
                for sign in [-1.0, 1.0] {
                    let mut t = t0;
                    while t <= t1 {
                        let vx = (x as f64 + sign * t * ux).round();
                        let vy = (y as f64 + sign * t * uy).round();
                        if vx < 0.0 || vy < 0.0 || vx >= w as f64 || vy >= h as f64 {
                            break;
                        }
                        self.acc[vy as usize * wu + vx as usize] += 1.0;
                        t += 1.0;
                    }
                }
            }
        }
        box_blur(&self.acc, &mut self.smooth, wu, hu, 2);
        Ok(local_maxima(&self.smooth, wu, hu, max, 6)
            .into_iter()
            .map(|(x, y, v)| Proposal {
                x: (x as f64 + 0.5) * w0 as f64 / w as f64,
                y: (y as f64 + 0.5) * h0 as f64 / h as f64,
                votes: v,
            })
            .collect())
    }
}

/// Mean over a (2k+1)² window, clipped at the borders.
fn box_blur(src: &[f32], dst: &mut Vec<f32>, w: usize, h: usize, k: usize) {
    let mut rows = vec![0f32; w * h];
    for y in 0..h {
        for x in 0..w {
            let (a, b) = (x.saturating_sub(k), (x + k).min(w - 1));
            rows[y * w + x] = src[y * w + a..=y * w + b].iter().sum::<f32>() / (b - a + 1) as f32;
        }
    }
    dst.clear();
    dst.resize(w * h, 0.0);
    for y in 0..h {
        let (a, b) = (y.saturating_sub(k), (y + k).min(h - 1));
        for x in 0..w {
            let s: f32 = (a..=b).map(|yy| rows[yy * w + x]).sum();
            dst[y * w + x] = s / (b - a + 1) as f32;
        }
    }
}

/// The `max` highest cells that are the highest within `sep` cells of themselves.
fn local_maxima(v: &[f32], w: usize, h: usize, max: usize, sep: usize) -> Vec<(usize, usize, f32)> {
    let mut order: Vec<usize> = (0..v.len()).filter(|&i| v[i] > 0.0).collect();
    order.sort_unstable_by(|a, b| v[*b].total_cmp(&v[*a]));
    let mut out: Vec<(usize, usize, f32)> = Vec::with_capacity(max);
    for i in order {
        let (x, y) = (i % w, i / w);
        if x >= w || y >= h {
            continue;
        }
        let clear = out
            .iter()
            .all(|&(ox, oy, _)| ox.abs_diff(x).max(oy.abs_diff(y)) > sep);
        if clear {
            out.push((x, y, v[i]));
            if out.len() == max {
                break;
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use opencv::core::{Point, Scalar, CV_8UC1};

    /// A wall of mid grey with a dark ring about (cx, cy) and a black blob low in the image
    /// (a wet invert) that would pull a darkness centroid down.
    fn ring_over_dark_invert(cx: i32, cy: i32, r: i32) -> Mat {
        let mut m = Mat::new_rows_cols_with_default(240, 320, CV_8UC1, Scalar::all(140.0)).unwrap();
        opencv::imgproc::circle(
            &mut m,
            Point::new(cx, cy),
            r,
            Scalar::all(40.0),
            3,
            opencv::imgproc::LINE_8,
            0,
        )
        .unwrap();
        opencv::imgproc::ellipse(
            &mut m,
            Point::new(160, 225),
            Size::new(120, 40),
            0.0,
            0.0,
            360.0,
            Scalar::all(5.0),
            -1,
            opencv::imgproc::LINE_8,
            0,
        )
        .unwrap();
        m
    }

    #[test]
    fn the_strongest_proposal_is_the_rings_centre_not_the_dark_invert() {
        let img = ring_over_dark_invert(170, 100, 70);
        let props = CentreVoter::default()
            .propose(&img, 30.0, 110.0, 3)
            .unwrap();
        let best = props[0];
        assert!(
            (best.x - 170.0).abs() < 4.0 && (best.y - 100.0).abs() < 4.0,
            "{props:?}"
        );
    }

    #[test]
    fn a_flat_frame_proposes_nothing() {
        let img = Mat::new_rows_cols_with_default(240, 320, CV_8UC1, Scalar::all(90.0)).unwrap();
        assert!(CentreVoter::default()
            .propose(&img, 30.0, 110.0, 3)
            .unwrap()
            .is_empty());
    }
}
