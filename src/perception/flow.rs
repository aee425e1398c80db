//! Visual odometry from the pipe's own diameter: how far the camera moved between two
//! consecutive working-size frames, from the wall alone (no rings, no wheels). A wall point
//! `d` ahead of a camera in a pipe of radius R shows at image radius r = f·R/d from the
//! pipe's vanishing point, so unrolling the wall about that point into (angle, d) turns
//! forward motion Δ into a plain shift of Δ along d. Each sector of the unrolled wall (the
//! invert left out: water and debris are not at radius R) is matched between the frames
//! by the shift of least difference where that match stands out of the noise, and the
//! sectors' shifts are combined as an inlier/outlier mixture ([`StepMixture`]) whose
//! inlier spread and outlier rate are learned over the run. The vanishing point is the
//! focus of expansion of Lucas–Kanade tracks (a tilted camera moves it), bounded about the
//! usual centre. Tracking features and using
//! Δ = f·R·(1/r − 1/r') per track was tried first and measured biased towards zero on the
//! faint synthetic textures (tracks stick to the lamp's static falloff), see
//! docs/accuracy.md. Knows nothing of chainage or of what the estimator makes of the step.

use opencv::core::{Mat, Point2f, Size, TermCriteria, Vector};
use opencv::prelude::*;

/// The camera's motion between the previous frame and this one, along the pipe.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VisualStep {
    /// Forward movement, m (negative: backwards).
    pub step_m: f64,
    /// Its standard deviation, m.
    pub sd_m: f64,
    /// Sectors' worth that agreed on it (the mixture's inlier responsibilities, summed).
    pub sectors: usize,
}

/// Tuning of the visual odometry (fixed: they follow from the working image size).
#[derive(Debug, Clone, Copy)]
pub struct FlowParams {
    /// Corners looked for per frame.
    pub max_corners: i32,
    /// Tracks must lie this far out from the vanishing point, × half-height (nearer the
    /// centre a pixel of error is many centimetres: σ_Δ = f·R·σ_r / r²).
    pub min_radius_frac: f64,
    /// ... and this near, × half-height: further out the wall is so near that its texture
    /// is magnified past what the tracker follows (measured: tracks there stand still).
    pub max_radius_frac: f64,
    /// Half-width of the invert sector left out, degrees about 6 o'clock.
    pub invert_half_deg: f64,
    /// Fewer agreeing tracks than this: no step (dark frame, chamber, bare wall).
    pub min_tracks: usize,
    /// Fewer sectors of the wall agreeing on the step than this: no step.
    pub min_sectors: usize,
}

impl Default for FlowParams {
    fn default() -> Self {
        FlowParams {
            max_corners: 150,
            min_radius_frac: 0.35,
            max_radius_frac: 0.85,
            invert_half_deg: 55.0,
            min_tracks: 12,
            min_sectors: 3,
        }
    }
}

/// A share of the step added to its standard deviation: an error common to every sector
/// (the vanishing point's, the camera off the axis) is a scale error the sectors' spread
/// does not show.
const SD_FRACTION: f64 = 0.12;

/// Tracks wall features from frame to frame and turns them into steps along the pipe.
pub struct VisualOdometry {
    p: FlowParams,
    /// f·R at the working scale, px·m.
    focal_radius: f64,
    half_h: f64,
    /// The vanishing point: the last well-determined focus of expansion, or the image's
    /// usual centre.
    centre: (f64, f64),
    usual_centre: (f64, f64),
    prev: Option<(Mat, Vector<Point2f>)>,
    /// The unrolling's sampling maps, for the vanishing point (in half pixels) they are for.
    maps: Option<((i32, i32), Mat, Mat)>,
    /// How the sectors' shifts scatter about the step, learned over the run.
    mixture: StepMixture,
}

