//! The product's joint detector: a pipe joint is a ring about the pipe's axis, so it shows
//! as an intensity dip (the gap) or bump (mortar, sealing ring) at one radius in most
//! directions around the vanishing point. Wall texture, whatever the pipe is made of, puts
//! its dips at random radii. So: unwrap the image to polar form around the dark centre,
//! take a relative (log) radial band-pass in each angular sector, and look for the radius
//! where the most sectors agree; then fit a circle to the agreeing dips and keep it only
//! if they really lie on one. No training, no look-specific thresholds: contrasts are
//! measured against each sector's own noise.

use crate::profile::RingParams;
use opencv::core::{Mat, Size};
use opencv::prelude::*;

/// A fitted circle in image pixels.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Circle {
    pub cx: f64,
    pub cy: f64,
    pub r: f64,
}

/// What the ring detector saw in one frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RingObservation {
    pub circle: Circle,
    /// Fraction of sectors (longest contiguous run) that agree on the ring.
    pub coherence: f64,
    /// Median contrast of the agreeing sectors, in units of their noise.
    pub contrast: f64,
    /// Circle-fit residual, pixels.
    pub residual_px: f64,
}

pub struct RingDetector {
    params: RingParams,
    angle_rows: i32,
    small: Mat,
    vp: (f64, f64),
    /// Unit ray directions, one per angular row.
    rays: Vec<(f64, f64)>,
    /// ln(1 + v/8) for v in 0..=2040: mean intensities are kept in eighths.
    log_lut: Vec<f32>,
}

const ROWS_PER_SECTOR: i32 = 8;

impl RingDetector {
    pub fn new(params: &RingParams) -> RingDetector {
        RingDetector {
            params: params.clone(),
            angle_rows: params.sectors as i32 * ROWS_PER_SECTOR,
            small: Mat::default(),
            rays: Vec::new(),
            log_lut: (0..=2040).map(|v| (1.0 + v as f32 / 8.0).ln()).collect(),
            vp: (0.0, 0.0),
        }
    }

    /// Where the pipe goes: the weighted centroid of the darkest part of a tiny copy.
    pub fn vanishing_point(&mut self, grey: &Mat) -> opencv::Result<(f64, f64)> {
        let (w, h) = (grey.cols(), grey.rows());
        opencv::imgproc::resize(
            grey,
            &mut self.small,
            Size::new(40, 30),
            0.0,
            0.0,
            opencv::imgproc::INTER_AREA,
        )?;
        let data = self.small.data_bytes()?;
        let (mut lo, mut hi) = (255u8, 0u8);
        for &v in data {
            lo = lo.min(v);
            hi = hi.max(v);
        }
        let cut = lo as f64 + 0.12 * (hi as f64 - lo as f64);
        let (mut sx, mut sy, mut sw) = (0.0, 0.0, 0.0);
        for (i, &v) in data.iter().enumerate() {
            let v = v as f64;
            if v <= cut {
                let wgt = (cut - v + 1.0).powi(2);
                sx += wgt * ((i % 40) as f64 + 0.5);
                sy += wgt * ((i / 40) as f64 + 0.5);
                sw += wgt;
            }
        }
        if sw == 0.0 {
            return Ok((w as f64 / 2.0, h as f64 / 2.0));
        }
        Ok((sx / sw * w as f64 / 40.0, sy / sw * h as f64 / 30.0))
    }

    /// The best ring in the counting band `[r_lo, r_hi]` and, separately, the best ring
    /// further away (radius in `[r_far, r_lo)`), which is the next joint coming.
    pub fn detect_pair(
        &mut self,
        grey: &Mat,
        r_far: f64,
        r_lo: f64,
        r_hi: f64,
    ) -> opencv::Result<(Option<RingObservation>, Option<RingObservation>)> {
        let (cx, cy) = self.vanishing_point(grey)?;
        self.vp = (cx, cy);
        let first = self.detect_about(grey, cx, cy, &[(r_lo, r_hi), (r_far, r_lo)], 0.12)?;
        let (near, far) = (first[0], first[1]);
        // The camera is rarely on the pipe's axis, so a near ring is not centred on the
        // vanishing point: look again about the fitted centre, with a tighter tolerance.
        let near = match near {
            Some(f) => {
                let second =
                    self.detect_about(grey, f.circle.cx, f.circle.cy, &[(r_lo, r_hi)], 0.06)?;
                match second[0] {
                    Some(s) if s.coherence >= f.coherence => Some(s),
                    _ => Some(f),
                }
            }
            None => None,
        };
        Ok((near, far))
    }

    /// The best ring whose radius lies in `[r_lo, r_hi]` pixels.
    pub fn detect(
        &mut self,
        grey: &Mat,
        r_lo: f64,
        r_hi: f64,
    ) -> opencv::Result<Option<RingObservation>> {
        Ok(self.detect_pair(grey, r_lo, r_lo, r_hi)?.0)
    }

