//! Video files and live cameras through OpenCV's VideoCapture. They carry no odometry of
//! their own (a live survey adds the robot's wheel odometry beside them).

use super::{Frame, FrameSource, SourceError};
use opencv::prelude::*;
use opencv::videoio::{self, VideoCapture};
use std::time::Instant;

pub struct VideoSource {
    cap: VideoCapture,
    what: String,
    index: u64,
    fps: f64,
    live_start: Option<Instant>,
    total: Option<u64>,
}

fn dev_err(what: &str, e: impl std::fmt::Display) -> SourceError {
    SourceError::Device {
        what: what.to_string(),
        message: e.to_string(),
    }
}

impl VideoSource {
    pub fn file(path: &std::path::Path) -> Result<VideoSource, SourceError> {
        let what = path.display().to_string();
        // FFmpeg only: letting every back-end try a file that is not a video prints each
        // one's complaint (GStreamer's among them) before pipescout's own message.
        let cap =
            VideoCapture::from_file(&what, videoio::CAP_FFMPEG).map_err(|e| dev_err(&what, e))?;
        if !cap.is_opened().map_err(|e| dev_err(&what, e))? {
            return Err(dev_err(
                &what,
                "not a video file OpenCV can open (and not a run directory)",
            ));
        }
        let fps = cap.get(videoio::CAP_PROP_FPS).unwrap_or(0.0);
        let n = cap.get(videoio::CAP_PROP_FRAME_COUNT).unwrap_or(0.0);
        Ok(VideoSource {
            cap,
            what,
            index: 0,
            fps: if fps > 0.0 { fps } else { 25.0 },
            live_start: None,
            total: (n > 0.0).then_some(n as u64),
        })
    }

    pub fn camera(index: i32) -> Result<VideoSource, SourceError> {
        let what = format!("camera:{index}");
        let cap = VideoCapture::new(index, videoio::CAP_ANY).map_err(|e| dev_err(&what, e))?;
        if !cap.is_opened().map_err(|e| dev_err(&what, e))? {
            return Err(dev_err(
                &what,
                "camera did not open (is it connected, and is /dev/video* readable?)",
            ));
        }
        Ok(VideoSource {
            cap,
            what,
            index: 0,
            fps: 25.0,
            live_start: Some(Instant::now()),
            total: None,
        })
    }
}

impl FrameSource for VideoSource {
    fn frame_size(&self) -> Option<(u32, u32)> {
        let w = self.cap.get(opencv::videoio::CAP_PROP_FRAME_WIDTH).ok()?;
        let h = self.cap.get(opencv::videoio::CAP_PROP_FRAME_HEIGHT).ok()?;
        (w >= 1.0 && h >= 1.0).then_some((w as u32, h as u32))
    }

    fn next_frame(&mut self) -> Option<Result<Frame, SourceError>> {
        let mut mat = Mat::default();
        match self.cap.read(&mut mat) {
            Ok(true) if !mat.empty() => {}
            Ok(_) => return None,
            Err(e) => return Some(Err(dev_err(&self.what, e))),
        }
        let t_s = match self.live_start {
            Some(start) => start.elapsed().as_secs_f64(),
            None => self.index as f64 / self.fps,
        };
        let frame = Frame {
            index: self.index,
            t_s,
            odometry_m: None,
            image: Some(mat),
            encoded: None,
            problem: None,
        };
        self.index += 1;
        Some(Ok(frame))
    }

    fn len_hint(&self) -> Option<u64> {
        self.total
    }

    fn is_live(&self) -> bool {
        self.live_start.is_some()
    }

    fn describe(&self) -> String {
        self.what.clone()
    }
}
