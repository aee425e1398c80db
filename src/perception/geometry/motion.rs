//! The camera's motion between two views from the whole frame: Lucas–Kanade tracks of the
//! wall's corners all round the picture ([`frame_flow`]), and the direction of travel fitted
//! to them together with a small rotation of the camera ([`fit_sway`]).
//!
//! Why the whole frame's tracks: the direction of travel is the epipole, the point every
//! track of a forward-moving camera points away from. ORB keypoints sit on their pyramid's
//! grid (a pixel or more coarse) and on the pipe's repetitive wall few frame matches meet
//! the 1 px threshold, so the fit fell back on the box's own matches, a small patch on one
//! side of the picture that leaves the epipole free along the flow: 1–9° off on the
//! synthetic pairs, the largest error of the range (docs/defects-geometry.md). Tracks all
//! round the vanishing point, at every depth, pin it down.
//!
//! Why a rotation: a real robot's camera sways as it drives (the synthetic rig's yaw and
//! pitch random-walk by 0.1–0.3° between frames a decimetre apart), and 0.25° is a pixel at
//! fx 230, a tenth of a defect's parallax. The tunnel view separates the two: a rotation
//! moves every point by nearly the same few pixels, the travel moves each by its inverse
//! depth along its ray from the epipole. The rotation is regularised towards none (a prior
//! of [`TwoViewParams::sway_prior_deg`] per axis), so pairs that cannot tell them apart
//! keep the pure translation, and one above [`TwoViewParams::max_rotation_deg`] is refused
//! by the caller.

use nalgebra::{Matrix3, SMatrix, SVector, Vector3};
use opencv::core::{self, Mat, Point2f, Size, TermCriteria, Vector};
use opencv::prelude::*;

use super::two_view::{TwoViewFailure, TwoViewParams};
use super::CameraModel;

/// Forward–backward disagreement above which a track is dropped, pixels.
const FB_MAX_PX: f32 = 0.3;

/// The wall's texture with the lamp's fall-off taken out (a difference of Gaussians): the
/// lamp travels with the camera, so its bright centre stands still in the picture and
/// tracks on the raw grey frame stick to it.
fn texture(grey: &Mat) -> opencv::Result<Mat> {
    let (mut fine, mut coarse, mut out) = (Mat::default(), Mat::default(), Mat::default());
    opencv::imgproc::gaussian_blur_def(grey, &mut fine, Size::new(0, 0), 0.8)?;
    opencv::imgproc::gaussian_blur_def(&fine, &mut coarse, Size::new(0, 0), 5.0)?;
    core::add_weighted(&fine, 4.0, &coarse, -4.0, 128.0, &mut out, -1)?;
    Ok(out)
}

fn lucas_kanade(
    from: &Mat,
    to: &Mat,
    pts: &Vector<Point2f>,
) -> opencv::Result<(Vector<Point2f>, Vector<u8>)> {
    let mut next = Vector::<Point2f>::new();
    let mut status = Vector::<u8>::new();
    let mut err = Vector::<f32>::new();
    let criteria = TermCriteria::new(core::TermCriteria_COUNT + core::TermCriteria_EPS, 30, 0.01)?;
    // Near the picture's edge a wall point a few decimetres away moves tens of pixels
    // between views: three pyramid levels.
    opencv::video::calc_optical_flow_pyr_lk(
        from,
        to,
        pts,
        &mut next,
        &mut status,
        &mut err,
        Size::new(15, 15),
        3,
        criteria,
        0,
        1e-4,
    )?;
    Ok((next, status))
}

/// What the pipe's wall predicts of the flow between two views a known distance apart: a
/// wall point r pixels from the vanishing point is f·R/r ahead (R the bore's radius), so
/// after the camera drove b towards it it shows at s·r, s = 1 / (1 − b·r / (f·R)): the
/// second view is the first zoomed about the vanishing point, more at the picture's rim.
/// Lucas–Kanade follows a few pixels and a few % of scale; beyond 0.15 m of travel the
/// wall's points near the rim move tens of pixels and grow by a third, and most tracks were
/// lost (1.5 m ahead, 0.30 m apart: 16 of 400 corners kept, measured). Tracking into the
/// second view unzoomed by this prediction leaves only what the prediction got wrong (the
/// true vanishing point, the camera's offset and sway, the defect's relief), and every
/// tracked point is mapped back through the same zoom, so the prediction sets where the
/// search starts, never where a point ends up.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WallZoom {
    /// The vanishing point of the pipe's axis, pixels.
    pub centre_px: (f64, f64),
    /// b / (f·R): the zoom's growth per pixel from the centre.
    pub per_px: f64,
}

