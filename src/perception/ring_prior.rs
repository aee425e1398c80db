//! What labelled frames say about where joint rings appear, learned by `train` from a run's
//! `boxes/` (CONTRACT section 1): the span of ring radii (as fractions of the image's
//! half-height) and where ring centres sit relative to the image centre. The ring detector
//! searches that span (rather than a fixed one) and proposes the usual centre besides the
//! ones the edges vote for. Pure data; no image is touched here.

use crate::source::boxes::{YoloBox, JOINT_CLASS};
use serde::{Deserialize, Serialize};

/// Fewer labelled whole rings than this teach nothing reliable.
pub const MIN_RINGS: usize = 20;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RingPrior {
    /// Radii between the 2nd and 98th percentile of the labelled rings, × half-height.
    pub radius_frac: [f64; 2],
    /// Mean ring centre offset from the image centre, × half-height (x right, y down).
    pub centre_offset_frac: [f64; 2],
    /// Spread of the centre about that mean, × half-height.
    pub centre_sd_frac: f64,
    /// Labelled rings it was learned from.
    pub rings: usize,
}

/// The prior from labelled boxes of images `width × height`; None when too few joint boxes
/// show a whole ring (a ring running off the picture says little of its centre or size).
pub fn learn(boxes: &[(YoloBox, u32, u32)]) -> Option<RingPrior> {
    let mut radii = Vec::new();
    let (mut xs, mut ys) = (Vec::new(), Vec::new());
    for (b, w, h) in boxes {
        if b.class != JOINT_CLASS || b.touches_border() {
            continue;
        }
        let (w, h) = (*w as f64, *h as f64);
        let half_h = h / 2.0;
        radii.push((b.w * w + b.h * h) / 4.0 / half_h);
        xs.push((b.cx * w - w / 2.0) / half_h);
        ys.push((b.cy * h - h / 2.0) / half_h);
    }
    if radii.len() < MIN_RINGS {
        return None;
    }
    radii.sort_by(f64::total_cmp);
    let q = |p: f64| radii[((radii.len() - 1) as f64 * p).round() as usize];
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let (mx, my) = (mean(&xs), mean(&ys));
    let var = xs
        .iter()
        .zip(&ys)
        .map(|(x, y)| (x - mx).powi(2) + (y - my).powi(2))
        .sum::<f64>()
        / (2 * xs.len()) as f64;
    Some(RingPrior {
        radius_frac: [q(0.02), q(0.98)],
        centre_offset_frac: [mx, my],
        centre_sd_frac: var.sqrt(),
        rings: radii.len(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ring(cx: f64, cy: f64, r_frac: f64) -> (YoloBox, u32, u32) {
        // A 320 × 240 image: half-height 120 px.
        let r = r_frac * 120.0;
        (
            YoloBox {
                class: JOINT_CLASS,
                cx: cx / 320.0,
                cy: cy / 240.0,
                w: 2.0 * r / 320.0,
                h: 2.0 * r / 240.0,
            },
            320,
            240,
        )
    }

    #[test]
    fn learns_the_radius_span_and_the_centre_from_whole_rings() {
        let mut boxes: Vec<_> = (0..50)
            .map(|i| ring(172.0, 126.0, 0.3 + 0.55 * i as f64 / 49.0))
            .collect();
        // A ring running off the picture and a defect box teach nothing about rings.
        boxes.push(ring(160.0, 120.0, 1.4));
        boxes.push((
            YoloBox {
                class: 1,
                ..boxes[0].0
            },
            320,
            240,
        ));
        let p = learn(&boxes).unwrap();
        assert_eq!(p.rings, 50);
        assert!(
            (p.radius_frac[0] - 0.3).abs() < 0.02 && (p.radius_frac[1] - 0.85).abs() < 0.02,
            "{p:?}"
        );
        assert!(
            (p.centre_offset_frac[0] - 0.1).abs() < 1e-9
                && (p.centre_offset_frac[1] - 0.05).abs() < 1e-9
        );
        assert!(p.centre_sd_frac < 1e-9);
    }

    #[test]
    fn too_few_rings_teach_nothing() {
        let boxes: Vec<_> = (0..MIN_RINGS - 1)
            .map(|_| ring(160.0, 120.0, 0.5))
            .collect();
        assert!(learn(&boxes).is_none());
    }
}
