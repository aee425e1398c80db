//! The baseline of the paper's Table 1: OpenCV Hough circles on the grey frame, with the
//! edge threshold (Canny upper, `param1`) and sensitivity (accumulator, `param2`) exposed.

use super::ring::Circle;
use crate::profile::HoughParams;
use opencv::core::{Mat, Size, Vec3f, Vector};
use opencv::prelude::*;

pub struct HoughDetector {
    params: HoughParams,
    blurred: Mat,
    circles: Vector<Vec3f>,
}

impl HoughDetector {
    pub fn new(params: &HoughParams) -> HoughDetector {
        HoughDetector {
            params: params.clone(),
            blurred: Mat::default(),
            circles: Vector::new(),
        }
    }

    pub fn set_params(&mut self, params: &HoughParams) {
        self.params = params.clone();
    }

    /// The strongest circle with a radius in `[r_lo, r_hi]`, if any.
    pub fn detect(&mut self, grey: &Mat, r_lo: f64, r_hi: f64) -> opencv::Result<Option<Circle>> {
        opencv::imgproc::gaussian_blur(
            grey,
            &mut self.blurred,
            Size::new(5, 5),
            1.5,
            1.5,
            opencv::core::BORDER_DEFAULT,
        )?;
        self.circles.clear();
        opencv::imgproc::hough_circles(
            &self.blurred,
            &mut self.circles,
            opencv::imgproc::HOUGH_GRADIENT,
            self.params.dp,
            grey.cols() as f64,
            self.params.param1,
            self.params.param2,
            r_lo as i32,
            r_hi as i32,
        )?;
        Ok(self.circles.iter().next().map(|c| Circle {
            cx: c[0] as f64,
            cy: c[1] as f64,
            r: c[2] as f64,
        }))
    }
}
