//! Where a ring's centre may be, from the image's edges rather than its darkness: every
//! strong gradient votes along its own direction (both ways, a groove and a socket edge
//! point opposite ways) at the distances a ring of the searched radii would be, as the
//! first stage of a gradient Hough transform. A joint's edge and the wall's fall-off
//! towards the far pipe both point at the ring's centre; a dark, wet invert or debris pulls
//! a darkness centroid down, but its edges vote for no common centre.

use super::steps_inside;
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
    smooth: Vec<f32>,
    mags: Vec<u32>,
    hist: Vec<u32>,
    keys: Vec<u64>,
    rows: Vec<f32>,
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
        let cut = kth_smallest(
            &self.mags,
            cut_at.min(self.mags.len().saturating_sub(1)),
            &mut self.hist,
        );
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
        box_blur(&self.votes, &mut self.rows, &mut self.smooth, wu, hu, 2);
        Ok(local_maxima(&self.smooth, &mut self.keys, wu, hu, max, 6)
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
/// within that of a cell boundary. How many steps stay inside is worked out before the
/// loop ([`super::steps_inside`]), so the loop itself tests nothing.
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
    // A position is in a cell when 0 ≤ it < the image's size (the floor is the cell).
    let n = steps
        .min(steps_inside(fx, sx, -1, w << FRAC_BITS))
        .min(steps_inside(fy, sy, -1, h << FRAC_BITS));
    for _ in 0..n {
        let (vx, vy) = (fx >> FRAC_BITS, fy >> FRAC_BITS);
        votes[(vy * w + vx) as usize] += 1;
        fx += sx;
        fy += sy;
    }
}

/// The `k`-th smallest of `v` (0-based), by two passes of a radix histogram over the
/// values' bits: the same value as a selection, for squared Sobel magnitudes (< 2²²).
/// Values from 2²² up fall back to a selection.
fn kth_smallest(v: &[u32], k: usize, hist: &mut Vec<u32>) -> u32 {
    const LOW: u32 = 11;
    const BINS: usize = 1 << LOW;
    if v.is_empty() {
        return 0;
    }
    if v.iter().any(|&m| m >> (2 * LOW) != 0) {
        let mut copy = v.to_vec();
        return *copy.select_nth_unstable(k).1;
    }
    // Which high bin holds the k-th value, then which low value within it.
    let pick = |hist: &[u32], mut k: usize| -> (usize, usize) {
        for (b, &c) in hist.iter().enumerate() {
            if k < c as usize {
                return (b, k);
            }
            k -= c as usize;
        }
        (hist.len() - 1, 0)
    };
    hist.clear();
    hist.resize(BINS, 0);
    for &m in v {
        hist[(m >> LOW) as usize] += 1;
    }
    let (high, k_in) = pick(hist, k);
    hist.iter_mut().for_each(|c| *c = 0);
    for &m in v.iter().filter(|&&m| (m >> LOW) as usize == high) {
        hist[(m & (BINS as u32 - 1)) as usize] += 1;
    }
    let (low, _) = pick(hist, k_in);
    ((high as u32) << LOW) | low as u32
}

/// Mean over a (2k+1)² window, clipped at the borders, of whole vote counts. A row's sums
/// are integers, so a running sum gives them exactly (a slice sum per cell and a float copy
/// of the votes took a twelfth of the ring detector's time); the column sums add the same
/// terms in the same order (top row first) as a sum per cell would, row by row so that it
/// vectorises.
fn box_blur(votes: &[u32], rows: &mut Vec<f32>, dst: &mut Vec<f32>, w: usize, h: usize, k: usize) {
    rows.clear();
    rows.resize(w * h, 0.0);
    for (src, out) in votes.chunks_exact(w).zip(rows.chunks_exact_mut(w)) {
        // The window of x = 0, then slid one cell at a time.
        let mut sum: u32 = src[..(k + 1).min(w)].iter().sum();
        for (x, o) in out.iter_mut().enumerate() {
            let (a, b) = (x.saturating_sub(k), (x + k).min(w - 1));
            *o = sum as f32 / (b - a + 1) as f32;
            if x + k + 1 < w {
                sum += src[x + k + 1];
            }
            if x >= k {
                sum -= src[x - k];
            }
        }
    }
    dst.clear();
    dst.resize(w * h, 0.0);
    for y in 0..h {
        let (a, b) = (y.saturating_sub(k), (y + k).min(h - 1));
        let out = &mut dst[y * w..(y + 1) * w];
        for yy in a..=b {
            for (o, r) in out.iter_mut().zip(&rows[yy * w..(yy + 1) * w]) {
                *o += r;
            }
        }
        let n = (b - a + 1) as f32;
        out.iter_mut().for_each(|o| *o /= n);
    }
}

/// A cell (x, y) of the vote image and its smoothed votes.
type Peak = (usize, usize, f32);

/// The `max` highest cells that are the highest within `sep` cells of themselves (ties
/// broken by position, so the choice never depends on the sort).
fn local_maxima(
    v: &[f32],
    keys: &mut Vec<u64>,
    w: usize,
    h: usize,
    max: usize,
    sep: usize,
) -> Vec<Peak> {
    // One integer key per positive cell, ascending = higher first, then lower index: for
    // positive floats the bit pattern orders as the value does (`total_cmp`).
    keys.clear();
    keys.extend(
        v.iter()
            .enumerate()
            .filter(|(_, x)| **x > 0.0)
            .map(|(i, x)| (u64::from(u32::MAX - x.to_bits()) << 32) | i as u64),
    );
    // Picks come from the top of the order: sort only the strongest cells, and all of them
    // only when those did not hold `max` separate peaks (a sort of every cell was a twentieth
    // of a survey's time).
    let head = (max * 64).max(256);
    if keys.len() > head {
        keys.select_nth_unstable(head);
        keys[..head].sort_unstable();
        if let Ok(found) = greedy_peaks(&keys[..head], v, w, h, max, sep) {
            return found;
        }
    }
    keys.sort_unstable();
    greedy_peaks(keys, v, w, h, max, sep).unwrap_or_else(|partial| partial)
}