impl VisualOdometry {
    /// For working frames of half-height `half_h` px, f·R = `focal_radius` px·m, the pipe's
    /// centre usually at `centre`.
    pub fn new(p: FlowParams, focal_radius: f64, half_h: f64, centre: (f64, f64)) -> Self {
        VisualOdometry {
            p,
            focal_radius,
            half_h,
            centre,
            usual_centre: centre,
            prev: None,
            maps: None,
            mixture: StepMixture::new(),
        }
    }

    /// Forget the previous frame (the next image is unrelated).
    pub fn reset(&mut self) {
        self.prev = None;
        self.centre = self.usual_centre;
    }

    /// The step from the previous frame to `grey` (None on the first frame or when too few
    /// parts of the wall agree). `ring_centre` is the joint ring's centre when one was
    /// detected: the vanishing point's first guess.
    pub fn step(
        &mut self,
        grey: &Mat,
        ring_centre: Option<(f64, f64)>,
    ) -> opencv::Result<Option<VisualStep>> {
        let texture = wall_texture(grey)?;
        let mut corners = Vector::<Point2f>::new();
        opencv::imgproc::good_features_to_track(
            &texture,
            &mut corners,
            self.p.max_corners,
            0.01,
            5.0,
            &opencv::core::no_array(),
            5,
            false,
            0.04,
        )?;
        let now = (texture, corners);
        let Some((prev, prev_pts)) = self.prev.replace(now) else {
            return Ok(None);
        };
        if let Some(c) = ring_centre.filter(|c| self.plausible(*c)) {
            self.centre = c;
        }
        if prev_pts.len() >= self.p.min_tracks {
            let texture = &self.prev.as_ref().map(|p| &p.0).expect("just stored");
            let tracks = track(&prev, texture, &prev_pts)?;
            let foe = focus_of_expansion(&tracks, self.centre, 2.0 * self.half_h);
            if let Some(c) = foe.filter(|c| self.plausible(*c)) {
                // One frame's focus is noisy; the camera's tilt changes slowly.
                let (a, b) = (self.centre, c);
                self.centre = (0.7 * a.0 + 0.3 * b.0, 0.7 * a.1 + 0.3 * b.1);
            }
        }
        let texture = self
            .prev
            .as_ref()
            .map(|p| p.0.clone())
            .expect("just stored");
        self.along_the_wall(&prev, &texture)
    }

    /// A vanishing point no further from the usual centre than a tilted camera puts it
    /// (a focus of expansion fitted to a few stray tracks can land anywhere).
    fn plausible(&self, c: (f64, f64)) -> bool {
        let (u, v) = self.usual_centre;
        (c.0 - u).hypot(c.1 - v) <= MAX_TILT_FRAC * self.half_h
    }

    /// Unroll both frames' wall about the vanishing point into (angle, distance ahead) and
    /// find the shift along the distance that best maps one onto the other, per sector of
    /// the wall (phase correlation); their median and MAD give the step and its spread.
    fn along_the_wall(&mut self, prev: &Mat, now: &Mat) -> opencv::Result<Option<VisualStep>> {
        let grid = WallGrid::new(&self.p, self.focal_radius, self.half_h);
        let key = (
            (self.centre.0 * 2.0).round() as i32,
            (self.centre.1 * 2.0).round() as i32,
        );
        if self.maps.as_ref().is_none_or(|m| m.0 != key) {
            let (mx, my) = grid.maps(self.centre)?;
            self.maps = Some((key, mx, my));
        }
        let (_, maps_x, maps_y) = self.maps.as_ref().expect("just built");
        let a = grid.unroll(prev, maps_x, maps_y)?;
        let b = grid.unroll(now, maps_x, maps_y)?;
        let width = grid.cols / SECTORS;
        let mut steps = Vec::new();
        for k in 0..SECTORS {
            let cost = shift_costs(&a, &b, k * width, width)?;
            if let Some(rows) = best_shift(&cost, MIN_SNR) {
                steps.push(rows * grid.row_m);
            }
        }
        let span_m = (SHIFTS.end() - SHIFTS.start()) as f64 * grid.row_m;
        // The whole wall's match (the sectors' costs pooled) was tried for frames where no
        // three sectors agree: it reads the noise's static pattern as "standing" (4.4 m
        // short over 20 m on seed 402), docs/accuracy.md.
        Ok(self
            .mixture
            .combine(&steps, span_m, self.p.min_sectors as f64))
    }
}

