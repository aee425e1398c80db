//! `pipescout detect-eval`: single-frame joint detection scored on a labelled run — against
//! labels.csv (the detector and OpenCV Hough circles over a sweep, the paper's Table 1) and,
//! when the run has `boxes/`, the ring detector against the labelled rings in image pixels.

use crate::perception::model::Model;
use crate::profile::{DetectorKind, Profile};
use std::path::Path;

pub fn run(
    profile: &Profile,
    model: Option<&Model>,
    detector: DetectorKind,
    run: &Path,
    frames_csv: Option<&Path>,
    out: &mut impl std::io::Write,
) -> anyhow::Result<()> {
    use crate::source::FrameSource;
    // A profile without a camera size takes the run's frames'.
    let adopted = crate::source::RunDirSource::open(run)?
        .frame_size()
        .and_then(|s| profile.adopting_frame_size(s));
    let profile = adopted.as_ref().unwrap_or(profile);
    let has_labels = run.join("labels.csv").exists();
    let has_boxes = run.join("boxes").is_dir();
    anyhow::ensure!(
        has_labels || has_boxes,
        "{}: nothing to score against: the run has neither labels.csv nor boxes/ (CONTRACT section 1)",
        run.display()
    );
    if has_labels {
        let rows = crate::eval::frame_detection_table(profile, model, detector, run)?;
        writeln!(
            out,
            "| detector | setting | accuracy | precision | recall | F1 |\n|---|---|---|---|---|---|"
        )?;
        let f = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.2}"));
        for r in rows {
            writeln!(
                out,
                "| {} | {} | {:.1} % | {} | {:.2} | {} |",
                r.detector,
                r.setting,
                r.accuracy * 100.0,
                f(r.precision),
                r.recall,
                f(r.f1)
            )?;
        }
    }
    if has_boxes {
        let s = crate::eval::rings::score_ring_boxes(profile, run, frames_csv)?;
        writeln!(
            out,
            "\nRing detector against boxes/ (IoU ≥ 0.5, image pixels):\n{}",
            serde_json::to_string_pretty(&s)?
        )?;
    }
    Ok(())
}