/// Largest b·r / (f·R) the zoom is applied at (a scale of 3): nearer wall has passed the
/// camera or grown past any match.
const ZOOM_MAX_KR: f64 = 2.0 / 3.0;

impl WallZoom {
    /// The zoom for a camera near the axis of a bore of `radius_m`, `travelled_m` between the
    /// views, its vanishing point at the principal point.
    pub fn of(cam: &CameraModel, radius_m: f64, travelled_m: f64) -> Option<WallZoom> {
        let f_px = 0.5 * (cam.fx + cam.fy);
        let per_px = travelled_m / (f_px * radius_m);
        (per_px.is_finite() && per_px > 0.0).then_some(WallZoom {
            centre_px: (cam.cx, cam.cy),
            per_px,
        })
    }

    /// Where the second view shows the wall point the first shows at (x, y); None past
    /// [`ZOOM_MAX_KR`].
    pub fn forward(&self, x: f64, y: f64) -> Option<(f64, f64)> {
        let (dx, dy) = (x - self.centre_px.0, y - self.centre_px.1);
        let kr = self.per_px * dx.hypot(dy);
        (kr <= ZOOM_MAX_KR).then(|| {
            let s = 1.0 / (1.0 - kr);
            (self.centre_px.0 + s * dx, self.centre_px.1 + s * dy)
        })
    }

    /// The second view's texture resampled into the first view's geometry.
    fn unzoom(&self, second: &Mat) -> opencv::Result<Mat> {
        let size = second.size()?;
        let mut mx = Mat::new_size_with_default(size, core::CV_32F, 0.into())?;
        let mut my = Mat::new_size_with_default(size, core::CV_32F, 0.into())?;
        for y in 0..size.height {
            for x in 0..size.width {
                // Past the zoom's reach: sampled outside the frame (mid-grey, no texture).
                let (u, v) = self.forward(x as f64, y as f64).unwrap_or((-10.0, -10.0));
                *mx.at_2d_mut::<f32>(y, x)? = u as f32;
                *my.at_2d_mut::<f32>(y, x)? = v as f32;
            }
        }
        let mut out = Mat::default();
        opencv::imgproc::remap(
            second,
            &mut out,
            &mx,
            &my,
            opencv::imgproc::INTER_LINEAR,
            core::BORDER_CONSTANT,
            core::Scalar::all(128.0),
        )?;
        Ok(out)
    }
}

/// Corners of the first view's wall texture tracked into the second, kept when tracking
/// back lands within [`FB_MAX_PX`] of where it started (pixels as in the frames). With a
/// `zoom`, tracked into the second view unzoomed by it (see [`WallZoom`]).
pub fn frame_flow(
    first: &Mat,
    second: &Mat,
    max_corners: i32,
    zoom: Option<&WallZoom>,
) -> Result<(Vec<Point2f>, Vec<Point2f>), TwoViewFailure> {
    let t1 = texture(first)?;
    let t2 = match zoom {
        Some(z) => z.unzoom(&texture(second)?)?,
        None => texture(second)?,
    };
    let mut corners = Vector::<Point2f>::new();
    opencv::imgproc::good_features_to_track(
        &t1,
        &mut corners,
        max_corners,
        0.01,
        5.0,
        &core::no_array(),
        5,
        false,
        0.04,
    )?;
    if corners.is_empty() {
        return Ok((Vec::new(), Vec::new()));
    }
    let (ahead, ok) = lucas_kanade(&t1, &t2, &corners)?;
    let (back, ok_back) = lucas_kanade(&t2, &t1, &ahead)?;
    let (w2, h2) = (second.cols() as f64, second.rows() as f64);
    let (mut p1, mut p2) = (Vec::new(), Vec::new());
    for i in 0..corners.len() {
        let (a, b, c) = (corners.get(i)?, ahead.get(i)?, back.get(i)?);
        if !(ok.get(i)? == 1 && ok_back.get(i)? == 1 && (a.x - c.x).hypot(a.y - c.y) <= FB_MAX_PX) {
            continue;
        }
        let at = match zoom {
            Some(z) => z.forward(b.x as f64, b.y as f64),
            None => Some((b.x as f64, b.y as f64)),
        };
        if let Some((x, y)) = at.filter(|(x, y)| *x >= 0.0 && *y >= 0.0 && *x < w2 && *y < h2) {
            p1.push(a);
            p2.push(Point2f::new(x as f32, y as f32));
        }
    }
    Ok((p1, p2))
}