/// Farthest the vanishing point may lie from the usual centre, × half-height (a camera
/// tilted by 15° at f = 1.9 half-heights).
const MAX_TILT_FRAC: f64 = 0.5;

/// Sectors of the unrolled wall each matched on its own.
const SECTORS: i32 = 6;
/// Shifts tried, rows of the unrolled wall (a row is a few millimetres): from a little
/// backwards to faster than the robot drives.
const SHIFTS: std::ops::RangeInclusive<i32> = -10..=30;
/// A sector's match must stand out of the noise: aligned, the difference of two frames is
/// their pixel noise alone; misaligned (the median over the shifts tried) it is noise and
/// texture. Their ratio below this, the sector's texture is too faint to say (a bare or
/// dark stretch, the noise's own pattern): on development seed 11, 84 % of the sectors
/// below 1.2 were more than 1.5 rows from the true shift, and 80 % above it within.
const MIN_SNR: f64 = 1.2;

/// The mean absolute difference between row j of `b` and row j + s of `a` (a wall point d
/// ahead is d − Δ ahead a frame later) in the columns `x0 .. x0 + w`, for every shift s.
fn shift_costs(a: &Mat, b: &Mat, x0: i32, w: i32) -> opencv::Result<Vec<f64>> {
    let rows = a.rows();
    let span = SHIFTS.end() - SHIFTS.start();
    let h = rows - span;
    let mut cost = Vec::with_capacity(span as usize + 1);
    let mut diff = Mat::default();
    for s in SHIFTS {
        // Rows of b from `top`, of a from `top + s`, the same count for every shift.
        let top = -SHIFTS.start();
        let rb = Mat::roi(b, opencv::core::Rect::new(x0, top, w, h))?;
        let ra = Mat::roi(a, opencv::core::Rect::new(x0, top + s, w, h))?;
        opencv::core::absdiff(&ra, &rb, &mut diff)?;
        cost.push(opencv::core::mean_def(&diff)?[0]);
    }
    Ok(cost)
}

/// The shift (rows, sub-row by a parabola through the best three) of least cost; None when
/// it does not stand out of the noise by `min_snr` or lies at the end of the shifts tried.
fn best_shift(cost: &[f64], min_snr: f64) -> Option<f64> {
    let (i, best) = cost
        .iter()
        .enumerate()
        .min_by(|x, y| x.1.total_cmp(y.1))
        .map(|(i, c)| (i, *c))
        .unwrap_or((0, 0.0));
    let mut sorted = cost.to_vec();
    let unaligned = median(&mut sorted);
    if best <= 0.0 || unaligned / best < min_snr || i == 0 || i + 1 == cost.len() {
        return None;
    }
    let (l, c, r) = (cost[i - 1], cost[i], cost[i + 1]);
    let curve = l - 2.0 * c + r;
    let sub = if curve > 0.0 {
        0.5 * (l - r) / curve
    } else {
        0.0
    };
    Some(*SHIFTS.start() as f64 + i as f64 + sub)
}

/// The unrolled wall: columns are angles round the pipe (the invert left out), rows
/// distances ahead, evenly spaced, from the nearest the band of radii sees to the furthest.
struct WallGrid {
    rows: i32,
    cols: i32,
    near_m: f64,
    row_m: f64,
    focal_radius: f64,
    /// Angle from 12 o'clock of the first and last column, radians.
    half_span_rad: f64,
}

