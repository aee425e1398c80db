//! `pipescout inspect`: one JSON object per image (CONTRACT section 4), for looking at
//! single frames and for other tools.

use crate::perception::defects::DefectDetector;
use crate::perception::model::Model;
use crate::perception::Perceiver;
use crate::profile::{DetectorKind, Profile};
use crate::source::decode_image;
use serde_json::json;
use std::path::PathBuf;

pub fn run(
    profile: &Profile,
    model: Option<&Model>,
    detector: DetectorKind,
    mut defects: Option<&mut DefectDetector>,
    images: &[PathBuf],
    out: &mut impl std::io::Write,
) -> anyhow::Result<usize> {
    let mut perceiver = Perceiver::new(profile, model, detector)?;
    let mut failed = 0;
    for path in images {
        let name = path.display().to_string();
        let img = std::fs::read(path)
            .map_err(|e| e.to_string())
            .and_then(|b| decode_image(&b));
        let line = match img {
            Ok(img) => {
                let p = perceiver.perceive(&img)?;
                let mut line = json!({
                    "image": name,
                    "joint": p.joint,
                    "circle": p.circle.map(|c| json!({"cx": round1(c.cx), "cy": round1(c.cy), "r": round1(c.r)})),
                    "features_kept": p.features_kept,
                    "features": p.features_total,
                    "manhole": p.manhole_score.is_some_and(|s| s > 0.0),
                    "manhole_score": p.manhole_score,
                    "ring_distance_m": p.ring_distance_m,
                    "coherence": p.ring.map(|r| round1(r.coherence * 100.0) / 100.0),
                    "contrast": p.ring.map(|r| round1(r.contrast)),
                });
                if let Some(d) = defects.as_deref_mut() {
                    line["defects"] = defects_json(d, &img)?;
                }
                line
            }
            Err(e) => {
                failed += 1;
                json!({"image": name, "error": e})
            }
        };
        writeln!(out, "{line}")?;
    }
    Ok(failed)
}

/// CONTRACT section 4's `defects` list: class, code, confidence, box in image pixels.
fn defects_json(
    d: &mut DefectDetector,
    img: &opencv::core::Mat,
) -> anyhow::Result<serde_json::Value> {
    let found = d.detect(img)?;
    let classes = &d.classes().classes;
    Ok(found
        .iter()
        .map(|f| {
            let c = classes.get(f.class_id);
            let b = f.bbox;
            let bbox = [b.x0, b.y0, b.x1, b.y1].map(|v| round1(v as f64));
            json!({
                "class": c.map(|c| c.name.as_str()),
                "code": c.map(|c| c.en13508.as_str()),
                "pacp": c.map(|c| c.pacp.as_str()),
                "confidence": (f.confidence as f64 * 1000.0).round() / 1000.0,
                "box": bbox,
            })
        })
        .collect())
}

fn round1(v: f64) -> f64 {
    (v * 10.0).round() / 10.0
}