/// The radii searched for a joint ring to mask, as fractions of the frame's half-size:
/// every ring in view, from the far ones near the vanishing point to the one about to pass
/// the picture's corners (wider than the band where a ring is counted as a joint).
const JOINT_MASK_RADII_FRAC: [f64; 2] = [0.15, 1.2];
/// A track within this fraction of the ring's radius of its circle (at least
/// [`JOINT_MASK_MIN_PX`]) is taken to lie on the ring.
const JOINT_MASK_BAND_FRAC: f64 = 0.1;
const JOINT_MASK_MIN_PX: f64 = 6.0;

/// The tracks of [`frame_flow`] without those on a joint ring found in the first frame by
/// the ring detector (`ring`: the profile's parameters): a frame with no ring keeps all.
///
/// Why: a joint in view is a circle of strong edges round the vanishing point, and its
/// corners are corners of an edge, free to slide along it (the aperture problem). Sliding
/// round a circle about the epipole is what a small turn of the camera does to them, so the
/// sway fit found 0.1–0.5° of rotation where the camera did not turn and the direction of
/// travel compensated it: the 1–2 m ranges' 2–7 % error. Dropping these tracks (found by
/// the detector, no truth) took the 14 dev seeds' 1–2 m medians to 1.1–2.8 %
/// (docs/defects-geometry.md, seventeenth session).
pub fn off_joint_ring(
    first: &Mat,
    (p1, p2): (Vec<Point2f>, Vec<Point2f>),
    ring: &crate::profile::RingParams,
) -> Result<(Vec<Point2f>, Vec<Point2f>), TwoViewFailure> {
    let half = 0.5 * first.rows().min(first.cols()) as f64;
    let [lo, hi] = JOINT_MASK_RADII_FRAC;
    let found =
        crate::perception::ring::RingDetector::new(ring).detect(first, lo * half, hi * half)?;
    let Some(c) = found.map(|o| o.circle) else {
        return Ok((p1, p2));
    };
    let band = (JOINT_MASK_BAND_FRAC * c.r).max(JOINT_MASK_MIN_PX);
    let off_ring = |p: &Point2f| ((p.x as f64 - c.cx).hypot(p.y as f64 - c.cy) - c.r).abs() > band;
    Ok(p1.into_iter().zip(p2).filter(|(a, _)| off_ring(a)).unzip())
}

/// A rotation vector (axis × angle, radians) as a matrix (Rodrigues).
pub fn rotation(w: &Vector3<f64>) -> Matrix3<f64> {
    nalgebra::Rotation3::new(*w).into_inner()
}

/// The fitted motion x₂ = R x₁ + t (|t| = 1), and which matches agree with it.
pub struct SwayFit {
    pub r: Matrix3<f64>,
    pub t: Vector3<f64>,
    pub keep: Vec<bool>,
    /// Standard deviation of the direction of travel, radians (its larger axis).
    pub travel_sd_rad: f64,
}

/// Pixel distance of each second-view point from its epipolar line under (R, t).
fn distances(
    rays: &[(Vector3<f64>, Vector3<f64>)],
    r: &Matrix3<f64>,
    t: &Vector3<f64>,
    f_px: f64,
) -> Vec<f64> {
    rays.iter()
        .map(|(a, b)| {
            let l = t.cross(&(r * a));
            let n = l.x.hypot(l.y);
            if n > 0.0 {
                (b.dot(&l) / b.z / n) * f_px
            } else {
                f64::INFINITY
            }
        })
        .collect()
}

