//! `pipescout bench`: per-stage time per frame and whole-pipeline frames/s on one core, at
//! the profile camera's size and at PAL CCTV size (720×576), on frames rendered by the
//! synthesiser and held in memory (so disk speed does not count; JPEG decoding does).

use crate::perception::features::FeatureExtractor;
use crate::perception::model::Model;
use crate::perception::ring::RingDetector;
use crate::perception::{to_working_grey, Perceiver};
use crate::profile::{DetectorKind, Extractor, Profile};
use crate::source::{decode_image, Frame};
use crate::survey::Pipeline;
use crate::synth::{synthesize, SynthOptions};
use anyhow::Result;
use opencv::core::Mat;
use std::fmt::Write;
use std::time::Instant;

fn scaled(profile: &Profile, width: u32, height: u32) -> Profile {
    let mut p = profile.clone();
    let s = width as f64 / p.camera.width as f64;
    p.camera.fx *= s;
    p.camera.fy *= s;
    p.camera.cx = width as f64 / 2.0;
    p.camera.cy = height as f64 / 2.0;
    p.camera.width = width;
    p.camera.height = height;
    p
}

fn per_frame_ms<T>(frames: &[T], mut f: impl FnMut(&T) -> Result<()>) -> Result<f64> {
    // One warm-up pass, then the timed pass.
    for x in frames.iter().take(3) {
        f(x)?;
    }
    let t = Instant::now();
    for x in frames {
        f(x)?;
    }
    Ok(t.elapsed().as_secs_f64() * 1000.0 / frames.len().max(1) as f64)
}

