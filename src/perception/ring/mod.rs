//! The product's joint detector: a pipe joint is a ring about the pipe's axis, so it shows
//! as a groove (a dark gap) or a ridge (mortar, a socket, a sealing ring) at one radius in
//! most directions about the ring's centre. Wall texture, whatever the pipe is made of,
//! puts its grooves at random radii. So:
//! 1. centres are proposed from the image's edges (`centres`), never from where it is
//!    darkest (a wet invert and debris are darker than the far pipe);
//! 2. about each centre, each angular sector's radial profile of log intensity is searched
//!    for grooves and ridges, darker (brighter) than *both* sides at a scale that follows
//!    the ring's size, so the step to the dark far pipe and the wall's fall-off are not
//!    rings; contrasts are measured against each sector's own noise;
//! 3. a ring is claimed at the radius where so many sectors agree that wall texture alone
//!    would rarely do it in all the hypotheses tried (`nfa`); sectors off the image are
//!    unknown, not absent, and a ring hidden at the bottom by water or debris is judged on
//!    the arc that shows;
//! 4. a circle is fitted to the agreeing sectors, looked at again about its own centre
//!    (the camera is rarely on the axis) and kept only if the points lie on it.
//!
//! No training and no look-specific thresholds.

mod centres;
pub mod inside;
mod nfa;

use crate::profile::RingParams;
use centres::CentreVoter;
use nfa::LnFactorials;
use opencv::core::Mat;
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
    /// Fraction of the sectors that could be seen at this radius that agree on the ring.
    pub coherence: f64,
    /// Median contrast of the agreeing sectors, in units of their noise.
    pub contrast: f64,
    /// Circle-fit residual, pixels.
    pub residual_px: f64,
    /// ln of the expected number of rings this strong in texture alone, over every
    /// hypothesis tried this frame (negative: rarer than once a frame).
    pub ln_false_alarms: f64,
    /// The grey level just inside the ring over just outside it ([`inside::inside_ratio`]):
    /// a chamber's mouth reads dark, a joint does not. Filled in by the caller.
    pub inside_ratio: Option<f64>,
}

pub struct RingDetector {
    params: RingParams,
    angle_rows: i32,
    voter: CentreVoter,
    /// The centre of the last ring found: the next frame's ring is near it.
    last_centre: Option<(f64, f64)>,
    /// Where labelled rings' centres usually are (a model's ring prior), tried every frame.
    usual_centre: Option<(f64, f64)>,
    /// Unit ray directions, one per angular row.
    rays: Vec<(f64, f64)>,
    /// ln(1 + v/8) for v in 0..=2040: mean intensities are kept in eighths.
    log_lut: Vec<f32>,
    ln_fact: LnFactorials,
}

const ROWS_PER_SECTOR: i32 = 8;
/// Radius tolerance of the first search about a proposed centre, and of the second look
/// about a fitted one: an off-axis camera makes a ring's radius wobble with angle.
const FIRST_TOL: f64 = 0.12;
const SECOND_TOL: f64 = 0.06;
/// A sector whose profile varies less than this (log intensity) holds no information: it
/// is black, saturated or flat water.
const MIN_SECTOR_NOISE: f32 = 0.004;

/// Fixed-point scale of the sampling rays: 32 fractional bits.
const FIX: f64 = (1u64 << FRAC_BITS) as f64;
const FRAC_BITS: u32 = 32;

/// How many of the positions `f, f + s, f + 2s, …` (fixed point) lie strictly between
/// `lo` and `end` before the first that does not (`usize::MAX` when they all do).
pub(super) fn steps_inside(f: i64, s: i64, lo: i64, end: i64) -> usize {
    if f <= lo || f >= end {
        return 0;
    }
    let k = match s.cmp(&0) {
        // The first i with f + i·s ≥ end.
        std::cmp::Ordering::Greater => (end - f + s - 1) / s,
        // The first i with f + i·s ≤ lo.
        std::cmp::Ordering::Less => (f - lo - s - 1) / -s,
        std::cmp::Ordering::Equal => return usize::MAX,
    };
    k as usize
}