/// The motion at parameters `x` about (R₀, t₀): rotation vector x[0..3] applied after R₀,
/// t₀ tilted by x[3], x[4] along two directions perpendicular to it.
fn motion_at(
    x: &SVector<f64, 5>,
    r0: &Matrix3<f64>,
    t0: &Vector3<f64>,
    basis: &(Vector3<f64>, Vector3<f64>),
) -> (Matrix3<f64>, Vector3<f64>) {
    let r = rotation(&Vector3::new(x[0], x[1], x[2])) * r0;
    let t = (t0 + basis.0 * x[3] + basis.1 * x[4]).normalize();
    (r, t)
}

fn perpendicular_basis(t: &Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
    let helper = if t.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    let u = t.cross(&helper).normalize();
    (u, t.cross(&u).normalize())
}

/// Gauss–Newton on the kept matches' epipolar distances (Huber-weighted at `huber_px`) and
/// the rotation prior, from (R₀, t₀). Returns the refined motion and the standard deviation
/// of its direction of travel (radians, the larger axis), from the last step's normal
/// equations scaled by the residuals' spread.
fn refine(
    rays: &[(Vector3<f64>, Vector3<f64>)],
    keep: &[bool],
    (r0, t0): (Matrix3<f64>, Vector3<f64>),
    f_px: f64,
    (huber_px, prior_rad): (f64, f64),
) -> (Matrix3<f64>, Vector3<f64>, f64) {
    let used: Vec<(Vector3<f64>, Vector3<f64>)> = rays
        .iter()
        .zip(keep)
        .filter(|(_, k)| **k)
        .map(|(r, _)| *r)
        .collect();
    let (mut r, mut t) = (r0, t0);
    let mut sd_rad = f64::INFINITY;
    for _ in 0..8 {
        let basis = perpendicular_basis(&t);
        let at = |x: &SVector<f64, 5>| motion_at(x, &r, &t, &basis);
        let zero = SVector::<f64, 5>::zeros();
        let base = distances(&used, &r, &t, f_px);
        let weights: Vec<f64> = base
            .iter()
            .map(|d| {
                if d.abs() <= huber_px {
                    1.0
                } else {
                    huber_px / d.abs()
                }
            })
            .collect();
        let mut jtj = SMatrix::<f64, 5, 5>::zeros();
        let mut jtr = SVector::<f64, 5>::zeros();
        let (mut sum_sq, mut n) = (0.0, 0usize);
        let h = 1e-6;
        let mut cols: Vec<Vec<f64>> = Vec::with_capacity(5);
        for k in 0..5 {
            let mut x = zero;
            x[k] = h;
            let (rk, tk) = at(&x);
            let moved = distances(&used, &rk, &tk, f_px);
            cols.push(moved.iter().zip(&base).map(|(m, b)| (m - b) / h).collect());
        }
        for (i, (d, w)) in base.iter().zip(&weights).enumerate() {
            if !d.is_finite() {
                continue;
            }
            let j = SVector::<f64, 5>::from_fn(|k, _| cols[k][i]);
            jtj += j * j.transpose() * *w;
            jtr += j * *d * *w;
            sum_sq += w * d * d;
            n += 1;
        }
        // The prior, on the whole rotation away from none: each axis costs (angle / prior)²,
        // in the units of a pixel of epipolar distance squared.
        let w_now = nalgebra::Rotation3::from_matrix_unchecked(r).scaled_axis();
        let prior = 1.0 / (prior_rad * prior_rad);
        for (k, w) in w_now.iter().enumerate() {
            jtj[(k, k)] += prior;
            jtr[k] += w * prior;
        }
        let Some(inv) = jtj.try_inverse() else {
            break;
        };
        if n > 5 {
            let var_px2 = sum_sq / (n - 5) as f64;
            let tilt = inv.fixed_view::<2, 2>(3, 3) * var_px2;
            let sym =
                nalgebra::Matrix2::new(tilt[(0, 0)], tilt[(0, 1)], tilt[(0, 1)], tilt[(1, 1)]);
            sd_rad = sym.symmetric_eigenvalues().max().max(0.0).sqrt();
        }
        let step = -(inv * jtr);
        let (rn, tn) = at(&step);
        (r, t) = (rn, tn);
        if step.norm() < 1e-9 {
            break;
        }
    }
    (r, t, sd_rad)
}