impl WallGrid {
    fn new(p: &FlowParams, focal_radius: f64, half_h: f64) -> WallGrid {
        let near_m = focal_radius / (p.max_radius_frac * half_h);
        let far_m = focal_radius / (p.min_radius_frac * half_h);
        let rows = 128;
        WallGrid {
            rows,
            cols: 32 * SECTORS,
            near_m,
            row_m: (far_m - near_m) / rows as f64,
            focal_radius,
            half_span_rad: (180.0 - p.invert_half_deg).to_radians(),
        }
    }

    /// remap's sampling maps for the vanishing point `c`.
    fn maps(&self, c: (f64, f64)) -> opencv::Result<(Mat, Mat)> {
        let size = Size::new(self.cols, self.rows);
        let mut mx = Mat::new_size_with_default(size, opencv::core::CV_32F, 0.into())?;
        let mut my = Mat::new_size_with_default(size, opencv::core::CV_32F, 0.into())?;
        for j in 0..self.rows {
            let r = self.focal_radius / (self.near_m + (j as f64 + 0.5) * self.row_m);
            for i in 0..self.cols {
                let u = (i as f64 + 0.5) / self.cols as f64;
                let phi = -self.half_span_rad + 2.0 * self.half_span_rad * u;
                *mx.at_2d_mut::<f32>(j, i)? = (c.0 + r * phi.sin()) as f32;
                *my.at_2d_mut::<f32>(j, i)? = (c.1 - r * phi.cos()) as f32;
            }
        }
        Ok((mx, my))
    }

    fn unroll(&self, texture: &Mat, mx: &Mat, my: &Mat) -> opencv::Result<Mat> {
        let (mut u8s, mut out) = (Mat::default(), Mat::default());
        opencv::imgproc::remap(
            texture,
            &mut u8s,
            mx,
            my,
            opencv::imgproc::INTER_LINEAR,
            opencv::core::BORDER_CONSTANT,
            opencv::core::Scalar::all(128.0),
        )?;
        u8s.convert_to(&mut out, opencv::core::CV_32F, 1.0, -128.0)?;
        Ok(out)
    }
}

/// The wall's texture alone: the lamp's falloff makes brightness a function of the
/// distance ahead, so a radial gradient stands still in the image while the camera moves,
/// and Lucas–Kanade, looking along that gradient, would follow it rather than the wall. A
/// high-pass (the image less its blur, amplified about mid-grey) leaves the texture; a
/// slight blur first takes out pixel noise and JPEG blocks.
fn wall_texture(grey: &Mat) -> opencv::Result<Mat> {
    let (mut fine, mut coarse, mut out) = (Mat::default(), Mat::default(), Mat::default());
    opencv::imgproc::gaussian_blur_def(grey, &mut fine, Size::new(0, 0), 1.0)?;
    opencv::imgproc::gaussian_blur_def(&fine, &mut coarse, Size::new(0, 0), 5.0)?;
    opencv::core::add_weighted(&fine, 4.0, &coarse, -4.0, 128.0, &mut out, -1)?;
    Ok(out)
}

/// A feature followed from the previous frame to this one, px.
#[derive(Debug, Clone, Copy)]
struct Track {
    from: (f64, f64),
    to: (f64, f64),
}

/// Lucas–Kanade from `prev` to `next` for `pts`, keeping the tracks found.
fn track(prev: &Mat, next: &Mat, pts: &Vector<Point2f>) -> opencv::Result<Vec<Track>> {
    let mut next_pts = Vector::<Point2f>::new();
    let mut status = Vector::<u8>::new();
    let mut err = Vector::<f32>::new();
    let criteria = TermCriteria::new(
        opencv::core::TermCriteria_COUNT + opencv::core::TermCriteria_EPS,
        20,
        0.03,
    )?;
    opencv::video::calc_optical_flow_pyr_lk(
        prev,
        next,
        pts,
        &mut next_pts,
        &mut status,
        &mut err,
        // Near the picture's edge a wall point moves 20–30 px a frame: three pyramid levels.
        Size::new(21, 21),
        3,
        criteria,
        0,
        1e-4,
    )?;
    Ok(pts
        .iter()
        .zip(next_pts.iter())
        .zip(status.iter())
        .filter(|(_, s)| *s == 1)
        .map(|((a, b), _)| Track {
            from: (a.x as f64, a.y as f64),
            to: (b.x as f64, b.y as f64),
        })
        .collect())
}

