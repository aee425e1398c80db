//! Visual odometry from the pipe's own diameter: how far the camera moved between two
//! consecutive working-size frames, from the wall alone (no rings, no wheels). A wall point
//! `d` ahead of a camera in a pipe of radius R shows at image radius r = f·R/d from the
//! pipe's vanishing point, so unrolling the wall about that point into (angle, d) turns
//! forward motion Δ into a plain shift of Δ along d. Each sector of the unrolled wall (the
//! invert left out: water and debris are not at radius R) is matched between the frames
//! by the shift of least difference, and the sectors' shifts are combined by median and
//! MAD. The vanishing point is the focus of expansion of Lucas–Kanade tracks (a tilted
//! camera moves it), bounded about the usual centre. Tracking features and using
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
    /// Tracks that agreed on it.
    pub tracks: usize,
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

/// A per-step floor on the standard deviation, m: the tracks' errors are not independent
/// (the camera off the axis, the vanishing point's error), so n of them do not shrink it
/// as 1/√n.
const SD_FLOOR_M: f64 = 0.003;
/// ... and a share of the step itself, for the same reason (a scale error).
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
            if let Some(rows) = best_shift(&a, &b, k * width, width)? {
                steps.push(rows * grid.row_m);
            }
        }
        Ok(robust_step(&mut steps, self.p.min_sectors))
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
/// A sector's best match must be this much better than its worst (a bare or dark sector
/// matches every shift alike).
const MIN_CONTRAST: f64 = 1.05;

/// The shift `s` (rows, sub-row by a parabola through the best three) for which row j of
/// `b` best matches row j + s of `a` (a wall point d ahead is d − Δ ahead a frame later),
/// in the columns `x0 .. x0 + w`; None when no shift stands out.
fn best_shift(a: &Mat, b: &Mat, x0: i32, w: i32) -> opencv::Result<Option<f64>> {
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
    let (i, best) = cost
        .iter()
        .enumerate()
        .min_by(|x, y| x.1.total_cmp(y.1))
        .map(|(i, c)| (i, *c))
        .unwrap_or((0, 0.0));
    let worst = cost.iter().copied().fold(0.0, f64::max);

    if best <= 0.0 || worst / best < MIN_CONTRAST || i == 0 || i + 1 == cost.len() {
        return Ok(None);
    }
    let (l, c, r) = (cost[i - 1], cost[i], cost[i + 1]);
    let curve = l - 2.0 * c + r;
    let sub = if curve > 0.0 {
        0.5 * (l - r) / curve
    } else {
        0.0
    };
    Ok(Some(*SHIFTS.start() as f64 + i as f64 + sub))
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

/// Median of the per-track steps, then the mean of those within 3 MAD-sigmas of it, with
/// its standard deviation; None when fewer than `min_tracks` agree.
fn robust_step(steps: &mut [f64], min_tracks: usize) -> Option<VisualStep> {
    if steps.len() < min_tracks {
        return None;
    }
    let med = median(steps);
    let mut dev: Vec<f64> = steps.iter().map(|s| (s - med).abs()).collect();
    let spread = (1.4826 * median(&mut dev)).max(1e-4);
    let inliers: Vec<f64> = steps
        .iter()
        .copied()
        .filter(|s| (s - med).abs() <= 3.0 * spread)
        .collect();
    if inliers.len() < min_tracks {
        return None;
    }
    let n = inliers.len() as f64;
    let mean = inliers.iter().sum::<f64>() / n;
    let sd = spread / n.sqrt() + SD_FLOOR_M + SD_FRACTION * mean.abs();
    Some(VisualStep {
        step_m: mean,
        sd_m: sd,
        tracks: inliers.len(),
    })
}

fn median(v: &mut [f64]) -> f64 {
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

    #[test]
    fn robust_step_ignores_a_minority_of_wild_tracks() {
        let mut s: Vec<f64> = (0..40)
            .map(|i| 0.04 + 0.001 * ((i % 5) as f64 - 2.0))
            .collect();
        s.extend([0.5, -0.3, 0.9, 0.0, 0.0]);
        let v = robust_step(&mut s, 12).unwrap();
        assert!((v.step_m - 0.04).abs() < 0.002, "{v:?}");
        assert!(v.tracks == 40);
    }

    #[test]
    fn too_few_tracks_give_no_step() {
        let mut s = vec![0.04; 5];
        assert!(robust_step(&mut s, 12).is_none());
    }
}
