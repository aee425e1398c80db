//! The box's points matched along their known epipolar lines. Once the direction of travel
//! is fitted from the whole frame (the robot drives without turning, so the motion is a pure
//! translation), a point x₁ of the first view can only reappear on the ray from the epipole
//! e (the image of the direction of travel) through x₁: x₂ = e + s·(x₁ − e), with
//! s = Z / (Z − b·d_z) > 1 for a point at depth Z when the camera moved b towards it. Each
//! edge point inside the box is searched along that ray by normalised cross-correlation of
//! its patch, the patch warped by the scale the candidate implies (the defect grows between
//! the views), and the best candidate placed to a fraction of a pixel by a parabola. Points
//! whose gradient runs along the ray (nothing to lock onto), weak or ambiguous peaks are
//! dropped, never guessed.

use nalgebra::{Matrix3, Vector3};
use opencv::core::{self, Mat, Point2f};
use opencv::imgproc;
use opencv::prelude::*;

use super::two_view::{TwoViewFailure, TwoViewParams};
use super::{CameraModel, PixelBox};

/// Half the correlated patch's side, pixels (an 11 × 11 patch).
const HALF: i32 = 5;
/// Search step along the ray, pixels of displacement.
const STEP_PX: f64 = 0.5;

/// A grey 8-bit frame read as floats with bilinear sampling.
struct Image<'a> {
    data: &'a [u8],
    width: usize,
    height: usize,
}

impl<'a> Image<'a> {
    fn of(m: &'a Mat) -> Result<Image<'a>, TwoViewFailure> {
        if !m.is_continuous() {
            return Err(TwoViewFailure::BadInput(
                "a frame is not one continuous block of pixels".into(),
            ));
        }
        Ok(Image {
            data: m.data_bytes()?,
            width: m.cols() as usize,
            height: m.rows() as usize,
        })
    }

    fn px(&self, x: usize, y: usize) -> f64 {
        self.data[y * self.width + x] as f64
    }

    /// Bilinear sample; None outside the image.
    fn at(&self, x: f64, y: f64) -> Option<f64> {
        if !(x >= 0.0 && y >= 0.0) {
            return None;
        }
        let (x0, y0) = (x.floor() as usize, y.floor() as usize);
        if x0 + 1 >= self.width || y0 + 1 >= self.height {
            return None;
        }
        let (fx, fy) = (x - x0 as f64, y - y0 as f64);
        let top = self.px(x0, y0) * (1.0 - fx) + self.px(x0 + 1, y0) * fx;
        let bottom = self.px(x0, y0 + 1) * (1.0 - fx) + self.px(x0 + 1, y0 + 1) * fx;
        Some(top * (1.0 - fy) + bottom * fy)
    }
}

/// The first view's patch around a point, zero-mean and unit-norm (None when flat).
fn template(img: &Image<'_>, x: f64, y: f64) -> Option<Vec<f64>> {
    let mut v = Vec::with_capacity(((2 * HALF + 1) * (2 * HALF + 1)) as usize);
    for dy in -HALF..=HALF {
        for dx in -HALF..=HALF {
            v.push(img.at(x + dx as f64, y + dy as f64)?);
        }
    }
    normalised(v)
}

fn normalised(mut v: Vec<f64>) -> Option<Vec<f64>> {
    let mean = v.iter().sum::<f64>() / v.len() as f64;
    v.iter_mut().for_each(|x| *x -= mean);
    let norm = v.iter().map(|x| x * x).sum::<f64>().sqrt();
    if norm < 1e-6 * v.len() as f64 + 4.0 {
        return None;
    }
    v.iter_mut().for_each(|x| *x /= norm);
    Some(v)
}

/// The warp a candidate implies: centre `c`, scale `s` across the ray and `s_radial` along
/// it (unit direction `u`), applied to the template's pixel offsets.
struct Warp {
    c: (f64, f64),
    s: f64,
    s_radial: f64,
    u: (f64, f64),
}

fn ncc_at(img: &Image<'_>, tpl: &[f64], w: &Warp) -> Option<f64> {
    let mut v = Vec::with_capacity(tpl.len());
    for dy in -HALF..=HALF {
        for dx in -HALF..=HALF {
            let (dx, dy) = (dx as f64, dy as f64);
            // Split the offset into along-ray and across-ray parts, scale each.
            let along = dx * w.u.0 + dy * w.u.1;
            let (ax, ay) = (along * w.u.0, along * w.u.1);
            let (cx, cy) = (dx - ax, dy - ay);
            let x = w.c.0 + w.s_radial * ax + w.s * cx;
            let y = w.c.1 + w.s_radial * ay + w.s * cy;
            v.push(img.at(x, y)?);
        }
    }
    let v = normalised(v)?;
    Some(v.iter().zip(tpl).map(|(a, b)| a * b).sum())
}

/// Where to search: the epipole (pixels, undistorted), the range of s, and the infinite
/// homography K·R·K⁻¹ of the camera's rotation between the views (identity for a pure
/// translation): a first-view point x₁ is searched on the ray from the epipole through
/// H·x₁, where it would show had the camera only turned.
pub struct Epipolar {
    pub epipole: (f64, f64),
    pub s_min: f64,
    pub s_max: f64,
    pub h: Matrix3<f64>,
}

impl Epipolar {
    /// For a camera that moved `travelled_m` along the unit direction `d` (first camera's
    /// frame, d_z > 0: towards the scene), points between `near_m` and `far_m` deep.
    pub fn of(
        cam: &CameraModel,
        d: &Vector3<f64>,
        travelled_m: f64,
        near_m: f64,
        far_m: f64,
    ) -> Option<Epipolar> {
        let bz = travelled_m * d.z;
        if d.z <= 0.05 || bz <= 0.0 {
            return None;
        }
        let e = (cam.fx * d.x / d.z + cam.cx, cam.fy * d.y / d.z + cam.cy);
        let s_of = |z: f64| z / (z - bz);
        let near = near_m.max(bz * 1.05);
        Some(Epipolar {
            epipole: e,
            s_min: s_of(far_m.max(near * 1.01)),
            s_max: s_of(near),
            h: Matrix3::identity(),
        })
    }