/// The point every flow vector points away from (forward motion along the pipe's axis
/// makes it the axis's vanishing point): least squares of each vector's line through it,
/// two rounds dropping the lines that miss it most. None when the flow is too small to say
/// (the camera stands) or the answer lies off the picture (`size_px` from `guess`).
fn focus_of_expansion(tracks: &[Track], guess: (f64, f64), size_px: f64) -> Option<(f64, f64)> {
    let moving: Vec<&Track> = tracks
        .iter()
        .filter(|t| (t.to.0 - t.from.0).hypot(t.to.1 - t.from.1) > 1.0)
        .collect();
    if moving.len() < 20 {
        return None;
    }
    let mut keep: Vec<&Track> = moving;
    let mut c = guess;
    for _ in 0..2 {
        c = solve_foe(&keep)?;
        let mut miss: Vec<f64> = keep.iter().map(|t| line_miss(t, c)).collect();
        miss.sort_by(f64::total_cmp);
        let cut = miss[miss.len() * 3 / 4];
        keep.retain(|t| line_miss(t, c) <= cut);
    }
    let off = (c.0 - guess.0).hypot(c.1 - guess.1);
    (off < 0.25 * size_px).then_some(c)
}

/// Distance from `c` to the line of a track's flow, px.
fn line_miss(t: &Track, c: (f64, f64)) -> f64 {
    let (ux, uy) = (t.to.0 - t.from.0, t.to.1 - t.from.1);
    let n = ux.hypot(uy).max(1e-9);
    ((t.from.0 - c.0) * uy - (t.from.1 - c.1) * ux).abs() / n
}

/// The point nearest to every track's flow line (normal equations of a 2 × 2 system).
fn solve_foe(tracks: &[&Track]) -> Option<(f64, f64)> {
    let (mut a11, mut a12, mut a22, mut b1, mut b2) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for t in tracks {
        let (ux, uy) = (t.to.0 - t.from.0, t.to.1 - t.from.1);
        let n = ux.hypot(uy);
        // The line's unit normal (uy, −ux)/n: n·c = n·p.
        let (nx, ny) = (uy / n, -ux / n);
        let rhs = nx * t.from.0 + ny * t.from.1;
        a11 += nx * nx;
        a12 += nx * ny;
        a22 += ny * ny;
        b1 += nx * rhs;
        b2 += ny * rhs;
    }
    let det = a11 * a22 - a12 * a12;
    if det.abs() < 1e-6 * (a11 + a22).powi(2) {
        return None;
    }
    Some(((a22 * b1 - a12 * b2) / det, (a11 * b2 - a12 * b1) / det))
}

/// The sectors' shifts as a mixture: a sector either sees the camera's step Δ, with a
/// spread σ (a camera off the axis puts each sector's wall at its own distance; sub-row
/// matching), or something else — a joint ring, water, the noise's own pattern — anywhere
/// among the shifts tried (uniform). Δ is the mixture's most likely value; σ and the
/// outlier rate ε are re-estimated from every frame's responsibilities with exponential
/// forgetting (online EM), so each run learns its own wall: a median with a fixed cut
/// would treat a faint wall's scatter and a busy one's alike.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepMixture {
    /// Spread of one inlying sector's shift about the step, m.
    pub sector_sd_m: f64,
    /// Share of the sectors whose shift is no evidence of the step.
    pub outlier_rate: f64,
}

/// Weight of one frame in what the mixture learns (a memory of about 50 frames, a few
/// metres of pipe: a wall's look changes over segments, not frames).
const MIXTURE_FORGET: f64 = 0.02;
/// What the spread may be learned as, m: sub-row matching at best, a third of the shifts
/// tried at worst (wider, "inlier" would mean anything).
const SECTOR_SD_BOUNDS_M: (f64, f64) = (0.001, 0.03);
/// ... and the outlier rate (never sure that no sector is wrong; never that all are).
const OUTLIER_RATE_BOUNDS: (f64, f64) = (0.02, 0.8);

