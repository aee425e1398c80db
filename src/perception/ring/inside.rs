//! What lies inside a ring: the pipe going on, or a chamber. A joint is a groove or socket in
//! a wall that goes on beyond it, so just inside its ring the image is the wall a little
//! further off — darker by the lamp's falloff, about two thirds of just outside it. A
//! chamber's mouth is the pipe's end: inside it the camera looks into the chamber's dark
//! volume, a tenth as bright. On the 23 dev renders (docs/accuracy.md, twenty-first
//! session) the ratio was 0.04–0.12 for mouths (5–75 %) and 0.56–0.75 for joints (5–95 %),
//! alike on the held-out seeds; a pipe's mouth seen from inside a chamber reads 0.9–1.5
//! (the pipe goes on behind it). The estimator weighs a ring's cause by it.

use super::Circle;
use opencv::core::Mat;
use opencv::prelude::*;

/// Where inside and outside are sampled, × the ring's radius.
const INSIDE_FRAC: f64 = 0.85;
const OUTSIDE_FRAC: f64 = 1.15;
/// Angles sampled, from −`HALF_SPAN_DEG` to +`HALF_SPAN_DEG` about 12 o'clock: the invert
/// (water, debris) is left out.
const HALF_SPAN_DEG: f64 = 100.0;
const SAMPLES: usize = 41;
/// Fewer samples inside the picture than this: no answer.
const MIN_SAMPLES: usize = 10;

/// The median, over the upper part of the ring, of the grey level just inside it over that
/// just outside it (None when too little of the ring lies in the picture).
pub fn inside_ratio(grey: &Mat, c: &Circle) -> opencv::Result<Option<f64>> {
    let (w, h) = (grey.cols() as f64, grey.rows() as f64);
    let mut ratios = Vec::with_capacity(SAMPLES);
    for i in 0..SAMPLES {
        let a =
            (-HALF_SPAN_DEG + 2.0 * HALF_SPAN_DEG * i as f64 / (SAMPLES - 1) as f64).to_radians();
        let at = |k: f64| {
            let (x, y) = (c.cx + k * c.r * a.sin(), c.cy - k * c.r * a.cos());
            (x >= 0.0 && y >= 0.0 && x < w && y < h).then_some((x as i32, y as i32))
        };
        let (Some((xi, yi)), Some((xo, yo))) = (at(INSIDE_FRAC), at(OUTSIDE_FRAC)) else {
            continue;
        };
        let inside = *grey.at_2d::<u8>(yi, xi)? as f64;
        let outside = *grey.at_2d::<u8>(yo, xo)? as f64;
        ratios.push(inside / outside.max(1.0));
    }
    if ratios.len() < MIN_SAMPLES {
        return Ok(None);
    }
    let mid = ratios.len() / 2;
    Ok(Some(*ratios.select_nth_unstable_by(mid, f64::total_cmp).1))
}

#[cfg(test)]
mod tests {
    use super::*;
    use opencv::core::{Point, Scalar, CV_8UC1};

    fn picture(inside: f64, outside: f64) -> Mat {
        let mut m =
            Mat::new_rows_cols_with_default(240, 320, CV_8UC1, Scalar::all(outside)).unwrap();
        opencv::imgproc::circle(
            &mut m,
            Point::new(160, 120),
            80,
            Scalar::all(inside),
            -1,
            opencv::imgproc::LINE_8,
            0,
        )
        .unwrap();
        m
    }

    #[test]
    fn a_chamber_behind_the_ring_reads_dark_and_the_pipe_going_on_does_not() {
        let c = Circle {
            cx: 160.0,
            cy: 120.0,
            r: 80.0,
        };
        let mouth = inside_ratio(&picture(15.0, 150.0), &c).unwrap().unwrap();
        let joint = inside_ratio(&picture(100.0, 150.0), &c).unwrap().unwrap();
        assert!((mouth - 0.1).abs() < 1e-9, "{mouth}");
        assert!((joint - 100.0 / 150.0).abs() < 1e-9, "{joint}");
    }

    #[test]
    fn a_ring_mostly_outside_the_picture_says_nothing() {
        let c = Circle {
            cx: -300.0,
            cy: 120.0,
            r: 80.0,
        };
        assert_eq!(inside_ratio(&picture(15.0, 150.0), &c).unwrap(), None);
    }
}