/// The direction of travel and a small rotation fitted to the matches (undistorted pixels),
/// starting from the pure translation `t0` (x₂ = x₁ + t₀): two rounds of refitting on the
/// matches within [`TwoViewParams::ransac_px`] of the current motion.
pub fn fit_sway(
    p1: &[Point2f],
    p2: &[Point2f],
    cam: &CameraModel,
    t0: Vector3<f64>,
    params: &TwoViewParams,
) -> SwayFit {
    let ki = cam.k_inverse();
    let ray = |p: &Point2f| ki * Vector3::new(p.x as f64, p.y as f64, 1.0);
    let rays: Vec<(Vector3<f64>, Vector3<f64>)> =
        p1.iter().zip(p2).map(|(a, b)| (ray(a), ray(b))).collect();
    let f_px = 0.5 * (cam.fx + cam.fy);
    let prior_rad = params.sway_prior_deg.to_radians();
    let (mut r, mut t) = (Matrix3::identity(), t0);
    // A rotation of a few tenths of a degree moves points by a pixel or two: start from
    // the matches a looser threshold keeps, tighten once the rotation is in the model.
    let mut threshold = 3.0 * params.ransac_px;
    let mut keep = vec![false; rays.len()];
    let mut travel_sd_rad = f64::INFINITY;
    for _ in 0..3 {
        keep = distances(&rays, &r, &t, f_px)
            .iter()
            .map(|d| d.abs() <= threshold)
            .collect();
        (r, t, travel_sd_rad) = refine(&rays, &keep, (r, t), f_px, (params.ransac_px, prior_rad));
        threshold = params.ransac_px;
    }
    keep = distances(&rays, &r, &t, f_px)
        .iter()
        .map(|d| d.abs() <= params.ransac_px)
        .collect();
    SwayFit {
        r,
        t,
        keep,
        travel_sd_rad,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const CAM: CameraModel = super::super::TEST_CAM;

    /// Wall points all round a pipe of radius 0.225 m, 0.3–3 m ahead, seen before and after
    /// the camera moved 0.1 m forwards and turned by `turn` (rotation vector, radians).
    fn tunnel(turn: Vector3<f64>) -> (Vec<Point2f>, Vec<Point2f>) {
        let r = rotation(&turn);
        let (mut a, mut b) = (Vec::new(), Vec::new());
        let proj = |p: &Vector3<f64>| {
            Point2f::new(
                (CAM.cx + CAM.fx * p.x / p.z) as f32,
                (CAM.cy + CAM.fy * p.y / p.z) as f32,
            )
        };
        for i in 0..240 {
            let ang = i as f64 * 0.37;
            let z = 0.3 + (i % 17) as f64 * 0.16;
            let x1 = Vector3::new(0.225 * ang.cos(), 0.225 * ang.sin() + 0.02, z);
            let x2 = r * (x1 - Vector3::new(0.0, 0.0, 0.1));
            let (u1, u2) = (proj(&x1), proj(&x2));
            let inside = |p: &Point2f| p.x >= 0.0 && p.y >= 0.0 && p.x < 320.0 && p.y < 240.0;
            if x2.z > 0.05 && inside(&u1) && inside(&u2) {
                a.push(u1);
                b.push(u2);
            }
        }
        (a, b)
    }

    #[test]
    fn the_wall_zoom_predicts_where_a_wall_point_moves() {
        // A camera on the axis of a bore of 0.225 m driving 0.3 m: wall points 0.5–3 m
        // ahead all round land where the zoom puts them, to a thousandth of a pixel.
        let zoom = WallZoom::of(&CAM, 0.225, 0.3).unwrap();
        let f = 0.5 * (CAM.fx + CAM.fy);
        let proj = |p: &Vector3<f64>| (CAM.cx + f * p.x / p.z, CAM.cy + f * p.y / p.z);
        for i in 0..24 {
            let ang = i as f64 * 0.9;
            let z = 0.5 + 0.11 * i as f64;
            let p = Vector3::new(0.225 * ang.cos(), 0.225 * ang.sin(), z);
            let (a, b) = (proj(&p), proj(&(p - Vector3::new(0.0, 0.0, 0.3))));
            match zoom.forward(a.0, a.1) {
                Some(got) => assert!(
                    (got.0 - b.0).hypot(got.1 - b.1) < 1e-3,
                    "{z} m ahead: {got:?} against {b:?}"
                ),
                // Only wall that grows more than threefold is out of the zoom's reach.
                None => assert!(z / (z - 0.3) > 3.0, "{z} m ahead refused"),
            }
        }
    }

    #[test]
    fn a_quarter_degree_of_sway_is_recovered_and_none_stays_none() {
        let params = TwoViewParams::default();
        for turn_deg in [[0.0, 0.0, 0.0], [0.25, -0.15, 0.1], [-0.3, 0.2, 0.0]] {
            let w = Vector3::from(turn_deg).map(f64::to_radians);
            let (a, b) = tunnel(w);
            assert!(a.len() > 100, "{} points", a.len());
            // Start from the pure translation a little off, as RANSAC would give it.
            let fit = fit_sway(
                &a,
                &b,
                &CAM,
                Vector3::new(0.02, -0.01, -1.0).normalize(),
                &params,
            );
            let got = nalgebra::Rotation3::from_matrix_unchecked(fit.r).scaled_axis();
            assert!(
                (got - w).norm().to_degrees() < 0.05,
                "turn {turn_deg:?}: got {:?}°",
                got.map(f64::to_degrees)
            );
            let travel = -(fit.r.transpose() * fit.t);
            assert!(
                // Measured 0.2° with the quarter-degree turn: rotation and travel still
                // trade off a little on this point set (the prior pulls the roll).
                travel.angle(&Vector3::z()).to_degrees() < 0.3,
                "turn {turn_deg:?}: travel {travel:?}"
            );
            assert!(fit.keep.iter().filter(|k| **k).count() * 10 >= a.len() * 9);
        }
    }

    /// A 320×240 wall of noise, lit towards the rim, with a dark joint groove of radius 70
    /// about (165, 115) when `ring`.
    fn wall_frame(ring: bool) -> Mat {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
        let mut m =
            Mat::new_rows_cols_with_default(240, 320, core::CV_8UC1, core::Scalar::all(0.0))
                .unwrap();
        let data = m.data_bytes_mut().unwrap();
        for y in 0..240 {
            for x in 0..320 {
                let d = ((x as f64 - 160.0).powi(2) + (y as f64 - 120.0).powi(2)).sqrt();
                let lit = 40.0 + 140.0 * (d / 160.0).min(1.0);
                data[y * 320 + x] = (lit + rng.gen_range(-12.0..12.0)) as u8;
            }
        }
        if ring {
            opencv::imgproc::circle(
                &mut m,
                core::Point::new(165, 115),
                70,
                core::Scalar::all(15.0),
                3,
                opencv::imgproc::LINE_8,
                0,
            )
            .unwrap();
        }
        m
    }

    #[test]
    fn tracks_on_a_joint_ring_in_view_are_dropped_and_no_others() {
        // Tracks every 20° on the ring (radius 70), and on circles 20 px inside and outside
        // it; the second view's points the first's scaled by 1.01 (any motion will do: only
        // the first view's place decides).
        let mut p1 = Vec::new();
        for r in [50.0f32, 70.0, 90.0] {
            for k in 0..18 {
                let a = (k as f32 * 20.0).to_radians();
                p1.push(Point2f::new(165.0 + r * a.cos(), 115.0 + r * a.sin()));
            }
        }
        let p2: Vec<Point2f> = p1
            .iter()
            .map(|p| Point2f::new(p.x * 1.01, p.y * 1.01))
            .collect();
        let ring = crate::profile::RingParams::default();
        let (k1, k2) = off_joint_ring(&wall_frame(true), (p1.clone(), p2.clone()), &ring).unwrap();
        assert_eq!(k1.len(), 36, "kept {k1:?}");
        assert_eq!(k1.len(), k2.len());
        for (a, b) in k1.iter().zip(&k2) {
            let r = (a.x - 165.0).hypot(a.y - 115.0);
            assert!((r - 70.0).abs() > 10.0, "a track on the ring kept: {a:?}");
            let i = p1.iter().position(|p| p == a).unwrap();
            assert_eq!(*b, p2[i], "the second view's point of {a:?} is its own");
        }
        let (all, _) = off_joint_ring(&wall_frame(false), (p1.clone(), p2), &ring).unwrap();
        assert_eq!(all, p1, "a wall with no ring keeps every track");
    }
}
