//! Geometry of a defect from the camera alone: its 3-D position from two views of it taken a
//! known distance apart ([`two_view`], as the SCR paper: edges → ORB → F → E → pose →
//! triangulation; over a long baseline the motion composed of short steps, [`chain`]), which two views of a track to use ([`pair`]), how far it reaches into the
//! bore ([`bore`]), and the chessboard calibration that gives the intrinsics all this rests on
//! ([`calibration`]). Inputs are grey frames, pixel boxes and the profile's `[camera]`; nothing
//! here reads a log, a source or a bus, and a failure is a typed result, never a guessed place.

pub mod bore;
pub mod calibration;
pub mod chain;
pub mod epipolar;
pub mod motion;
pub mod pair;
pub mod two_view;

use opencv::core::Mat;

use crate::profile::Camera;

/// An axis-aligned box in image pixels (top-left corner and size), as a detector gives it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PixelBox {
    pub x_px: f64,
    pub y_px: f64,
    pub w_px: f64,
    pub h_px: f64,
}

impl PixelBox {
    pub fn new(x_px: f64, y_px: f64, w_px: f64, h_px: f64) -> PixelBox {
        PixelBox {
            x_px,
            y_px,
            w_px,
            h_px,
        }
    }

    pub fn area_px2(&self) -> f64 {
        self.w_px.max(0.0) * self.h_px.max(0.0)
    }

    /// Whether the box lies inside a `width`×`height` image with `margin_px` to spare.
    pub fn inside(&self, width: i32, height: i32, margin_px: f64) -> bool {
        self.x_px >= margin_px
            && self.y_px >= margin_px
            && self.x_px + self.w_px <= width as f64 - margin_px
            && self.y_px + self.h_px <= height as f64 - margin_px
    }

    /// The box grown by `frac` of its size on every side, clipped to the image: the region
    /// searched for the box's features in a view where the box itself is not known.
    pub fn grown(&self, frac: f64, width: i32, height: i32) -> PixelBox {
        let (dx, dy) = (self.w_px * frac, self.h_px * frac);
        let x0 = (self.x_px - dx).max(0.0);
        let y0 = (self.y_px - dy).max(0.0);
        let x1 = (self.x_px + self.w_px + dx).min(width as f64);
        let y1 = (self.y_px + self.h_px + dy).min(height as f64);
        PixelBox::new(x0, y0, (x1 - x0).max(0.0), (y1 - y0).max(0.0))
    }

    /// Integer pixel rectangle covered by the box (clipped to the image).
    fn rect(&self, width: i32, height: i32) -> opencv::core::Rect {
        let x0 = (self.x_px.floor() as i32).clamp(0, width);
        let y0 = (self.y_px.floor() as i32).clamp(0, height);
        let x1 = ((self.x_px + self.w_px).ceil() as i32).clamp(0, width);
        let y1 = ((self.y_px + self.h_px).ceil() as i32).clamp(0, height);
        opencv::core::Rect::new(x0, y0, x1 - x0, y1 - y0)
    }
}

/// The demo camera at the 320×240 working size, no distortion: the unit tests' camera.
#[cfg(test)]
pub(crate) const TEST_CAM: CameraModel = CameraModel {
    fx: 230.0,
    fy: 230.0,
    cx: 160.0,
    cy: 120.0,
    dist: [0.0; 5],
};

/// The pinhole (and its distortion) of the camera that took a frame, in that frame's pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraModel {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    /// k1 k2 p1 p2 k3, as the profile's `camera.dist`.
    pub dist: [f64; 5],
}

impl CameraModel {
    /// The profile's camera, rescaled from the size it was calibrated at to a frame of
    /// `width_px` (the survey analyses frames scaled to a working width; distortion
    /// coefficients act on normalised coordinates and do not change with the scale).
    pub fn of(cam: &Camera, width_px: i32) -> CameraModel {
        let s = if cam.width > 0 {
            width_px as f64 / cam.width as f64
        } else {
            1.0
        };
        CameraModel {
            fx: cam.fx * s,
            fy: cam.fy * s,
            cx: cam.cx * s,
            cy: cam.cy * s,
            dist: cam.dist,
        }
    }

    pub(crate) fn k_mat(&self) -> opencv::Result<Mat> {
        Mat::from_slice_2d(&[
            [self.fx, 0.0, self.cx],
            [0.0, self.fy, self.cy],
            [0.0, 0.0, 1.0],
        ])
    }

    pub(crate) fn k_inverse(&self) -> nalgebra::Matrix3<f64> {
        nalgebra::Matrix3::new(
            1.0 / self.fx,
            0.0,
            -self.cx / self.fx,
            0.0,
            1.0 / self.fy,
            -self.cy / self.fy,
            0.0,
            0.0,
            1.0,
        )
    }

    fn distorted(&self) -> bool {
        self.dist.iter().any(|d| *d != 0.0)
    }
}
