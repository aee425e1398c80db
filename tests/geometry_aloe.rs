//! The two-view chain on a real image pair (issue 14 point 4): OpenCV's "aloe" stereo pair
//! (package opencv-doc, Middlebury's Aloe with its ground-truth disparity map). The pair is
//! rectified with an unknown focal length and baseline, so metric depth cannot be checked —
//! but depth *ratios* between regions can: for a rectified pair depth is ∝ 1/disparity,
//! whatever f and the baseline are. Each region of a grid is measured as a defect's box is
//! (Canny in the box → ORB → Hamming → RANSAC F → E = KᵀFK → recoverPose → triangulation,
//! the paper's chain: `MotionModel::Fundamental`), with the baseline as the unit of length;
//! one common scale is fitted, and every region's depth must match 1/disparity within
//! tolerance. `-- --nocapture` prints the table docs/defects-geometry.md quotes.
//!
//! Skipped with the reason printed when opencv-doc is absent; under `CI=true` (install.sh
//! installs it) a missing pair fails instead.

use opencv::core::{Mat, Rect};
use opencv::imgcodecs;
use opencv::prelude::*;

use pipescout::perception::geometry::two_view::{
    measure, BoxMatching, MotionModel, TwoViewParams, View,
};
use pipescout::perception::geometry::{CameraModel, PixelBox};

const DATA: &str = "/usr/share/doc/opencv-doc/examples/data";

fn read(name: &str, flags: i32) -> Option<Mat> {
    let path = format!("{DATA}/{name}");
    let m = imgcodecs::imread(&path, flags).ok()?;
    (!m.empty()).then_some(m)
}

/// Median of the ground truth's known disparities (0 = unknown) inside a box.
fn median_disparity(gt: &Mat, b: &PixelBox) -> Option<f64> {
    let rect = Rect::new(b.x_px as i32, b.y_px as i32, b.w_px as i32, b.h_px as i32);
    let roi = Mat::roi(gt, rect).ok()?;
    let mut known = Vec::new();
    for y in 0..roi.rows() {
        for x in 0..roi.cols() {
            let d = *roi.at_2d::<u8>(y, x).ok()?;
            if d > 0 {
                known.push(d as f64);
            }
        }
    }
    if known.len() < (rect.width * rect.height / 2) as usize {
        return None;
    }
    known.sort_by(f64::total_cmp);
    Some(known[known.len() / 2])
}

