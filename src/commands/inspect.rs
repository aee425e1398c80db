//! `pipescout inspect`: one JSON object per image (CONTRACT section 4), for looking at
//! single frames and for other tools.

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
                json!({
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
                })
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

fn round1(v: f64) -> f64 {
    (v * 10.0).round() / 10.0
}