impl Default for StepMixture {
    fn default() -> Self {
        StepMixture::new()
    }
}

impl StepMixture {
    /// A first guess, before the run teaches better: 5 mm (about a row of the unrolled
    /// wall), one sector in five wrong.
    pub fn new() -> Self {
        StepMixture {
            sector_sd_m: 0.005,
            outlier_rate: 0.2,
        }
    }

    /// Each shift's probability of being an inlier of a step `d` (outliers of density
    /// `uniform`).
    fn responsibilities(&self, steps: &[f64], d: f64, uniform: f64) -> Vec<f64> {
        let eps = self.outlier_rate;
        steps
            .iter()
            .map(|s| {
                let inlier = (1.0 - eps) * gaussian(s - d, self.sector_sd_m);
                inlier / (inlier + eps * uniform)
            })
            .collect()
    }

    fn log_likelihood(&self, steps: &[f64], d: f64, uniform: f64) -> f64 {
        let eps = self.outlier_rate;
        steps
            .iter()
            .map(|s| ((1.0 - eps) * gaussian(s - d, self.sector_sd_m) + eps * uniform).ln())
            .sum()
    }

    /// The step from one frame's sector shifts `steps` (m; an outlier lies anywhere in
    /// `span_m`), or None when fewer than `min_inliers` sectors' worth agree on one. Learns
    /// from the frame either way.
    pub fn combine(&mut self, steps: &[f64], span_m: f64, min_inliers: f64) -> Option<VisualStep> {
        let uniform = 1.0 / span_m.max(1e-6);
        // The mode: from the sector shift the mixture likes best, EM for Δ alone.
        let mut d = *steps.iter().max_by(|a, b| {
            let la = self.log_likelihood(steps, **a, uniform);
            la.total_cmp(&self.log_likelihood(steps, **b, uniform))
        })?;
        let mut r = Vec::new();
        for _ in 0..5 {
            r = self.responsibilities(steps, d, uniform);
            let n: f64 = r.iter().sum();
            if n <= 1e-9 {
                break;
            }
            d = steps.iter().zip(&r).map(|(s, w)| s * w).sum::<f64>() / n;
        }
        let n_in: f64 = r.iter().sum();
        self.learn(steps, d, &r);
        if n_in < min_inliers {
            return None;
        }
        Some(VisualStep {
            step_m: d,
            sd_m: self.step_sd(d, n_in),
            sectors: n_in.round() as usize,
        })
    }

    /// The standard deviation of a step `d` that `n_in` sectors' worth agree on.
    pub fn step_sd(&self, d: f64, n_in: f64) -> f64 {
        (self.sector_sd_m.powi(2) / n_in.max(1.0) + (SD_FRACTION * d).powi(2)).sqrt()
    }

    /// One online EM step: the frame's outlier share and inlier scatter about `d`, blended
    /// into what was learned.
    fn learn(&mut self, steps: &[f64], d: f64, r: &[f64]) {
        let n = steps.len() as f64;
        let n_in: f64 = r.iter().sum();
        if n < 2.0 {
            return;
        }
        let rate = 1.0 - n_in / n;
        self.outlier_rate = ((1.0 - MIXTURE_FORGET) * self.outlier_rate + MIXTURE_FORGET * rate)
            .clamp(OUTLIER_RATE_BOUNDS.0, OUTLIER_RATE_BOUNDS.1);
        if n_in > 1.5 {
            // Scatter about a mean fitted to the same shifts: n/(n − 1) undoes its shrinking.
            let ss: f64 = steps.iter().zip(r).map(|(s, w)| w * (s - d).powi(2)).sum();
            let var = ss / (n_in - 1.0);
            let blended = (1.0 - MIXTURE_FORGET) * self.sector_sd_m.powi(2) + MIXTURE_FORGET * var;
            self.sector_sd_m = blended
                .sqrt()
                .clamp(SECTOR_SD_BOUNDS_M.0, SECTOR_SD_BOUNDS_M.1);
        }
    }
}

