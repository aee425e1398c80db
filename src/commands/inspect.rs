//! `pipescout inspect`: one JSON object per image (CONTRACT section 4), for looking at
//! single frames and for other tools.

use crate::perception::defects::DefectDetector;
use crate::perception::model::Model;
use crate::perception::{Circle, Perceiver};
use crate::profile::{DetectorKind, Profile};
use crate::source::decode_image;
use opencv::core::{Mat, Point, Scalar};
use opencv::prelude::*;
use serde_json::json;
use std::path::{Path, PathBuf};

/// A circle found at the working size, in the image's own pixels (CONTRACT section 4).
fn to_image_pixels(c: Circle, working: (i32, i32), image: &Mat) -> Circle {
    let sx = image.cols() as f64 / working.0 as f64;
    let sy = image.rows() as f64 / working.1 as f64;
    Circle {
        cx: c.cx * sx,
        cy: c.cy * sy,
        r: c.r * (sx * sy).sqrt(),
    }
}

/// `image` with `circle` drawn on it, written as `dir/<stem>.png`.
fn draw(
    dir: &Path,
    path: &Path,
    image: &Mat,
    circle: Option<Circle>,
    joint: bool,
) -> anyhow::Result<()> {
    let mut canvas = image.try_clone()?;
    if let Some(c) = circle {
        // Green: a joint in the counting band; amber: a ring seen elsewhere.
        let colour = if joint {
            Scalar::new(0.0, 220.0, 0.0, 0.0)
        } else {
            Scalar::new(0.0, 170.0, 255.0, 0.0)
        };
        let centre = Point::new(c.cx.round() as i32, c.cy.round() as i32);
        opencv::imgproc::circle(
            &mut canvas,
            centre,
            c.r.round() as i32,
            colour,
            2,
            opencv::imgproc::LINE_AA,
            0,
        )?;
        opencv::imgproc::circle(
            &mut canvas,
            centre,
            3,
            colour,
            -1,
            opencv::imgproc::LINE_AA,
            0,
        )?;
    }
    let stem = path.file_stem().unwrap_or_default().to_string_lossy();
    let out = dir.join(format!("{stem}.png"));
    let ok = opencv::imgcodecs::imwrite(
        &out.to_string_lossy(),
        &canvas,
        &opencv::core::Vector::new(),
    )?;
    anyhow::ensure!(ok, "{}: cannot write the drawn image", out.display());
    Ok(())
}

pub fn run(
    profile: &Profile,
    model: Option<&Model>,
    detector: DetectorKind,
    mut defects: Option<&mut DefectDetector>,
    images: &[PathBuf],
    draw_dir: Option<&Path>,
    out: &mut impl std::io::Write,
) -> anyhow::Result<usize> {
    // Built for the first image that decodes: a profile without a camera size takes its.
    let mut perceiver: Option<Perceiver> = None;
    if let Some(d) = draw_dir {
        std::fs::create_dir_all(d)
            .map_err(|e| anyhow::anyhow!("{}: cannot create: {e}", d.display()))?;
    }
    let mut failed = 0;
    for path in images {
        let name = path.display().to_string();
        let img = std::fs::read(path)
            .map_err(|e| e.to_string())
            .and_then(|b| decode_image(&b));
        let line = match img {
            Ok(img) => {
                let perceiver = match perceiver.as_mut() {
                    Some(p) => p,
                    None => {
                        let size = (img.cols() as u32, img.rows() as u32);
                        let adopted = profile.adopting_frame_size(size);
                        perceiver.insert(Perceiver::new(
                            adopted.as_ref().unwrap_or(profile),
                            model,
                            detector,
                        )?)
                    }
                };
                // Each image stands alone: nothing carries over from the one before.
                perceiver.reset();
                let g = perceiver.geometry();
                let p = perceiver.perceive(&img)?;
                let circle = p
                    .circle
                    .map(|c| to_image_pixels(c, (g.width, g.height), &img));
                if let Some(d) = draw_dir {
                    draw(d, path, &img, circle, p.joint)?;
                }
                let mut line = json!({
                    "image": name,
                    "joint": p.joint,
                    "circle": circle.map(|c| json!({"cx": round1(c.cx), "cy": round1(c.cy), "r": round1(c.r)})),
                    "features_kept": p.features_kept,
                    "features": p.features_total,
                    "manhole": p.manhole_score.is_some_and(|s| s > 0.0),
                    "manhole_score": p.manhole_score,
                    "ring_distance_m": p.ring_distance_m,
                    "coherence": p.ring.map(|r| round1(r.coherence * 100.0) / 100.0),
                    "contrast": p.ring.map(|r| round1(r.contrast)),
                    "ln_false_alarms": p.ring.map(|r| round1(r.ln_false_alarms)),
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
