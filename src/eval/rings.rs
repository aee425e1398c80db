//! Ring detection scored against a run's `boxes/` labels (CONTRACT section 1), in the
//! image's own pixels: a ring the detector claims in the counting band matches a labelled
//! joint box when their boxes overlap by IoU ≥ 0.5 (the detected circle's box clipped to
//! the picture, as a labeller's box is). A labelled ring counts as "in the band" when its
//! radius (from the box; half its longer side when it runs off the picture) lies in the
//! band. Frames without a label file are not scored.

use crate::perception::{Circle, Perceiver};
use crate::profile::{DetectorKind, Profile};
use crate::source::boxes::{read_boxes, YoloBox, JOINT_CLASS};
use crate::source::{list_frames, FrameSource, RunDirSource};
use opencv::prelude::*;
use serde::Serialize;
use std::io::Write;
use std::path::Path;

/// Box overlap for a match.
const MIN_IOU: f64 = 0.5;

#[derive(Debug, Clone, Default, Serialize)]
pub struct RingBoxScore {
    pub frames_labelled: usize,
    /// Labelled joint rings in the counting band, and how many a claimed ring matched.
    pub rings_in_band: usize,
    pub rings_found: usize,
    /// Rings claimed in the band, and how many matched no labelled ring.
    pub claimed: usize,
    pub claimed_false: usize,
    /// Frames with no labelled ring anywhere in the band, and those where one was claimed.
    pub ring_free_frames: usize,
    pub ring_free_claimed: usize,
    pub precision: Option<f64>,
    pub recall: Option<f64>,
    pub f1: Option<f64>,
    /// Over matches: centre error as a fraction of the true radius, and |Δr| / r.
    pub mean_centre_error_frac: Option<f64>,
    pub mean_radius_error_frac: Option<f64>,
}

/// A box in image pixels: x0, y0, x1, y1.
type PxBox = [f64; 4];

fn px_box(b: &YoloBox, w: f64, h: f64) -> PxBox {
    [
        (b.cx - b.w / 2.0) * w,
        (b.cy - b.h / 2.0) * h,
        (b.cx + b.w / 2.0) * w,
        (b.cy + b.h / 2.0) * h,
    ]
}

fn circle_box(c: &Circle, w: f64, h: f64) -> PxBox {
    [
        (c.cx - c.r).max(0.0),
        (c.cy - c.r).max(0.0),
        (c.cx + c.r).min(w),
        (c.cy + c.r).min(h),
    ]
}

fn iou(a: &PxBox, b: &PxBox) -> f64 {
    let ix = (a[2].min(b[2]) - a[0].max(b[0])).max(0.0);
    let iy = (a[3].min(b[3]) - a[1].max(b[1])).max(0.0);
    let inter = ix * iy;
    let area = |r: &PxBox| (r[2] - r[0]).max(0.0) * (r[3] - r[1]).max(0.0);
    let union = area(a) + area(b) - inter;
    if union <= 0.0 {
        0.0
    } else {
        inter / union
    }
}