pub fn run(profile: &Profile, models: &[Model], frames_per_size: usize) -> Result<String> {
    opencv::core::set_num_threads(1)?;
    let mut report = String::new();
    let _ = writeln!(report, "one core (OpenCV threads = 1), {frames_per_size} synthetic frames per size, times per frame\n");
    let _ = writeln!(
        report,
        "| size | stage | ms/frame | frames/s |\n|---|---|---|---|"
    );
    for (w, h) in [(profile.camera.width, profile.camera.height), (720, 576)] {
        let p = scaled(profile, w, h);
        let dir = tempfile_dir()?;
        let opts = SynthOptions {
            seed: 5,
            max_length_m: Some(30.0),
            ..SynthOptions::default()
        };
        synthesize(&p, &dir, &opts)?;
        let mut jpegs = Vec::new();
        let mut names: Vec<_> = std::fs::read_dir(dir.join("frames"))?
            .filter_map(|e| e.ok())
            .map(|e| e.path())
            .collect();
        names.sort();
        for (i, n) in names.iter().enumerate() {
            // Spread the sample along the run so joints, chambers and plain pipe all count.
            if i % (names.len() / frames_per_size).max(1) == 0 && jpegs.len() < frames_per_size {
                jpegs.push(std::fs::read(n)?);
            }
        }
        let _ = std::fs::remove_dir_all(&dir);
        let decoded: Vec<Mat> = jpegs
            .iter()
            .map(|b| decode_image(b).map_err(anyhow::Error::msg))
            .collect::<Result<_>>()?;
        let size = format!("{w}×{h}");
        let g = crate::perception::Geometry::for_profile(&p);
        let (gw, gh) = (g.width, g.height);
        row(
            &mut report,
            &size,
            "JPEG decode",
            per_frame_ms(&jpegs, |b| {
                decode_image(b).map(|_| ()).map_err(anyhow::Error::msg)
            })?,
        );
        let (mut scratch, mut grey) = (Mat::default(), Mat::default());
        row(
            &mut report,
            &size,
            "grey + resize",
            per_frame_ms(&decoded, |m| {
                Ok(to_working_grey(m, gw, gh, &mut scratch, &mut grey)?)
            })?,
        );
        let greys: Vec<Mat> = decoded
            .iter()
            .map(|m| {
                let (mut s, mut g) = (Mat::default(), Mat::default());
                to_working_grey(m, gw, gh, &mut s, &mut g).map(|_| g)
            })
            .collect::<opencv::Result<_>>()?;
        let half_h = gh as f64 / 2.0;
        let band = p.detection.ring.band_frac;
        let mut ring = RingDetector::new(&p.detection.ring);
        row(
            &mut report,
            &size,
            "ring detector (ours)",
            per_frame_ms(&greys, |g| {
                Ok(ring
                    .detect_pair(
                        g,
                        band[0] * half_h * 0.5,
                        band[0] * half_h,
                        band[1] * half_h,
                    )
                    .map(|_| ())?)
            })?,
        );
        let mut hough = crate::perception::hough::HoughDetector::new(&p.detection.hough);
        row(
            &mut report,
            &size,
            "Hough circles (baseline)",
            per_frame_ms(&greys, |g| {
                Ok(hough
                    .detect(g, band[0] * half_h, band[1] * half_h)
                    .map(|_| ())?)
            })?,
        );
        for ext in [
            Extractor::Orb,
            Extractor::Akaze,
            Extractor::Sift,
            Extractor::Kaze,
        ] {
            let mut fe = FeatureExtractor::new(ext, p.detection.features.max_features)?;
            row(
                &mut report,
                &size,
                &format!("features: {}", ext.name()),
                per_frame_ms(&greys, |g| Ok(fe.extract(g, 0.12).map(|_| ())?))?,
            );
        }
        let frames: Vec<Frame> = decoded
            .iter()
            .zip(&jpegs)
            .enumerate()
            .map(|(i, (m, b))| Frame {
                index: i as u64,
                t_s: i as f64 * 0.1,
                odometry_m: Some(i as f64 * 0.03),
                image: Some(m.clone()),
                encoded: Some((b.clone(), "jpg")),
                problem: None,
            })
            .collect();
        let whole = |report: &mut String,
                     name: &str,
                     det: DetectorKind,
                     model: Option<&Model>|
         -> Result<()> {
            let mut pipe = Pipeline::new(&p, model, det)?;
            let ms = per_frame_ms(&jpegs.iter().zip(&frames).collect::<Vec<_>>(), |(b, f)| {
                let img = decode_image(b).map_err(anyhow::Error::msg)?;
                let f = Frame {
                    index: f.index,
                    t_s: f.t_s,
                    odometry_m: f.odometry_m,
                    image: Some(img),
                    encoded: None,
                    problem: None,
                };
                pipe.process(&f)?;
                Ok(())
            })?;
            let _ = writeln!(report, "| {size} | **whole pipeline: {name}** (decode → log records) | {ms:.3} | **{:.0}** |", 1000.0 / ms);
            Ok(())
        };
        whole(&mut report, "ring, no model", DetectorKind::Ring, None)?;
        for m in models {
            let mut pm = p.clone();
            pm.detection.features.extractor = m.extractor;
            let mut pipe = Pipeline::new(&pm, Some(m), DetectorKind::Ring)?;
            let ms = per_frame_ms(&jpegs, |b| {
                let img = decode_image(b).map_err(anyhow::Error::msg)?;
                pipe.process(&Frame {
                    index: 0,
                    t_s: 0.0,
                    odometry_m: None,
                    image: Some(img),
                    encoded: None,
                    problem: None,
                })?;
                Ok(())
            })?;
            let default = if m.extractor == crate::profile::Extractor::Orb {
                " (default)"
            } else {
                ""
            };
            let _ = writeln!(report, "| {size} | **whole pipeline: ring + {} BoW/SVM manholes{default}** | {ms:.3} | **{:.0}** |", m.extractor.name(), 1000.0 / ms);
            if m.manhole.is_some() {
                let mut perceiver = Perceiver::new(&pm, Some(m), DetectorKind::Ring)?;
                row(
                    &mut report,
                    &size,
                    &format!("perception incl. {} features + BoW/SVM", m.extractor.name()),
                    per_frame_ms(&decoded, |d| Ok(perceiver.perceive(d).map(|_| ())?))?,
                );
            }
        }
        whole(&mut report, "Hough baseline", DetectorKind::Hough, None)?;
    }
    Ok(report)
}

fn row(report: &mut String, size: &str, stage: &str, ms: f64) {
    let _ = writeln!(
        report,
        "| {size} | {stage} | {ms:.3} | {:.0} |",
        1000.0 / ms
    );
}

fn tempfile_dir() -> Result<std::path::PathBuf> {
    let d = std::env::temp_dir().join(format!(
        "pipescout-bench-{}-{}",
        std::process::id(),
        Instant::now().elapsed().as_nanos()
    ));
    let _ = std::fs::remove_dir_all(&d);
    Ok(d)
}
