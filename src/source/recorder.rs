//! `--record DIR`: write what a survey received as a recorded run (CONTRACT section 1), so
//! any live survey replays exactly. Frames that arrived encoded are stored byte for byte;
//! decoded-only frames (cameras) are stored as lossless PNG. With `--record-overlay` (off
//! by default, since burnt-in text changes what a replay sees) each picture gets the CCTV
//! text overlay ([`crate::survey::overlay`]) and is stored as lossless PNG.

use super::Frame;
use crate::profile::Profile;
use crate::survey::overlay::{cctv_overlay_lines, flow_at, OverlayText};
use opencv::core::{Mat, Point, Rect, Scalar};
use opencv::imgproc;
use opencv::prelude::*;

use std::fs::File;
use std::io::Write;
use std::path::{Path, PathBuf};

pub struct RunRecorder {
    dir: PathBuf,
    run_csv: File,
    overlay: Option<OverlayStamp>,
}

/// What the burnt-in overlay needs beside each frame's place: the pipe, and the wall time
/// of the survey's `t_s = 0` (an input, so a recording is reproducible).
struct OverlayStamp {
    profile: Profile,
    started: chrono::DateTime<chrono::Local>,
}

/// Where the survey put a frame, for the overlay.
#[derive(Debug, Clone, Copy, Default)]
pub struct FramePlace<'a> {
    pub segment: Option<&'a str>,
    pub chainage_m: Option<f64>,
}

impl RunRecorder {
    pub fn create(dir: &Path) -> std::io::Result<RunRecorder> {
        if dir.join("run.csv").exists() {
            return Err(std::io::Error::new(
                std::io::ErrorKind::AlreadyExists,
                format!(
                    "{}: already holds a recorded run; recordings are never overwritten",
                    dir.display()
                ),
            ));
        }
        std::fs::create_dir_all(dir.join("frames"))?;
        let mut run_csv = File::create(dir.join("run.csv"))?;
        run_csv.write_all(b"frame,t_s,odometry_m\n")?;
        Ok(RunRecorder {
            dir: dir.to_path_buf(),
            run_csv,
            overlay: None,
        })
    }

    /// Whether the CCTV text is burnt into the frames (they are then re-encoded from the
    /// decoded colour image).
    pub fn burns_overlay(&self) -> bool {
        self.overlay.is_some()
    }

    /// `--record DIR` of a survey of `profile`; with `overlay`, the CCTV text is burnt into
    /// every picture, its clock starting at `started`.
    pub fn for_survey(
        dir: &Path,
        profile: &Profile,
        overlay: bool,
        started: chrono::DateTime<chrono::Local>,
    ) -> std::io::Result<RunRecorder> {
        let mut r = RunRecorder::create(dir)?;
        if overlay {
            r.overlay = Some(OverlayStamp {
                profile: profile.clone(),
                started,
            });
        }
        Ok(r)
    }

    pub fn record(&mut self, frame: &Frame, place: FramePlace<'_>) -> std::io::Result<()> {
        let stem = format!("{:06}", frame.index);
        let burnt = match (&self.overlay, &frame.image) {
            (Some(o), Some(img)) => Some(burn_in(img, &o.lines(frame.t_s, place))?),
            _ => None,
        };
        match (&frame.encoded, burnt.as_ref().or(frame.image.as_ref())) {
            (Some((bytes, ext)), _) if burnt.is_none() => {
                std::fs::write(self.dir.join("frames").join(format!("{stem}.{ext}")), bytes)?;
            }
            (_, Some(img)) => {
                let mut buf = opencv::core::Vector::<u8>::new();
                opencv::imgcodecs::imencode(".png", img, &mut buf, &opencv::core::Vector::new())
                    .map_err(std::io::Error::other)?;
                std::fs::write(
                    self.dir.join("frames").join(format!("{stem}.png")),
                    buf.as_slice(),
                )?;
            }
            // Nothing was received for this frame: keep the row, store an empty file, which
            // the reader reports and skips the same way on replay.
            (_, None) => std::fs::write(self.dir.join("frames").join(format!("{stem}.png")), b"")?,
        }
        let odo = frame.odometry_m.map(|o| format!("{o}")).unwrap_or_default();
        writeln!(self.run_csv, "{},{},{}", frame.index, frame.t_s, odo)?;
        Ok(())
    }
}

impl OverlayStamp {
    fn lines(&self, t_s: f64, place: FramePlace<'_>) -> Vec<String> {
        let at = self.started + chrono::Duration::milliseconds((t_s.max(0.0) * 1e3) as i64);
        let when = at.format("%Y-%m-%d %H:%M:%S").to_string();
        cctv_overlay_lines(&OverlayText {
            when: &when,
            pipe: &self.profile.pipe.name,
            segment: place.segment,
            flow: place.chainage_m.and_then(|c| flow_at(&self.profile, c)),
            chainage_m: place.chainage_m,
        })
    }
}

/// The overlay's lines in white on black boxes over the picture's top-left corner, as a
/// CCTV monitor shows them. OpenCV's Hershey fonts have ASCII only: arrows become `->`.
fn burn_in(img: &Mat, lines: &[String]) -> std::io::Result<Mat> {
    let io = std::io::Error::other;
    let mut out = img.try_clone().map_err(io)?;
    let font = imgproc::FONT_HERSHEY_SIMPLEX;
    let scale = (f64::from(img.cols()) / 800.0).max(0.3);
    let mut y = 0;
    for line in lines {
        let text: String = line
            .replace('→', "->")
            .replace('·', "|")
            .chars()
            .map(|c| if c.is_ascii() { c } else { '?' })
            .collect();
        let mut base = 0;
        let size = imgproc::get_text_size(&text, font, scale, 1, &mut base).map_err(io)?;
        let h = size.height + base + 4;
        let w = (size.width + 4).min(img.cols());
        if y + h > img.rows() {
            break;
        }
        imgproc::rectangle(
            &mut out,
            Rect::new(0, y, w, h),
            Scalar::all(0.0),
            imgproc::FILLED,
            imgproc::LINE_8,
            0,
        )
        .map_err(io)?;
        imgproc::put_text(
            &mut out,
            &text,
            Point::new(2, y + 2 + size.height),
            font,
            scale,
            Scalar::all(255.0),
            1,
            imgproc::LINE_8,
            false,
        )
        .map_err(io)?;
        y += h;
    }
    Ok(out)
}