fn gaussian(r: f64, sd: f64) -> f64 {
    (-0.5 * (r / sd).powi(2)).exp() / (sd * std::f64::consts::TAU.sqrt())
}

/// The median of `v` (sorted in place; the mean of the middle two for an even count).
pub(crate) fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        (v[n / 2 - 1] + v[n / 2]) / 2.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn radial(c: (f64, f64), fr: f64, step: f64, n: usize) -> Vec<Track> {
        // Wall points at distances 0.3–1.0 m ahead, all round the pipe.
        (0..n)
            .map(|i| {
                let a = i as f64 * 2.4;
                let d = 0.3 + 0.7 * (i as f64 / n as f64);
                let (r0, r1) = (fr / d, fr / (d - step));
                Track {
                    from: (c.0 + r0 * a.cos(), c.1 + r0 * a.sin()),
                    to: (c.0 + r1 * a.cos(), c.1 + r1 * a.sin()),
                }
            })
            .collect()
    }

    #[test]
    fn focus_of_expansion_finds_an_off_centre_vanishing_point() {
        let t = radial((170.0, 100.0), 35.0, 0.04, 80);
        let c = focus_of_expansion(&t, (160.0, 120.0), 240.0).unwrap();
        assert!(
            (c.0 - 170.0).abs() < 0.5 && (c.1 - 100.0).abs() < 0.5,
            "{c:?}"
        );
    }

    const SPAN_M: f64 = 0.15;

    #[test]
    fn the_mixture_ignores_a_minority_of_wild_sectors() {
        let mut m = StepMixture::new();
        let v = m.combine(&[0.041, 0.039, 0.040, 0.042, 0.11, -0.03], SPAN_M, 3.0);
        let v = v.expect("four sectors agree");
        assert!((v.step_m - 0.0405).abs() < 0.001, "{v:?}");
        assert_eq!(v.sectors, 4);
    }

    #[test]
    fn the_mixture_learns_the_spread_and_outlier_rate_of_the_run() {
        // Sectors scattered by 8 mm about the step, one in three wild: after a run of such
        // frames the learned spread is near 8 mm and the outlier rate near a third, and the
        // step's σ follows the spread rather than a floor.
        let mut m = StepMixture::new();
        let mut last = None;
        for k in 0..400 {
            let step = 0.03 + 0.01 * ((k % 7) as f64 / 7.0);
            let e = [-1.2, -0.4, 0.4, 1.2];
            let mut s: Vec<f64> = e.iter().map(|z| step + 0.008 * z).collect();
            s.push(step + 0.1 * (if k % 2 == 0 { 1.0 } else { -1.0 }));
            s.push(-0.04 + 0.001 * (k % 3) as f64);
            last = m.combine(&s, SPAN_M, 3.0).or(last);
        }
        assert!((m.sector_sd_m - 0.008).abs() < 0.003, "{m:?}");
        // A third of the sectors are wild; the mixture also counts a share of the inliers'
        // tails as outliers (measured 0.42 here), never none and never most.
        assert!(m.outlier_rate > 0.3 && m.outlier_rate < 0.5, "{m:?}");
        let v = last.expect("steps");
        assert!(v.sd_m > 0.004, "{v:?}");
    }

    #[test]
    fn sectors_that_disagree_give_no_step() {
        let mut m = StepMixture::new();
        assert!(m.combine(&[0.0, 0.05, 0.1, -0.03], SPAN_M, 3.0).is_none());
        assert!(m.combine(&[0.04, 0.04], SPAN_M, 3.0).is_none());
        assert!(m.combine(&[], SPAN_M, 3.0).is_none());
    }
}
