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
    /// Votes per cell (counted as integers: exact, and cheaper than the float sums).
    votes: Vec<u32>,
    acc: Vec<f32>,
    smooth: Vec<f32>,
    mags: Vec<u32>,
    sorted: Vec<u32>,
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
        self.sorted.clear();
        self.sorted.extend_from_slice(&self.mags);
        let cut = *self
            .sorted
            .select_nth_unstable(cut_at.min(self.mags.len().saturating_sub(1)))
            .1;
        // A flat image (a lens cap, a black frame) has no edges to vote with.
        let cut = cut.max(16 * 16);
        self.votes.clear();
        self.votes.resize(wu * hu, 0);
        let (t0, t1) = ((r_min / DOWN).max(1.0), (r_max / DOWN).max(2.0));
        // Steps t0, t0 + 1, ... while t ≤ t1.
        let steps = if t1 >= t0 {
            (t1 - t0).floor() as usize + 1
        } else {
            0
        };
        for y in 1..hu - 1 {
            for x in 1..wu - 1 {
                let i = y * wu + x;
                if self.mags[i] < cut {
                    continue;
                }
                let m = (self.mags[i] as f64).sqrt();
                let (ux, uy) = (gx[i] as f64 / m, gy[i] as f64 / m);
                for sign in [-1.0, 1.0] {
                    cast_votes(
                        &mut self.votes,
                        (t0, steps),
                        (x, y),
                        (sign * ux, sign * uy),
                        (wu, hu),
                    );
                }
            }
        }
        self.acc.clear();
        self.acc.extend(self.votes.iter().map(|v| *v as f32));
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

/// Fixed-point scale of the vote rays: 32 fractional bits.
const FIX: f64 = (1u64 << FRAC_BITS) as f64;
const FRAC_BITS: u32 = 32;

/// One voter's ray from cell `(x, y)` along `(dx, dy)`: a vote in the nearest cell at
/// each of `steps` unit steps from `t0`, until the ray leaves the image. Stepped in 32.32
/// fixed point (a float multiply and `round` per step were a third of a survey's time);
/// the drift over a ray is under 10⁻⁸ of a cell, so a vote moves only when a ray passes
/// within that of a cell boundary.
fn cast_votes(
    votes: &mut [u32],
    (t0, steps): (f64, usize),
    (x, y): (usize, usize),
    (dx, dy): (f64, f64),
    (w, h): (usize, usize),
) {
    // Offset by half a cell so that the floor (an arithmetic shift) is the nearest cell.
    let start = |p: usize, d: f64| ((p as f64 + t0 * d + 0.5) * FIX).floor() as i64;
    let (mut fx, mut fy) = (start(x, dx), start(y, dy));
    let (sx, sy) = ((dx * FIX).round() as i64, (dy * FIX).round() as i64);
    let (w, h) = (w as i64, h as i64);
    for _ in 0..steps {
        let (vx, vy) = (fx >> FRAC_BITS, fy >> FRAC_BITS);
        if vx < 0 || vy < 0 || vx >= w || vy >= h {
            break;
        }
        votes[(vy * w + vx) as usize] += 1;
        fx += sx;
        fy += sy;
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

/// A cell (x, y) of the vote image and its smoothed votes.
type Peak = (usize, usize, f32);

/// The `max` highest cells that are the highest within `sep` cells of themselves (ties
/// broken by position, so the choice never depends on the sort).
fn local_maxima(v: &[f32], w: usize, h: usize, max: usize, sep: usize) -> Vec<Peak> {
    let mut order: Vec<usize> = (0..v.len()).filter(|&i| v[i] > 0.0).collect();
    let higher = |a: &usize, b: &usize| v[*b].total_cmp(&v[*a]).then(a.cmp(b));
    // Picks come from the top of the order: sort only the strongest cells, and all of them
    // only when those did not hold `max` separate peaks (a sort of every cell was a twentieth
    // of a survey's time).
    let head = (max * 64).max(256);
    if order.len() > head {
        order.select_nth_unstable_by(head, higher);
        order[..head].sort_unstable_by(higher);
        if let Ok(found) = greedy_peaks(&order[..head], v, w, h, max, sep) {
            return found;
        }
    }
    order.sort_unstable_by(higher);
    greedy_peaks(&order, v, w, h, max, sep).unwrap_or_else(|partial| partial)
}

/// Walk `order` (highest first) keeping cells more than `sep` from every kept one:
/// `Ok` with `max` of them, `Err` with fewer when `order` ran out first.
fn greedy_peaks(
    order: &[usize],
    v: &[f32],
    w: usize,
    h: usize,
    max: usize,
    sep: usize,
) -> Result<Vec<Peak>, Vec<Peak>> {
    let mut out: Vec<Peak> = Vec::with_capacity(max);
    for &i in order {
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
                return Ok(out);
            }
        }
    }
    Err(out)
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