    /// Sector profiles of mean log intensity about (cx, cy), radius 0..nr, sampled straight
    /// from the image (nearest pixel; eight rays a sector average the texture out).
    fn sector_profiles(
        &mut self,
        grey: &Mat,
        cx: f64,
        cy: f64,
        nr: usize,
    ) -> opencv::Result<Vec<f32>> {
        let s = self.params.sectors as usize;
        let rows = self.angle_rows as usize;
        if self.rays.len() != rows {
            self.rays = (0..rows)
                .map(|i| {
                    let a = (i as f64 + 0.5) / rows as f64 * std::f64::consts::TAU;
                    (a.cos(), a.sin())
                })
                .collect();
        }
        let owned;
        let img = if grey.is_continuous() {
            grey
        } else {
            owned = grey.try_clone()?;
            &owned
        };
        let (w, h) = (img.cols() as isize, img.rows() as isize);
        let data = img.data_bytes()?;
        let mut sum = vec![0u32; s * nr];
        let mut cnt = vec![0u16; s * nr];
        for (i, (c, sn)) in self.rays.iter().enumerate() {
            let sec = i / ROWS_PER_SECTOR as usize;
            let base = sec * nr;
            for r in 0..nr {
                let x = (cx + r as f64 * c) as isize;
                let y = (cy + r as f64 * sn) as isize;
                if x < 0 || y < 0 || x >= w || y >= h {
                    break;
                }
                sum[base + r] += data[(y * w + x) as usize] as u32;
                cnt[base + r] += 1;
            }
        }
        let mut prof = vec![0f32; s * nr];
        for sec in 0..s {
            let mut last = 0f32;
            for r in 0..nr {
                let k = sec * nr + r;
                // Past the image edge a sector keeps its last value: no false edge there.
                if cnt[k] > 0 {
                    last = self.log_lut
                        [((sum[k] * 8 / cnt[k] as u32) as usize).min(self.log_lut.len() - 1)];
                }
                prof[k] = last;
            }
        }
        Ok(prof)
    }

    fn detect_about(
        &mut self,
        grey: &Mat,
        cx: f64,
        cy: f64,
        ranges: &[(f64, f64)],
        tol: f64,
    ) -> opencv::Result<Vec<Option<RingObservation>>> {
        let r_hi_all = ranges.iter().map(|r| r.1).fold(0.0, f64::max);
        let r_lo_all = ranges.iter().map(|r| r.0).fold(f64::INFINITY, f64::min);
        let nr = (r_hi_all * 1.25).ceil() as usize + 4;
        let s = self.params.sectors as usize;
        let prof = self.sector_profiles(grey, cx, cy, nr)?;
        // Band-pass: value minus the mean of its neighbours at ±2..3 px (a dip is negative).
        let mut z = vec![0f32; s * nr];
        // Noise is measured where rings are looked for, not in the dark far pipe.
        let noise_lo = (r_lo_all * 0.8) as usize;
        let mut scratch = Vec::with_capacity(nr);
        for sec in 0..s {
            let p = &prof[sec * nr..(sec + 1) * nr];
            scratch.clear();
            for r in 3..nr - 3 {
                let d = p[r] - 0.25 * (p[r - 3] + p[r - 2] + p[r + 2] + p[r + 3]);
                z[sec * nr + r] = d;
                if r >= noise_lo {
                    scratch.push(d.abs());
                }
            }
            // Robust noise of this sector: median absolute response.
            let mid = scratch.len() / 2;
            let mad = if scratch.is_empty() {
                1.0
            } else {
                *scratch.select_nth_unstable_by(mid, |a, b| a.total_cmp(b)).1
            };
            let sigma = (1.4826 * mad).max(1e-3);
            for r in 3..nr - 3 {
                z[sec * nr + r] /= sigma;
            }
        }
        let mut out = Vec::with_capacity(ranges.len());
        for &(r_lo, r_hi) in ranges {
            let lo = (r_lo.floor() as usize).max(4);
            let hi = (r_hi.ceil() as usize).min(nr.saturating_sub(4));
            let mut best: Option<RingObservation> = None;
            if hi > lo + 2 {
                for polarity in [-1.0f32, 1.0] {
                    if let Some(obs) = self.best_ring(&z, s, nr, lo, hi, polarity, cx, cy, tol) {
                        if best.is_none_or(|b| obs.coherence > b.coherence) {
                            best = Some(obs);
                        }
                    }
                }
            }
            out.push(best);
        }
        Ok(out)
    }