    /// The same search for a camera that also turned by `r` (x₂ = R x₁ + t): `d` is then
    /// the travel seen from the second view's orientation, R·(first-frame direction).
    pub fn rotated(mut self, cam: &CameraModel, r: &Matrix3<f64>) -> Epipolar {
        let k = Matrix3::new(cam.fx, 0.0, cam.cx, 0.0, cam.fy, cam.cy, 0.0, 0.0, 1.0);
        self.h = k * r * cam.k_inverse();
        self
    }

    /// Where the ray of first-view point `p` starts from: H·p.
    fn origin(&self, p: (f64, f64)) -> (f64, f64) {
        let q = self.h * Vector3::new(p.0, p.1, 1.0);
        (q.x / q.z, q.y / q.z)
    }
}

/// One point's search: the best s along its ray, or None.
fn search_point(
    first: &Image<'_>,
    second: &Image<'_>,
    p: (f64, f64),
    ep: &Epipolar,
    params: &TwoViewParams,
) -> Option<Point2f> {
    let (ex, ey) = ep.epipole;
    let o = ep.origin(p);
    let (rx, ry) = (o.0 - ex, o.1 - ey);
    let r = rx.hypot(ry);
    if r < 3.0 * HALF as f64 {
        return None;
    }
    let tpl = template(first, p.0, p.1)?;
    let u = (rx / r, ry / r);
    let ds = STEP_PX / r;
    let n = ((ep.s_max - ep.s_min) / ds).ceil() as usize + 1;
    // Two warps: a patch facing the camera grows by s both ways; one on the pipe's wall
    // (depth ∝ 1 / image radius about the epipole) grows by s² along the ray.
    let mut best: Option<(f64, usize, bool)> = None;
    let mut scores = [vec![f64::NAN; n], vec![f64::NAN; n]];
    for (wi, wall) in [false, true].into_iter().enumerate() {
        for (i, score) in scores[wi].iter_mut().enumerate() {
            let s = ep.s_min + i as f64 * ds;
            let w = Warp {
                c: (ex + s * rx, ey + s * ry),
                s,
                s_radial: if wall { s * s } else { s },
                u,
            };
            if let Some(v) = ncc_at(second, &tpl, &w) {
                *score = v;
                if best.is_none_or(|(b, _, _)| v > b) {
                    best = Some((v, i, wall));
                }
            }
        }
    }
    let (score, i, wall) = best?;
    if score < params.epipolar_min_ncc {
        return None;
    }
    let row = &scores[usize::from(wall)];
    // Ambiguity: another peak along the ray almost as good, more than 2 px away.
    let apart = (2.0 / STEP_PX).ceil() as usize;
    let rival = row
        .iter()
        .enumerate()
        .filter(|(j, v)| j.abs_diff(i) > apart && v.is_finite())
        .filter(|(j, v)| {
            let left = j.checked_sub(1).map_or(f64::MIN, |k| row[k]);
            let right = row.get(j + 1).copied().unwrap_or(f64::MIN);
            **v >= left.max(if right.is_nan() { f64::MIN } else { right })
        })
        .map(|(_, v)| *v)
        .fold(f64::MIN, f64::max);
    if rival > score - params.epipolar_uniqueness {
        return None;
    }
    let frac = match (i.checked_sub(1).map(|k| row[k]), row.get(i + 1)) {
        (Some(m), Some(&p)) if m.is_finite() && p.is_finite() => {
            let den = m - 2.0 * score + p;
            if den.abs() > 1e-12 {
                (0.5 * (m - p) / den).clamp(-0.5, 0.5)
            } else {
                0.0
            }
        }
        // A peak at the end of the searched range is no peak.
        _ => return None,
    };
    let s = ep.s_min + (i as f64 + frac) * ds;
    Some(Point2f::new((ex + s * rx) as f32, (ey + s * ry) as f32))
}

/// The edge points of the first view's box worth searching: Canny edges (thresholds as
/// `canny`) whose gradient has a component along the ray (an edge lying along the ray
/// slides along it), the strongest per cell of a grid, at most
/// [`TwoViewParams::epipolar_points`].
fn candidates(
    grey: &Mat,
    bbox: PixelBox,
    ep: &Epipolar,
    canny: (f64, f64),
    params: &TwoViewParams,
) -> Result<Vec<(f64, f64)>, TwoViewFailure> {
    let (w, h) = (grey.cols(), grey.rows());
    let rect = bbox.rect(w, h);
    let mut edges = Mat::default();
    imgproc::canny(grey, &mut edges, canny.0, canny.1, 3, true)?;
    let (mut gx, mut gy) = (Mat::default(), Mat::default());
    imgproc::sobel_def(grey, &mut gx, core::CV_32F, 1, 0)?;
    imgproc::sobel_def(grey, &mut gy, core::CV_32F, 0, 1)?;
    let cell = params.epipolar_cell_px.max(1);
    let mut best: std::collections::HashMap<(i32, i32), (f64, (f64, f64))> =
        std::collections::HashMap::new();
    for y in rect.y..rect.y + rect.height {
        for x in rect.x..rect.x + rect.width {
            if *edges.at_2d::<u8>(y, x)? == 0 {
                continue;
            }
            let (dx, dy) = (
                *gx.at_2d::<f32>(y, x)? as f64,
                *gy.at_2d::<f32>(y, x)? as f64,
            );
            let o = ep.origin((x as f64, y as f64));
            let (rx, ry) = (o.0 - ep.epipole.0, o.1 - ep.epipole.1);
            let (g, r) = (dx.hypot(dy), rx.hypot(ry));
            if g <= 0.0 || r <= 0.0 {
                continue;
            }
            // |cos| of the angle between the gradient and the ray: the texture's change
            // along the ray, which is what locates a point along it.
            let along = ((dx * rx + dy * ry) / (g * r)).abs();
            if along < params.epipolar_min_cos {
                continue;
            }
            let key = (x / cell, y / cell);
            let score = g * along;
            if best.get(&key).is_none_or(|(s, _)| score > *s) {
                best.insert(key, (score, (x as f64, y as f64)));
            }
        }
    }
    let mut pts: Vec<(f64, (f64, f64))> = best.into_values().collect();
    pts.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1 .0.total_cmp(&b.1 .0)));
    pts.truncate(params.epipolar_points);
    Ok(pts.into_iter().map(|(_, p)| p).collect())
}

