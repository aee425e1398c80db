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
/// wide: reduced 4× or 2× when that still holds `want` pixels, else grey at full size
/// (JPEG's luma plane as it is: no chroma upsampling or colour conversion, which were a
/// third of a 320×240 frame's decode); `want` 0 asks for colour.
pub fn grey_decode_flag(frame_width: u32, want: u32) -> i32 {
    use opencv::imgcodecs::{
        IMREAD_COLOR, IMREAD_GRAYSCALE, IMREAD_REDUCED_GRAYSCALE_2, IMREAD_REDUCED_GRAYSCALE_4,
    };
    match want {
        0 => IMREAD_COLOR,
        w if frame_width >= 4 * w => IMREAD_REDUCED_GRAYSCALE_4,
        w if frame_width >= 2 * w => IMREAD_REDUCED_GRAYSCALE_2,
        _ => IMREAD_GRAYSCALE,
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

/// Decode image bytes with an `imdecode` flag (colour, or grey, reduced or not).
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

#[cfg(test)]
mod tests {
    use super::*;
    use opencv::core::{Mat, Scalar, Vector, CV_8UC3};
    use opencv::imgcodecs::{
        IMREAD_COLOR, IMREAD_GRAYSCALE, IMREAD_REDUCED_GRAYSCALE_2, IMREAD_REDUCED_GRAYSCALE_4,
    };
    use opencv::prelude::*;

    #[test]
    fn grey_is_decoded_reduced_when_that_holds_the_working_width_else_at_full_size() {
        assert_eq!(grey_decode_flag(320, 0), IMREAD_COLOR);
        assert_eq!(grey_decode_flag(320, 320), IMREAD_GRAYSCALE);
        assert_eq!(grey_decode_flag(160, 320), IMREAD_GRAYSCALE);
        assert_eq!(grey_decode_flag(720, 320), IMREAD_REDUCED_GRAYSCALE_2);
        assert_eq!(grey_decode_flag(1280, 320), IMREAD_REDUCED_GRAYSCALE_4);
    }

    /// The pipeline's grey from a colour decode (`cvtColor`) and JPEG's own luma plane
    /// differ by rounding only: the full-size grey decode is the same picture.
    #[test]
    fn a_full_size_grey_decode_matches_the_grey_of_the_colour_decode() {
        let mut img = Mat::new_rows_cols_with_default(96, 128, CV_8UC3, Scalar::all(0.0)).unwrap();
        for y in 0..96 {
            for x in 0..128 {
                let px = img.at_2d_mut::<opencv::core::Vec3b>(y, x).unwrap();
                *px = [(x * 2) as u8, (y * 2 + x) as u8, (255 - y * 2) as u8].into();
            }
        }
        let mut jpeg = Vector::<u8>::new();
        opencv::imgcodecs::imencode(".jpg", &img, &mut jpeg, &Vector::new()).unwrap();
        let bytes = jpeg.to_vec();
        let colour = decode_image_as(&bytes, IMREAD_COLOR).unwrap();
        let mut via_colour = Mat::default();
        opencv::imgproc::cvt_color(&colour, &mut via_colour, opencv::imgproc::COLOR_BGR2GRAY, 0)
            .unwrap();
        let grey = decode_image_as(&bytes, grey_decode_flag(128, 128)).unwrap();
        assert_eq!(grey.channels(), 1);
        assert_eq!((grey.cols(), grey.rows()), (128, 96));
        let mut diff = Mat::default();
        opencv::core::absdiff(&grey, &via_colour, &mut diff).unwrap();
        let mean = opencv::core::mean(&diff, &opencv::core::no_array()).unwrap()[0];
        // A few pixels where the colour decode clips a saturated colour differ by more.
        let mut off = Mat::default();
        opencv::core::compare(&diff, &Scalar::all(2.0), &mut off, opencv::core::CMP_GT).unwrap();
        let off_share = f64::from(opencv::core::count_non_zero(&off).unwrap()) / (128.0 * 96.0);
        assert!(
            mean < 0.5 && off_share < 0.01,
            "mean {mean:.2}, {off_share:.4} off by > 2"
        );
    }
}