/// Score the ring detector on every labelled frame of `run`; with `frames_csv`, also write
/// one row per labelled frame (what was labelled, what was claimed) for inspection.
pub fn score_ring_boxes(
    profile: &Profile,
    run: &Path,
    frames_csv: Option<&Path>,
) -> anyhow::Result<RingBoxScore> {
    let names = list_frames(run)?;
    let mut perceiver = Perceiver::new(profile, None, DetectorKind::Ring)?;
    let band = perceiver.band_px();
    let geometry = perceiver.geometry();
    let mut src = RunDirSource::open(run)?;
    let mut csv = match frames_csv {
        Some(p) => Some(std::io::BufWriter::new(std::fs::File::create(p)?)),
        None => None,
    };
    if let Some(c) = csv.as_mut() {
        writeln!(
            c,
            "frame,labelled_in_band,claimed,matched,cx,cy,r,ln_nfa,coherence"
        )?;
    }
    let mut s = RingBoxScore::default();
    let (mut centre_err, mut radius_err) = (Vec::new(), Vec::new());
    while let Some(frame) = src.next_frame() {
        let frame = frame?;
        let Some(img) = &frame.image else { continue };
        let p = perceiver.perceive(img)?;
        let Some(name) = names.get(frame.index as usize) else {
            continue;
        };
        let Some(boxes) = read_boxes(run, name)? else {
            continue;
        };
        s.frames_labelled += 1;
        let (w, h) = (img.cols() as f64, img.rows() as f64);
        // Working pixels to the image's own.
        let scale = w / geometry.width as f64;
        let half_h = h / 2.0;
        let (lo, hi) = (
            band.0 / geometry.height as f64 * 2.0,
            band.1 / geometry.height as f64 * 2.0,
        );
        let in_band: Vec<&YoloBox> = boxes
            .iter()
            .filter(|b| b.class == JOINT_CLASS)
            .filter(|b| {
                let r = b.ring_radius_px(w, h) / half_h;
                r >= lo && r <= hi
            })
            .collect();
        s.rings_in_band += in_band.len();
        if in_band.is_empty() {
            s.ring_free_frames += 1;
        }
        let claimed = p.joint.then_some(p.ring).flatten().map(|o| {
            let c = o.circle;
            (
                Circle {
                    cx: c.cx * scale,
                    cy: c.cy * scale,
                    r: c.r * scale,
                },
                o.ln_false_alarms,
                o.coherence,
            )
        });
        let mut matched = false;
        if let Some((c, _, _)) = &claimed {
            s.claimed += 1;
            if in_band.is_empty() {
                s.ring_free_claimed += 1;
            }
            let cb = circle_box(c, w, h);
            // Any joint box (also one just outside the band) excuses a claim.
            let best = boxes
                .iter()
                .filter(|b| b.class == JOINT_CLASS)
                .map(|b| (iou(&cb, &px_box(b, w, h)), b))
                .max_by(|a, b| a.0.total_cmp(&b.0));
            match best {
                Some((o, b)) if o >= MIN_IOU => {
                    matched = true;
                    if in_band.iter().any(|ib| std::ptr::eq(*ib, b)) {
                        s.rings_found += 1;
                    }
                    if !b.touches_border() {
                        let r = b.ring_radius_px(w, h);
                        centre_err.push(
                            ((c.cx - b.cx * w).powi(2) + (c.cy - b.cy * h).powi(2)).sqrt() / r,
                        );
                        radius_err.push((c.r - r).abs() / r);
                    }
                }
                _ => s.claimed_false += 1,
            }
        }
        if let Some(out) = csv.as_mut() {
            let (cx, cy, r, nfa, coh) = claimed.map_or(
                (
                    String::new(),
                    String::new(),
                    String::new(),
                    String::new(),
                    String::new(),
                ),
                |(c, n, k)| {
                    (
                        format!("{:.1}", c.cx),
                        format!("{:.1}", c.cy),
                        format!("{:.1}", c.r),
                        format!("{n:.1}"),
                        format!("{k:.2}"),
                    )
                },
            );
            writeln!(
                out,
                "{},{},{},{},{cx},{cy},{r},{nfa},{coh}",
                frame.index,
                in_band.len(),
                claimed.is_some() as u8,
                matched as u8
            )?;
        }
    }
    let mean = |v: &[f64]| (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64);
    s.precision = (s.claimed > 0).then(|| (s.claimed - s.claimed_false) as f64 / s.claimed as f64);
    s.recall = (s.rings_in_band > 0).then(|| s.rings_found as f64 / s.rings_in_band as f64);
    s.f1 = match (s.precision, s.recall) {
        (Some(p), Some(r)) if p + r > 0.0 => Some(2.0 * p * r / (p + r)),
        _ => None,
    };
    s.mean_centre_error_frac = mean(&centre_err);
    s.mean_radius_error_frac = mean(&radius_err);
    Ok(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn iou_of_boxes() {
        assert!((iou(&[0.0, 0.0, 2.0, 2.0], &[1.0, 0.0, 3.0, 2.0]) - 1.0 / 3.0).abs() < 1e-12);
        assert_eq!(iou(&[0.0, 0.0, 1.0, 1.0], &[2.0, 2.0, 3.0, 3.0]), 0.0);
    }

    #[test]
    fn a_ring_running_off_the_picture_is_sized_by_its_longer_side() {
        let whole = YoloBox {
            class: 0,
            cx: 0.5,
            cy: 0.5,
            w: 0.5,
            h: 0.6,
        };
        assert!((whole.ring_radius_px(320.0, 240.0) - (160.0 + 144.0) / 4.0).abs() < 1e-9);
        let cut = YoloBox {
            class: 0,
            cx: 0.5,
            cy: 0.6,
            w: 0.9,
            h: 0.8,
        };
        assert!((cut.ring_radius_px(320.0, 240.0) - 144.0).abs() < 1e-9);
    }
}