/// The box's points in the first view and their matches in the second, both undistorted
/// frames, searched along the epipolar lines of the fitted direction of travel `d`.
pub fn box_matches(
    first: &Mat,
    second: &Mat,
    bbox: PixelBox,
    canny: (f64, f64),
    ep: &Epipolar,
    params: &TwoViewParams,
) -> Result<(Vec<Point2f>, Vec<Point2f>), TwoViewFailure> {
    let pts = candidates(first, bbox, ep, canny, params)?;
    if pts.len() < params.min_edge_px.min(params.min_matches) {
        return Err(TwoViewFailure::TooFewEdges {
            view: 1,
            found: pts.len(),
            needed: params.min_edge_px.min(params.min_matches),
        });
    }
    let (a, b) = (Image::of(first)?, Image::of(second)?);
    let (mut p1, mut p2) = (Vec::new(), Vec::new());
    for p in pts {
        if let Some(q) = search_point(&a, &b, p, ep, params) {
            p1.push(Point2f::new(p.0 as f32, p.1 as f32));
            p2.push(q);
        }
    }
    Ok((p1, p2))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_textured_patch_is_found_at_the_scale_it_grew_by() {
        // A blob pattern in view 1; view 2 is view 1 scaled by 1.2 about the epipole.
        let (w, h) = (160, 120);
        let e = (80.0, 60.0);
        let pattern = |x: f64, y: f64| {
            (128.0
                + 60.0 * (x * 0.37).sin() * (y * 0.29).cos()
                + 40.0 * (x * 0.11 + y * 0.07).sin())
            .clamp(0.0, 255.0) as u8
        };
        let mut m1 = Mat::zeros(h, w, core::CV_8UC1).unwrap().to_mat().unwrap();
        let mut m2 = Mat::zeros(h, w, core::CV_8UC1).unwrap().to_mat().unwrap();
        for y in 0..h {
            for x in 0..w {
                *m1.at_2d_mut::<u8>(y, x).unwrap() = pattern(x as f64, y as f64);
                let (sx, sy) = (e.0 + (x as f64 - e.0) / 1.2, e.1 + (y as f64 - e.1) / 1.2);
                *m2.at_2d_mut::<u8>(y, x).unwrap() = pattern(sx, sy);
            }
        }
        let ep = Epipolar {
            epipole: e,
            s_min: 1.01,
            s_max: 1.6,
            h: Matrix3::identity(),
        };
        let params = TwoViewParams::default();
        let (a, b) = (Image::of(&m1).unwrap(), Image::of(&m2).unwrap());
        let mut found = 0;
        for p in [(120.0, 60.0), (40.0, 70.0), (100.0, 90.0), (60.0, 30.0)] {
            if let Some(q) = search_point(&a, &b, p, &ep, &params) {
                let want = (e.0 + 1.2 * (p.0 - e.0), e.1 + 1.2 * (p.1 - e.1));
                let err = (q.x as f64 - want.0).hypot(q.y as f64 - want.1);
                assert!(err < 0.3, "{p:?}: {q:?} vs {want:?}");
                found += 1;
            }
        }
        assert!(found >= 3, "found {found}");
    }
}