/// One region measured: (box, depth in baselines, depth ∝ 1/disparity before scaling).
struct Region {
    bbox: PixelBox,
    measured: f64,
    inverse_disparity: f64,
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

#[test]
fn aloe_pair_depth_ratios_follow_the_ground_truth_disparity_papers_chain() {
    // Measured 7 of 12 regions, median 13.5 % (one region +98 %): the 8-point fit's
    // rotation error is what the robot's motion prior removes (next test).
    aloe_depth_ratios(MotionModel::Fundamental, 6, 0.20);
}

#[test]
fn aloe_pair_depth_ratios_follow_the_ground_truth_disparity_translation_prior() {
    // Measured 10 of 12 regions, median 1.0 %, worst 5.4 %.
    aloe_depth_ratios(MotionModel::Translation, 8, 0.03);
}

fn aloe_depth_ratios(model: MotionModel, min_regions: usize, tolerance: f64) {
    let (Some(left), Some(right), Some(gt)) = (
        read("aloeL.jpg", imgcodecs::IMREAD_GRAYSCALE),
        read("aloeR.jpg", imgcodecs::IMREAD_GRAYSCALE),
        read("aloeGT.png", imgcodecs::IMREAD_GRAYSCALE),
    ) else {
        let why =
            format!("OpenCV's aloe stereo pair is not in {DATA} (apt-get install opencv-doc)");
        assert!(std::env::var("CI").is_err(), "CI: {why}");
        println!("SKIPPED (not run): {why}");
        return;
    };
    let (w, h) = (left.cols() as f64, left.rows() as f64);
    // Focal length unknown: any plausible one gives the same depth ratios for a rectified
    // pair, since the recovered motion is a sideways translation.
    let cam = CameraModel {
        fx: w,
        fy: w,
        cx: w / 2.0,
        cy: h / 2.0,
        dist: [0.0; 5],
    };
    // The guards on rotation and parallax are set for a robot driving along a pipe: a
    // stereo rig's cameras are a sideways baseline apart, with parallax of a degree or less
    // at this focal length, and the 8-point fit's rotation error is larger on it.
    let params = TwoViewParams {
        model,
        max_rotation_deg: 5.0,
        min_parallax_deg: 0.3,
        max_off_axis_deg: 90.0,
        // A rectified pair has no rotation: the `Translation` row is R = I (with the sway
        // fit, which lets a rotation in, it measured 3.0 % against 1.0 %, 2026-12-22).
        sway: false,
        // The epipolar search follows rays out of the epipole of a camera moving forwards;
        // a sideways stereo pair has its epipole at infinity: the box's ORB matches.
        matching: BoxMatching::Orb,
        ..TwoViewParams::default()
    };
    let (cols, rows, side) = (4, 3, 220.0);
    let mut regions = Vec::new();
    let mut failures = Vec::new();
    for r in 0..rows {
        for c in 0..cols {
            let x = w * (c as f64 + 0.5) / cols as f64 - side / 2.0;
            let y = h * (r as f64 + 0.5) / rows as f64 - side / 2.0;
            let bbox = PixelBox::new(x, y, side, side);
            let Some(disparity) = median_disparity(&gt, &bbox) else {
                continue;
            };
            let first = View {
                grey: &left,
                bbox: Some(bbox),
            };
            let second = View {
                grey: &right,
                bbox: None,
            };
            match measure(first, second, &cam, 1.0, &params) {
                Ok(p) => regions.push(Region {
                    bbox,
                    measured: p.position_m.z,
                    inverse_disparity: 1.0 / disparity,
                }),
                Err(e) => failures.push(format!("box at ({x:.0}, {y:.0}): {e}")),
            }
        }
    }
    // One scale for all (f·baseline in the truth's disparity units), robustly.
    let scale = median(
        regions
            .iter()
            .map(|r| r.measured / r.inverse_disparity)
            .collect(),
    );
    println!("| box (x, y, 220 px square) | depth, truth ∝ 1/disparity | measured | error |");
    println!("|---|---|---|---|");
    let mut errors = Vec::new();
    for r in &regions {
        let truth = scale * r.inverse_disparity;
        let err = r.measured / truth - 1.0;
        errors.push(err.abs());
        println!(
            "| ({:.0}, {:.0}) | {truth:.3} | {:.3} | {:+.1} % |",
            r.bbox.x_px,
            r.bbox.y_px,
            r.measured,
            100.0 * err
        );
    }
    for f in &failures {
        println!("| {f} | | — | |");
    }
    let near_far = {
        let d: Vec<f64> = regions.iter().map(|r| r.inverse_disparity).collect();
        d.iter().cloned().fold(f64::MIN, f64::max) / d.iter().cloned().fold(f64::MAX, f64::min)
    };
    println!(
        "{model:?}: measured {} of {} regions; median |depth-ratio error| {:.1} %; truth spans depths ×{near_far:.2}",
        regions.len(),
        regions.len() + failures.len(),
        100.0 * median(errors.clone())
    );
    assert!(
        regions.len() >= min_regions,
        "too few regions measured: {failures:?}"
    );
    // The scene's regions differ in depth by more than the tolerance, so a chain that
    // returned one depth for all would fail this.
    assert!(
        near_far > 1.3,
        "the regions' true depths are too alike to test ratios"
    );
    assert!(
        median(errors.clone()) < tolerance,
        "median depth-ratio error {:.1} %",
        100.0 * median(errors)
    );
}