/// Walk `order` (highest first) keeping cells more than `sep` from every kept one:
/// `Ok` with `max` of them, `Err` with fewer when `order` ran out first.
fn greedy_peaks(
    order: &[u64],
    v: &[f32],
    w: usize,
    h: usize,
    max: usize,
    sep: usize,
) -> Result<Vec<Peak>, Vec<Peak>> {
    let mut out: Vec<Peak> = Vec::with_capacity(max);
    for &key in order {
        // The low half of a key is the cell's index.
        let i = (key & u64::from(u32::MAX)) as usize;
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
    use rand::{Rng, SeedableRng};

    #[test]
    fn the_radix_selection_is_a_selection() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let mut hist = Vec::new();
        for len in [1usize, 2, 7, 500, 19_200] {
            // Squared Sobel magnitudes, many of them equal (flat wall).
            let v: Vec<u32> = (0..len)
                .map(|_| match rng.gen_range(0..3) {
                    0 => 0,
                    1 => rng.gen_range(0..300),
                    _ => rng.gen_range(0..2_080_800),
                })
                .collect();
            for k in [0, len / 2, len * 85 / 100, len - 1] {
                let mut sorted = v.clone();
                sorted.sort_unstable();
                assert_eq!(kth_smallest(&v, k, &mut hist), sorted[k], "len {len} k {k}");
            }
        }
        // Past the radix range it falls back to a selection.
        assert_eq!(kth_smallest(&[u32::MAX, 5, 1 << 30], 1, &mut hist), 1 << 30);
    }

    #[test]
    fn votes_land_where_a_ray_stepped_and_tested_each_step_puts_them() {
        let (w, h) = (40usize, 30usize);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
        for _ in 0..2000 {
            let (x, y) = (rng.gen_range(0..w), rng.gen_range(0..h));
            let a: f64 = rng.gen_range(0.0..std::f64::consts::TAU);
            let (dx, dy) = match rng.gen_range(0..5) {
                // Axis-aligned rays (a zero step) too.
                0 => (1.0, 0.0),
                1 => (0.0, -1.0),
                _ => (a.cos(), a.sin()),
            };
            let t0 = rng.gen_range(1.0..10.0);
            let steps = rng.gen_range(0..60);
            let mut fast = vec![0u32; w * h];
            cast_votes(&mut fast, (t0, steps), (x, y), (dx, dy), (w, h));
            // The loop as it was: every step tested.
            let mut slow = vec![0u32; w * h];
            let start = |p: usize, d: f64| ((p as f64 + t0 * d + 0.5) * FIX).floor() as i64;
            let (mut fx, mut fy) = (start(x, dx), start(y, dy));
            let (sx, sy) = ((dx * FIX).round() as i64, (dy * FIX).round() as i64);
            for _ in 0..steps {
                let (vx, vy) = (fx >> FRAC_BITS, fy >> FRAC_BITS);
                if vx < 0 || vy < 0 || vx >= w as i64 || vy >= h as i64 {
                    break;
                }
                slow[(vy * w as i64 + vx) as usize] += 1;
                fx += sx;
                fy += sy;
            }
            assert_eq!(fast, slow, "from ({x}, {y}) along ({dx}, {dy}), t0 {t0}");
        }
    }

    #[test]
    fn peaks_and_blur_match_a_sort_of_every_cell_and_a_sum_per_cell() {
        let (w, h) = (60usize, 45usize);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let votes: Vec<u32> = (0..w * h)
            .map(|_| [0, 0, 1, 2, 7, 30][rng.gen_range(0..6)])
            .collect();
        let (mut rows, mut smooth) = (Vec::new(), Vec::new());
        box_blur(&votes, &mut rows, &mut smooth, w, h, 2);
        for y in 0..h {
            for x in 0..w {
                let (xa, xb) = (x.saturating_sub(2), (x + 2).min(w - 1));
                let (ya, yb) = (y.saturating_sub(2), (y + 2).min(h - 1));
                let row = |yy: usize| {
                    let sum = votes[yy * w + xa..=yy * w + xb].iter().map(|v| *v as f32);
                    sum.sum::<f32>() / (xb - xa + 1) as f32
                };
                let want = (ya..=yb).map(row).sum::<f32>() / (yb - ya + 1) as f32;
                assert_eq!(smooth[y * w + x].to_bits(), want.to_bits(), "({x}, {y})");
            }
        }
        // Peaks as a full sort by (value down, index up) walked greedily finds them.
        let mut order: Vec<usize> = (0..smooth.len()).filter(|&i| smooth[i] > 0.0).collect();
        order.sort_by(|a, b| smooth[*b].total_cmp(&smooth[*a]).then(a.cmp(b)));
        for (max, sep) in [(1, 6), (3, 6), (8, 2), (500, 1)] {
            let mut want = Vec::new();
            for &i in &order {
                let (x, y) = (i % w, i / w);
                if want
                    .iter()
                    .all(|&(ox, oy, _): &Peak| ox.abs_diff(x).max(oy.abs_diff(y)) > sep)
                {
                    want.push((x, y, smooth[i]));
                    if want.len() == max {
                        break;
                    }
                }
            }
            let got = local_maxima(&smooth, &mut Vec::new(), w, h, max, sep);
            assert_eq!(got, want, "max {max} sep {sep}");
        }
    }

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
