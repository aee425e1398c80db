//! Frame sources: a recorded run directory (CONTRACT section 1), a video file, a live
//! camera. Each streams [`Frame`]s one at a time (none loads a whole run) with its
//! timestamp and odometry reading. A frame whose image is missing or corrupt still comes
//! through, with `image: None` and the reason, so the survey logs it and keeps a pose for it.

pub mod boxes;
mod recorder;
mod run_dir;
mod video;

pub use recorder::{FramePlace, RunRecorder};
pub use run_dir::{
    list_frames, read_labels, read_run_csv, read_truth, Labels, ReadDecodeTimes, RunDirSource,
    RunRow, TruthRow,
};
pub use video::VideoSource;

use opencv::core::Mat;
use thiserror::Error;

#[derive(Debug, Error)]
pub enum SourceError {
    #[error("{path}: {message}")]
    Run { path: String, message: String },
    #[error("{path}:{line}: {message}")]
    Csv {
        path: String,
        line: u64,
        message: String,
    },
    #[error("{what}: {message}")]
    Device { what: String, message: String },
}

/// One frame as the survey receives it.
pub struct Frame {
    /// Zero-based index in the run (the `frame` column).
    pub index: u64,
    pub t_s: f64,
    pub odometry_m: Option<f64>,
    /// Decoded BGR image, or `None` when it could not be read (see `problem`).
    pub image: Option<Mat>,
    /// The encoded bytes as received, kept so a recording replays bit for bit.
    pub encoded: Option<(Vec<u8>, &'static str)>,
    pub problem: Option<String>,
}

/// Anything that yields frames in time order.
pub trait FrameSource: Send {
    /// The next frame, `None` at the end, or an error that ends the source.
    fn next_frame(&mut self) -> Option<Result<Frame, SourceError>>;
    /// How many frames the source will yield, when known (for progress and ETA).
    fn len_hint(&self) -> Option<u64>;
    /// A description for logs: the path or `camera:0`.
    fn describe(&self) -> String;
    /// A live source (a camera): its frames are taken now, stamped with the session's
    /// clock and the robot's odometry. A recording keeps its own times and odometry.
    fn is_live(&self) -> bool {
        false
    }
    /// The size (width, height) of the frames to come, when the source can tell before
    /// yielding one (a profile without a camera size takes it from here).
    fn frame_size(&self) -> Option<(u32, u32)> {
        None
    }
    /// The consumer needs only a grey image, at least `width` pixels wide: a source that
    /// can decode straight to grey at a reduced size may (JPEG's DCT scaling does it for a
    /// fraction of a full decode and resize). Frames it yields then carry a one-channel
    /// image. Sources that cannot ignore it.
    fn want_grey_at_least(&mut self, _width: u32) {}
}

/// The `imdecode` flag for grey frames at least `want` wide out of frames `frame_width`
/// wide: reduced 4× or 2× when that still holds `want` pixels, else plain colour (the
/// pipeline then converts and resizes itself, as for every other source).
pub fn reduced_grey_flag(frame_width: u32, want: u32) -> i32 {
    use opencv::imgcodecs::{IMREAD_COLOR, IMREAD_REDUCED_GRAYSCALE_2, IMREAD_REDUCED_GRAYSCALE_4};
    match want {
        0 => IMREAD_COLOR,
        w if frame_width >= 4 * w => IMREAD_REDUCED_GRAYSCALE_4,
        w if frame_width >= 2 * w => IMREAD_REDUCED_GRAYSCALE_2,
        _ => IMREAD_COLOR,
    }
}

/// Open a source from its spelling on the command line: a run directory, `camera:N`, or a
/// video file.
pub fn open_source(spec: &str) -> Result<Box<dyn FrameSource>, SourceError> {
    if let Some(n) = spec.strip_prefix("camera:") {
        let index: i32 = n.parse().map_err(|_| SourceError::Device {
            what: spec.to_string(),
            message: "expected camera:N with N a camera number".into(),
        })?;
        return Ok(Box::new(VideoSource::camera(index)?));
    }
    let path = std::path::Path::new(spec);
    if path.is_dir() {
        return Ok(Box::new(RunDirSource::open(path)?));
    }
    if path.is_file() {
        return Ok(Box::new(VideoSource::file(path)?));
    }
    Err(SourceError::Run {
        path: spec.to_string(),
        message: "no such run directory, video file or camera:N".into(),
    })
}

/// Decode image bytes with OpenCV; an error explains why the frame is unusable.
pub fn decode_image(bytes: &[u8]) -> Result<Mat, String> {
    decode_image_as(bytes, opencv::imgcodecs::IMREAD_COLOR)
}

/// Decode image bytes with an `imdecode` flag (colour, or reduced grey).
pub fn decode_image_as(bytes: &[u8], flag: i32) -> Result<Mat, String> {
    use opencv::prelude::*;
    if bytes.is_empty() {
        return Err("empty image file".into());
    }
    let buf = opencv::core::Vector::<u8>::from_slice(bytes);
    let mat =
        opencv::imgcodecs::imdecode(&buf, flag).map_err(|e| format!("cannot decode image: {e}"))?;
    if mat.empty() {
        return Err("not a decodable PNG or JPEG image".into());
    }
    Ok(mat)
}