/// One sector's polar profile about a centre: its noise and how far its rays stay inside
/// the image.
struct SectorProfiles {
    /// Groove (dip) and ridge (bump) responses in noise units, `sectors × nr`.
    dip: Vec<f32>,
    bump: Vec<f32>,
    /// Radius (px) up to which each sector's rays are inside the image; 0 when the sector
    /// carries no information.
    reach: Vec<usize>,
    nr: usize,
}

impl RingDetector {
    pub fn new(params: &RingParams) -> RingDetector {
        RingDetector {
            params: params.clone(),
            angle_rows: params.sectors as i32 * ROWS_PER_SECTOR,
            voter: CentreVoter::default(),
            last_centre: None,
            usual_centre: None,
            rays: Vec::new(),
            log_lut: (0..=2040).map(|v| (1.0 + v as f32 / 8.0).ln()).collect(),
            ln_fact: LnFactorials::new(params.sectors as usize + 1),
        }
    }

    /// Also search about `centre` every frame (working pixels), e.g. where labelled rings'
    /// centres usually are.
    pub fn with_usual_centre(mut self, centre: Option<(f64, f64)>) -> RingDetector {
        self.usual_centre = centre;
        self
    }

    /// Forget the last ring's centre (a new, unrelated image follows).
    pub fn reset(&mut self) {
        self.last_centre = None;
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
        let mut centres: Vec<(f64, f64)> = self
            .voter
            .propose(grey, r_far, r_hi, self.params.centre_proposals as usize)?
            .into_iter()
            .map(|p| (p.x, p.y))
            .collect();
        // The strongest vote is where the pipe's far end is: every wall edge and ring
        // points there.
        let far_end = centres.first().copied();
        centres.extend(self.last_centre);
        centres.extend(self.usual_centre);
        let ranges = [(r_lo, r_hi), (r_far, r_lo)];
        // Every centre and radius tried, both polarities, the second look included.
        let radii = (r_hi - r_far).max(1.0).ceil() as usize;
        let hypotheses = (centres.len() + 1) * radii * 2;
        let mut best: [Option<RingObservation>; 2] = [None, None];
        for &(cx, cy) in &centres {
            let found = self.detect_about(grey, cx, cy, &ranges, FIRST_TOL, hypotheses)?;
            for (b, f) in best.iter_mut().zip(found) {
                let f = f.filter(|o| surrounds(o, far_end));
                if f.is_some_and(|f| b.is_none_or(|b| f.ln_false_alarms < b.ln_false_alarms)) {
                    *b = f;
                }
            }
        }
        let near = match best[0] {
            Some(f) => {
                let second = self.detect_about(
                    grey,
                    f.circle.cx,
                    f.circle.cy,
                    &ranges[..1],
                    SECOND_TOL,
                    hypotheses,
                )?;
                match second[0] {
                    Some(s) if s.ln_false_alarms <= f.ln_false_alarms && surrounds(&s, far_end) => {
                        Some(s)
                    }
                    _ => Some(f),
                }
            }
            None => None,
        };
        let accept = self.params.max_false_alarms.max(1e-300).ln();
        let near = near.filter(|o| o.ln_false_alarms < accept);
        let far = best[1].filter(|o| o.ln_false_alarms < accept);
        self.last_centre = near.or(far).map(|o| (o.circle.cx, o.circle.cy));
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

    /// Sector profiles of mean log intensity about (cx, cy), radius `r0..nr` (below `r0`
    /// they are 0: nothing reads them), sampled straight from the image (nearest pixel;
    /// eight rays a sector average the texture out), and how far each sector's rays stay
    /// inside the image.
    fn sector_means(
        &mut self,
        grey: &Mat,
        (cx, cy): (f64, f64),
        r0: usize,
        nr: usize,
    ) -> opencv::Result<(Vec<f32>, Vec<usize>)> {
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
        let (w, h) = (img.cols() as i64, img.rows() as i64);
        let data = img.data_bytes()?;
        let mut sum = vec![0u32; s * nr];
        // Rays in each sector still inside at each radius, as a difference array: +1 where
        // a ray starts, −1 where it leaves.
        let mut inside = vec![0i32; s * nr];
        for (i, (c, sn)) in self.rays.iter().enumerate() {
            let sec = i / ROWS_PER_SECTOR as usize;
            let base = sec * nr;
            // Stepped in 32.32 fixed point (a float multiply and two conversions per sample
            // were a sixth of a survey's time); truncation towards zero as `as` did, so a
            // coordinate in (−1, 0) is pixel 0. How far the ray stays inside is worked out
            // first, so the loop tests nothing.
            let (mut fx, mut fy) = ((cx * FIX) as i64, (cy * FIX) as i64);
            let (sx, sy) = ((c * FIX).round() as i64, (sn * FIX).round() as i64);
            // A position is a pixel when −1 < it < the image's size (truncation towards zero).
            let lo = -(1i64 << FRAC_BITS);
            let n = nr
                .min(steps_inside(fx, sx, lo, w << FRAC_BITS))
                .min(steps_inside(fy, sy, lo, h << FRAC_BITS));
            // The steps before the ray first goes below 0 (a run from the start: it moves one
            // way) need no clamp: clamping every sample cost a twelfth of the ring detector's
            // time (bench --run, sixteenth session).
            let clear = n
                .min(steps_inside(fx, sx, -1, w << FRAC_BITS))
                .min(steps_inside(fy, sy, -1, h << FRAC_BITS));
            // Straight to step r0: the same integer sum as r0 additions.
            let first = r0.min(n);
            let clear = clear.max(first);
            fx += first as i64 * sx;
            fy += first as i64 * sy;
            for acc in &mut sum[base + first..base + clear] {
                let (x, y) = (fx >> FRAC_BITS, fy >> FRAC_BITS);
                *acc += data[(y * w + x) as usize] as u32;
                fx += sx;
                fy += sy;
            }
            for acc in &mut sum[base + clear..base + n] {
                let (x, y) = (fx.max(0) >> FRAC_BITS, fy.max(0) >> FRAC_BITS);
                *acc += data[(y * w + x) as usize] as u32;
                fx += sx;
                fy += sy;
            }
            if n > 0 {
                inside[base] += 1;
                // A ray inside to the end leaves nothing to undo in this sector's row.
                if n < nr {
                    inside[base + n] -= 1;
                }
            }
        }
        let mut cnt = vec![0u32; s * nr];
        for sec in 0..s {
            let mut running = 0i32;
            for r in 0..nr {
                running += inside[sec * nr + r];
                cnt[sec * nr + r] = running as u32;
            }
        }
        let mut prof = vec![0f32; s * nr];
        let mut reach = vec![0usize; s];
        for (sec, sec_reach) in reach.iter_mut().enumerate() {
            let row = sec * nr..(sec + 1) * nr;
            // It counts as seen while at least half its rays are inside (the count falls
            // with the radius: rays only leave).
            *sec_reach = cnt[row.clone()]
                .iter()
                .rposition(|c| *c as i32 * 2 >= ROWS_PER_SECTOR)
                .unwrap_or(0);
            let mut last = 0f32;
            for r in r0.min(nr)..nr {
                let k = sec * nr + r;
                // Past the image edge a sector keeps its last value: no false edge there.
                // (A sector whose rays all left before r0 is seen at no radius read.)
                if let Some(mean8) = (sum[k] * 8).checked_div(cnt[k]) {
                    last = self.log_lut[(mean8 as usize).min(self.log_lut.len() - 1)];
                }
                prof[k] = last;
            }
        }
        Ok((prof, reach))
    }

    /// Groove and ridge responses about `centre`, in units of each sector's noise, at radii
    /// `read_from..nr` (0 below: nothing reads them).
    fn profiles(
        &mut self,
        grey: &Mat,
        centre: (f64, f64),
        read_from: usize,
        nr: usize,
        noise_from: usize,
    ) -> opencv::Result<SectorProfiles> {
        let s = self.params.sectors as usize;
        let noise_from = noise_from.max(3);
        // The responses read reach `groove_half_width` (≤ 6) below themselves, the noise
        // blocks 2 below theirs: the means below that are never read.
        let r0 = read_from.saturating_sub(6).min(noise_from - 2);
        let (prof, mut reach) = self.sector_means(grey, centre, r0, nr)?;
        let mut dip = vec![0f32; s * nr];
        let mut bump = vec![0f32; s * nr];
        let mut scratch = Vec::with_capacity(nr);
        let blocks = noise_blocks(noise_from, nr.saturating_sub(3));
        let mut sigma_at = vec![0f32; nr];
        for sec in 0..s {
            let p = &prof[sec * nr..(sec + 1) * nr];
            // Robust noise of this sector, block by block of radius: the median absolute
            // second difference at the finest scale. It changes with radius (log intensity
            // is noisier where the picture is darker), so one figure per sector would see
            // rings in the dark far pipe.
            let mut informative = false;
            for &(b0, b1) in &blocks {
                // Non-negative floats order as their bit patterns: select on those.
                scratch.clear();
                scratch
                    .extend((b0..b1).map(|r| (p[r] - 0.5 * (p[r - 2] + p[r + 2])).abs().to_bits()));
                let mid = scratch.len() / 2;
                let mad = f32::from_bits(*scratch.select_nth_unstable(mid).1);
                let sigma = 1.4826 * mad;
                informative |= sigma >= MIN_SECTOR_NOISE;
                sigma_at[b0..b1].fill(sigma.max(MIN_SECTOR_NOISE));
            }
            if !informative {
                reach[sec] = 0;
                continue;
            }
            // Below the first block the first block's noise holds; past the last, the last's.
            if let (Some(first), Some(last)) = (blocks.first(), blocks.last()) {
                let (lo_sigma, hi_sigma) = (sigma_at[first.0], sigma_at[last.1 - 1]);
                sigma_at[..first.0].fill(lo_sigma);
                sigma_at[last.1..].fill(hi_sigma);
            }
            for r in read_from.max(3)..nr {
                let half = groove_half_width(r);
                if r < half || r + half >= nr {
                    continue;
                }
                let (a, b) = (p[r - half], p[r + half]);
                let sigma = sigma_at[r];
                dip[sec * nr + r] = (a.min(b) - p[r]) / sigma;
                bump[sec * nr + r] = (p[r] - a.max(b)) / sigma;
            }
        }
        Ok(SectorProfiles {
            dip,
            bump,
            reach,
            nr,
        })
    }

    fn detect_about(
        &mut self,
        grey: &Mat,
        cx: f64,
        cy: f64,
        ranges: &[(f64, f64)],
        tol: f64,
        hypotheses: usize,
    ) -> opencv::Result<Vec<Option<RingObservation>>> {
        let r_hi_all = ranges.iter().map(|r| r.1).fold(0.0, f64::max);
        let r_lo_all = ranges.iter().map(|r| r.0).fold(f64::INFINITY, f64::min);
        let nr = (r_hi_all * 1.25).ceil() as usize + 8;
        let lo_all = (r_lo_all.floor() as usize).max(4);
        let hi_all = (r_hi_all.ceil() as usize).min(nr.saturating_sub(8));
        // The scans and the fit read responses from the lowest radius's window up.
        let read_from = window(lo_all, tol, nr).0;
        let prof = self.profiles(grey, (cx, cy), read_from, nr, (r_lo_all * 0.8) as usize)?;
        let mut out = Vec::with_capacity(ranges.len());
        let k = self.params.min_contrast;
        let scans: Vec<(RadiusScan, &[f32], f64)> = [&prof.dip, &prof.bump]
            .into_iter()
            .map(|z| {
                (
                    RadiusScan::new(z, &prof, lo_all, hi_all, tol, k),
                    z.as_slice(),
                    k,
                )
            })
            .collect();
        for &(r_lo, r_hi) in ranges {
            let lo = (r_lo.floor() as usize).max(lo_all);
            let hi = (r_hi.ceil() as usize).min(hi_all);
            let mut best: Option<RingObservation> = None;
            for (scan, z, kk) in &scans {
                let Some((r, ln_nfa, coherence)) = scan.best(lo, hi, hypotheses, &self.ln_fact)
                else {
                    continue;
                };
                if best.is_some_and(|b| b.ln_false_alarms <= ln_nfa) {
                    continue;
                }
                if let Some(obs) = self.fit(z, *kk, &prof, r, tol, (cx, cy), ln_nfa, coherence) {
                    best = Some(obs);
                }
            }
            out.push(best);
        }
        Ok(out)
    }

    /// The circle through the strongest response of each sector near radius `r`.
    #[allow(clippy::too_many_arguments)]
    fn fit(
        &self,
        z: &[f32],
        contrast: f64,
        prof: &SectorProfiles,
        r: usize,
        tol: f64,
        (cx, cy): (f64, f64),
        ln_false_alarms: f64,
        coherence: f64,
    ) -> Option<RingObservation> {
        let k = contrast as f32;
        let (s, nr) = (prof.reach.len(), prof.nr);
        let (a, b) = window(r, tol, nr);
        let mut pts = Vec::with_capacity(s);
        let mut contrasts = Vec::with_capacity(s);
        for sec in 0..s {
            if prof.reach[sec] < b {
                continue;
            }
            let (mut bz, mut br) = (0f32, 0usize);
            for rr in a..=b {
                let v = z[sec * nr + rr];
                if v > bz {
                    bz = v;
                    br = rr;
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
        if residual > (0.06 * circle.r).max(2.5) {
            return None;
        }
        let mid = contrasts.len() / 2;
        let contrast = *contrasts
            .select_nth_unstable_by(mid, |a, b| a.total_cmp(b))
            .1 as f64;
        Some(RingObservation {
            circle,
            coherence,
            contrast,
            residual_px: residual,
            ln_false_alarms,
            inside_ratio: None,
        })
    }
}

/// How far from a ring's centre, as a fraction of its radius, the pipe's far end may be
/// seen. A camera inside the pipe sees every joint ring around the pipe's far end: off
/// the axis by a fifth of the radius and tilted a few degrees, the far end sits well inside
/// the ring; a "ring" of wall texture beside it does not surround it.
const FAR_END_INSIDE_FRAC: f64 = 0.5;

/// Whether ring `o` surrounds the pipe's far end (when it is known).
fn surrounds(o: &RingObservation, far_end: Option<(f64, f64)>) -> bool {
    far_end.is_none_or(|(x, y)| {
        let c = o.circle;
        ((c.cx - x).powi(2) + (c.cy - y).powi(2)).sqrt() <= FAR_END_INSIDE_FRAC * c.r
    })
}

/// Half the width (px) of a groove or ridge at radius `r` px: it grows with the ring's
/// radius.
fn groove_half_width(r: usize) -> usize {
    // round(0.035·r) clamped to 2..=6, in integers (the libm call was 2 % of a survey).
    // The one tie below the clamp, r = 100, rounds up either way.
    ((35 * r + 500) / 1000).clamp(2, 6)
}

/// Radius blocks `[a, b)` covering `[from, to)` for the noise estimate: each a quarter of
/// its radius wide and at least 8 samples, so the noise follows the radius.
fn noise_blocks(from: usize, to: usize) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    let mut a = from;
    while a + 8 <= to {
        let b = (a + (a / 4).max(8)).min(to);
        // A short tail joins the block before it.
        let b = if to - b < 8 { to } else { b };
        out.push((a, b));
        a = b;
    }
    out
}

/// The radii `[a, b]` a ring of radius `r` may cover with tolerance `tol`.
fn window(r: usize, tol: f64, nr: usize) -> (usize, usize) {
    let a = ((r as f64) * (1.0 - tol)).floor() as usize;
    let b = (((r as f64) * (1.0 + tol)).ceil() as usize).min(nr - 1);
    (a, b)
}

/// For one polarity about one centre: how many sectors are seen, and how many of them
/// respond, within each radius's window, and how often a sector responds by chance.
struct RadiusScan {
    /// seen[r - lo]: sectors seen to the end of r's window.
    seen: Vec<usize>,
    /// agreeing[r - lo]: of those, the sectors with a response within the window.
    agreeing: Vec<usize>,
    lo: usize,
    sectors: usize,
    /// The share of (seen sector, radius) windows holding a response: the chance rate.
    p_chance: f64,
}

impl RadiusScan {
    fn new(z: &[f32], prof: &SectorProfiles, lo: usize, hi: usize, tol: f64, k: f64) -> RadiusScan {
        let (s, nr) = (prof.reach.len(), prof.nr);
        let k = k as f32;
        let hi = hi.max(lo);
        let windows: Vec<(usize, usize)> = (lo..=hi).map(|r| window(r, tol, nr)).collect();
        // Only differences within the windows are read: prefix counts from the lowest
        // window's start.
        let from = windows[0].0;
        let mut seen = vec![0usize; windows.len()];
        let mut agreeing = vec![0usize; windows.len()];
        // One sector's prefix counts of responses, for O(1) window tests (`prefix[r - from]`:
        // responses in `from..r`).
        let mut prefix = vec![0u16; nr + 1 - from];
        for (sec, &reach) in prof.reach.iter().enumerate() {
            // Windows end further out as r grows: a sector is seen for a first run of them.
            let rows = windows.partition_point(|&(_, b)| b <= reach);
            if rows == 0 {
                continue;
            }
            let mut count = 0u16;
            for (p, &v) in prefix[1..]
                .iter_mut()
                .zip(&z[sec * nr + from..(sec + 1) * nr])
            {
                count += (v >= k) as u16;
                *p = count;
            }
            for ((&(a, b), n), hit) in windows[..rows].iter().zip(&mut seen).zip(&mut agreeing) {
                *n += 1;
                *hit += (prefix[b + 1 - from] > prefix[a - from]) as usize;
            }
        }
        let cells: usize = seen.iter().sum();
        let hits: usize = agreeing.iter().sum();
        let p_chance = if cells == 0 {
            1.0
        } else {
            (hits as f64 / cells as f64).clamp(0.02, 0.95)
        };
        RadiusScan {
            seen,
            agreeing,
            lo,
            sectors: s,
            p_chance,
        }
    }

    /// The radius in `[lo, hi]` least likely to be chance: (radius, ln NFA, coherence).
    fn best(
        &self,
        lo: usize,
        hi: usize,
        hypotheses: usize,
        f: &LnFactorials,
    ) -> Option<(usize, f64, f64)> {
        let mut best: Option<(usize, f64, f64)> = None;
        // The chance rate is the scan's: memoise ln NFA per (seen, agreeing).
        let s1 = self.sectors + 1;
        let mut memo = vec![f64::NAN; s1 * s1];
        for r in lo.max(self.lo)..=hi {
            let row = r - self.lo;
            if row >= self.seen.len() {
                break;
            }
            let n = self.seen[row];
            // Less than a quarter of the circle seen says nothing about a ring.
            if n * 4 < self.sectors {
                continue;
            }
            let k = self.agreeing[row];
            let cell = &mut memo[n * s1 + k];
            if cell.is_nan() {
                *cell = nfa::ln_false_alarms(f, hypotheses, n, k, self.p_chance);
            }
            let ln_nfa = *cell;
            if best.is_none_or(|b| ln_nfa < b.1) {
                best = Some((r, ln_nfa, k as f64 / n as f64));
            }
        }
        best
    }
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
    use opencv::core::{Point, Scalar, Size, CV_8UC1};
    use rand::{Rng, SeedableRng};

    /// A textured wall falling off towards a dark far pipe at (160, 100), with a dark joint
    /// groove of radius `ring_r` about (cx, cy) seen over its top `arc_deg` only, and a
    /// black wet invert across the bottom of the picture.
    fn pipe_frame(seed: u64, ring: Option<(i32, i32, i32, f64)>) -> Mat {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let mut m = Mat::new_rows_cols_with_default(240, 320, CV_8UC1, Scalar::all(0.0)).unwrap();
        {
            let data = m.data_bytes_mut().unwrap();
            for y in 0..240 {
                for x in 0..320 {
                    let d = (((x - 160) * (x - 160) + (y - 100) * (y - 100)) as f64).sqrt();
                    let wall = 30.0 + 150.0 * (d / 160.0).min(1.0);
                    data[y as usize * 320 + x as usize] =
                        (wall + rng.gen_range(-12.0..12.0)).clamp(0.0, 255.0) as u8;
                }
            }
        }
        if let Some((cx, cy, r, arc_deg)) = ring {
            let start = 270.0 - arc_deg / 2.0;
            opencv::imgproc::ellipse(
                &mut m,
                Point::new(cx, cy),
                Size::new(r, r),
                0.0,
                start,
                start + arc_deg,
                Scalar::all(20.0),
                3,
                opencv::imgproc::LINE_8,
                0,
            )
            .unwrap();
        }
        opencv::imgproc::ellipse(
            &mut m,
            Point::new(160, 232),
            Size::new(150, 30),
            0.0,
            0.0,
            360.0,
            Scalar::all(4.0),
            -1,
            opencv::imgproc::LINE_8,
            0,
        )
        .unwrap();
        m
    }

    #[test]
    fn a_partial_off_centre_ring_over_a_dark_invert_is_found_about_its_own_centre() {
        let mut det = RingDetector::new(&RingParams::default());
        let img = pipe_frame(1, Some((172, 108, 80, 230.0)));
        let (near, _) = det.detect_pair(&img, 27.0, 54.0, 114.0).unwrap();
        let c = near.expect("the ring is found").circle;
        assert!(
            (c.cx - 172.0).abs() < 5.0 && (c.cy - 108.0).abs() < 5.0 && (c.r - 80.0).abs() < 5.0,
            "{c:?}"
        );
    }

    #[test]
    fn joint_free_walls_claim_no_ring() {
        let mut det = RingDetector::new(&RingParams::default());
        let claimed = (0..20)
            .filter(|&seed| {
                let (near, far) = det
                    .detect_pair(&pipe_frame(100 + seed, None), 27.0, 54.0, 114.0)
                    .unwrap();
                near.is_some() || far.is_some()
            })
            .count();
        assert_eq!(
            claimed, 0,
            "rings claimed on {claimed} of 20 joint-free frames"
        );
    }

    /// `sector_means` as it was: every sample tested against the image and counted.
    fn sector_means_per_step(
        det: &RingDetector,
        img: &Mat,
        (cx, cy): (f64, f64),
        nr: usize,
    ) -> (Vec<f32>, Vec<usize>) {
        let trunc_cell = |f: i64, n: isize| {
            let v = if f < 0 {
                -((-f) >> FRAC_BITS)
            } else {
                f >> FRAC_BITS
            } as isize;
            (v >= 0 && v < n).then_some(v)
        };
        let s = det.params.sectors as usize;
        let (w, h) = (img.cols() as isize, img.rows() as isize);
        let data = img.data_bytes().unwrap();
        let (mut sum, mut cnt) = (vec![0u32; s * nr], vec![0u32; s * nr]);
        for (i, (c, sn)) in det.rays.iter().enumerate() {
            let base = i / ROWS_PER_SECTOR as usize * nr;
            let (mut fx, mut fy) = ((cx * FIX) as i64, (cy * FIX) as i64);
            let (sx, sy) = ((c * FIX).round() as i64, (sn * FIX).round() as i64);
            for r in 0..nr {
                let (Some(x), Some(y)) = (trunc_cell(fx, w), trunc_cell(fy, h)) else {
                    break;
                };
                sum[base + r] += data[(y * w + x) as usize] as u32;
                cnt[base + r] += 1;
                fx += sx;
                fy += sy;
            }
        }
        let (mut prof, mut reach) = (vec![0f32; s * nr], vec![0usize; s]);
        for (sec, sec_reach) in reach.iter_mut().enumerate() {
            let mut last = 0f32;
            for r in 0..nr {
                let k = sec * nr + r;
                if let Some(mean8) = (sum[k] * 8).checked_div(cnt[k]) {
                    last = det.log_lut[(mean8 as usize).min(2040)];
                }
                if cnt[k] as i32 * 2 >= ROWS_PER_SECTOR {
                    *sec_reach = r;
                }
                prof[k] = last;
            }
        }
        (prof, reach)
    }

    #[test]
    fn sector_means_sample_what_a_ray_tested_at_every_step_samples() {
        let mut det = RingDetector::new(&RingParams::default());
        let img = pipe_frame(7, Some((150, 110, 70, 260.0)));
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(8);
        let mut centres = vec![(160.0, 120.0), (0.0, 0.0), (-0.4, 239.7), (319.99, 3.0)];
        // Odd integers (the voter's cells), fitted centres anywhere, some off the image.
        centres.extend((0..40).map(|_| {
            (
                (2 * rng.gen_range(0..160) + 1) as f64,
                (2 * rng.gen_range(0..120) + 1) as f64,
            )
        }));
        centres.extend((0..40).map(|_| (rng.gen_range(-30.0..350.0), rng.gen_range(-30.0..270.0))));
        for c in centres {
            // (The first call sets the rays up, which the reference reads.)
            det.sector_means(&img, c, 0, 150).unwrap();
            let slow = sector_means_per_step(&det, &img, c, 150);
            // From radius 0, and from r0 up (below it nothing is read, so nothing sampled).
            for r0 in [0, 17, 60] {
                let fast = det.sector_means(&img, c, r0, 150).unwrap();
                // (Compared whole; printed only where they first differ.)
                let first = (0..fast.0.len()).find(|&k| {
                    let r = k % 150;
                    // A sector every ray of which left below r0 is seen nowhere read.
                    let gone = slow.1[k / 150] < r0;
                    r >= r0 && !gone && fast.0[k].to_bits() != slow.0[k].to_bits()
                });
                assert_eq!(first, None, "about {c:?} from {r0}");
                assert_eq!(fast.1, slow.1, "about {c:?} from {r0}");
            }
        }
    }

    #[test]
    fn a_radius_scan_counts_what_testing_every_sector_at_every_radius_counts() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
        for trial in 0..40 {
            let (s, nr) = (rng.gen_range(8..40usize), rng.gen_range(40..160usize));
            let z: Vec<f32> = (0..s * nr).map(|_| rng.gen_range(-2.0..6.0f32)).collect();
            // Sectors that leave the image at any radius, some never seen.
            let reach: Vec<usize> = (0..s).map(|_| rng.gen_range(0..nr)).collect();
            let prof = SectorProfiles {
                dip: Vec::new(),
                bump: Vec::new(),
                reach: reach.clone(),
                nr,
            };
            let lo = rng.gen_range(4..nr / 2);
            let hi = rng.gen_range(lo..nr - 8);
            let (tol, k) = ([FIRST_TOL, SECOND_TOL][trial % 2], 3.0);
            let scan = RadiusScan::new(&z, &prof, lo, hi, tol, k);
            let (mut cells, mut hits) = (0, 0);
            for r in lo..=hi {
                let (a, b) = window(r, tol, nr);
                let seen: Vec<usize> = (0..s).filter(|&sec| reach[sec] >= b).collect();
                let agreeing = seen
                    .iter()
                    .filter(|&&sec| (a..=b).any(|rr| z[sec * nr + rr] >= k as f32))
                    .count();
                assert_eq!(scan.seen[r - lo], seen.len(), "trial {trial}, r {r}");
                assert_eq!(scan.agreeing[r - lo], agreeing, "trial {trial}, r {r}");
                (cells, hits) = (cells + seen.len(), hits + agreeing);
            }
            let p = if cells == 0 {
                1.0
            } else {
                (hits as f64 / cells as f64).clamp(0.02, 0.95)
            };
            assert_eq!(scan.p_chance, p, "trial {trial}");
        }
    }

    #[test]
    fn the_groove_width_is_the_rounded_float_formula() {
        for r in 0..5000 {
            let float = ((r as f64 * 0.035).round() as usize).clamp(2, 6);
            assert_eq!(groove_half_width(r), float, "r = {r}");
        }
    }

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
}