    #[allow(clippy::too_many_arguments)]
    fn best_ring(
        &self,
        z: &[f32],
        s: usize,
        nr: usize,
        lo: usize,
        hi: usize,
        polarity: f32,
        cx: f64,
        cy: f64,
        tol: f64,
    ) -> Option<RingObservation> {
        let k = self.params.min_contrast as f32;
        // Per sector, prefix counts of "strong response of this polarity" for O(1) window tests.
        let mut prefix = vec![0u16; s * (nr + 1)];
        for sec in 0..s {
            for r in 0..nr {
                let hit = (z[sec * nr + r] * polarity >= k) as u16;
                prefix[sec * (nr + 1) + r + 1] = prefix[sec * (nr + 1) + r] + hit;
            }
        }
        // An eccentric camera makes a ring's radius wobble with angle: allow ±tol.
        let mut best_r = 0;
        let mut best_run = 0usize;
        let mut agree = vec![false; s];
        for r in lo..=hi {
            let a = ((r as f64) * (1.0 - tol)).floor() as usize;
            let b = (((r as f64) * (1.0 + tol)).ceil() as usize).min(nr - 1);
            for (sec, ag) in agree.iter_mut().enumerate() {
                let base = sec * (nr + 1);
                *ag = prefix[base + b + 1] > prefix[base + a];
            }
            let run = if self.params.contiguous {
                longest_circular_run(&agree)
            } else {
                agree.iter().filter(|a| **a).count()
            };
            if run > best_run {
                best_run = run;
                best_r = r;
            }
        }
        let coherence = best_run as f64 / s as f64;
        if coherence < self.params.min_coherence {
            return None;
        }
        // Points: in each sector, the strongest response near best_r.
        let a = ((best_r as f64) * (1.0 - tol)).floor() as usize;
        let b = (((best_r as f64) * (1.0 + tol)).ceil() as usize).min(nr - 1);
        let mut pts = Vec::with_capacity(s);
        let mut contrasts = Vec::with_capacity(s);
        for sec in 0..s {
            let (mut bz, mut br) = (0f32, 0usize);
            for r in a..=b {
                let v = z[sec * nr + r] * polarity;
                if v > bz {
                    bz = v;
                    br = r;
                }
            }
            if bz >= k {
                let ang = (sec as f64 + 0.5) / s as f64 * std::f64::consts::TAU;
                pts.push((cx + br as f64 * ang.cos(), cy + br as f64 * ang.sin()));
                contrasts.push(bz);
            }
        }
        let circle = fit_circle(&pts)?;
        let residual = (pts
            .iter()
            .map(|(x, y)| {
                let d = ((x - circle.cx).powi(2) + (y - circle.cy).powi(2)).sqrt() - circle.r;
                d * d
            })
            .sum::<f64>()
            / pts.len() as f64)
            .sqrt();
        let mid = contrasts.len() / 2;
        let contrast = *contrasts
            .select_nth_unstable_by(mid, |a, b| a.total_cmp(b))
            .1 as f64;
        if residual > (0.06 * circle.r).max(2.5) {
            return None;
        }
        Some(RingObservation {
            circle,
            coherence,
            contrast,
            residual_px: residual,
        })
    }
}

fn longest_circular_run(v: &[bool]) -> usize {
    let n = v.len();
    if v.iter().all(|&b| b) {
        return n;
    }
    let mut best = 0;
    let mut cur = 0;
    for i in 0..2 * n {
        if v[i % n] {
            cur += 1;
            best = best.max(cur.min(n));
        } else {
            cur = 0;
        }
    }
    best
}

/// Algebraic (Kåsa) least-squares circle fit.
pub fn fit_circle(pts: &[(f64, f64)]) -> Option<Circle> {
    if pts.len() < 3 {
        return None;
    }
    let n = pts.len() as f64;
    let (mx, my) = pts.iter().fold((0.0, 0.0), |(a, b), (x, y)| (a + x, b + y));
    let (mx, my) = (mx / n, my / n);
    let (mut suu, mut svv, mut suv, mut suuu, mut svvv, mut suvv, mut svuu) =
        (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    for (x, y) in pts {
        let (u, v) = (x - mx, y - my);
        suu += u * u;
        svv += v * v;
        suv += u * v;
        suuu += u * u * u;
        svvv += v * v * v;
        suvv += u * v * v;
        svuu += v * u * u;
    }
    let m = nalgebra::Matrix2::new(suu, suv, suv, svv);
    let rhs = nalgebra::Vector2::new(0.5 * (suuu + suvv), 0.5 * (svvv + svuu));
    let sol = m.lu().solve(&rhs)?;
    let r = (sol[0] * sol[0] + sol[1] * sol[1] + (suu + svv) / n).sqrt();
    r.is_finite().then_some(Circle {
        cx: sol[0] + mx,
        cy: sol[1] + my,
        r,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn circle_fit_recovers_a_known_circle() {
        let pts: Vec<_> = (0..20)
            .map(|i| {
                let a = i as f64 * 0.3;
                (100.0 + 40.0 * a.cos(), 80.0 + 40.0 * a.sin())
            })
            .collect();
        let c = fit_circle(&pts).unwrap();
        assert!(
            (c.cx - 100.0).abs() < 1e-6 && (c.cy - 80.0).abs() < 1e-6 && (c.r - 40.0).abs() < 1e-6
        );
    }

    #[test]
    fn circular_run_wraps_around() {
        assert_eq!(longest_circular_run(&[true, false, false, true, true]), 3);
        assert_eq!(longest_circular_run(&[true, true]), 2);
        assert_eq!(longest_circular_run(&[false, false]), 0);
    }
}
