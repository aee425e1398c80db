//! Chessboard camera calibration (Zhang's method through OpenCV): find the board's inner
//! corners in each image (`findChessboardCorners`, refined by `cornerSubPix`), then
//! `calibrateCamera` for K, the distortion k1 k2 p1 p2 k3, the RMS reprojection error and each
//! image's own error. An image where the board is not found, or of another size than the
//! rest, is refused by name with the reason, never silently used or dropped.

use opencv::calib3d;
use opencv::core::{self, Mat, Point2f, Point3f, Size, TermCriteria, Vector};
use opencv::imgproc;
use opencv::prelude::*;

/// A chessboard: its inner corners across and down, and its square's side.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Board {
    pub cols: u32,
    pub rows: u32,
    pub square_mm: f64,
}

impl Board {
    /// A board from `COLSxROWS` (inner corners, e.g. `9x6`) and its square size.
    pub fn parse(size: &str, square_mm: f64) -> Result<Board, String> {
        let (c, r) = size
            .split_once(['x', 'X'])
            .ok_or_else(|| format!("board size {size:?} must be COLSxROWS, e.g. 9x6"))?;
        let n = |s: &str, what: &str| -> Result<u32, String> {
            match s.trim().parse::<u32>() {
                Ok(v) if v >= 2 => Ok(v),
                _ => Err(format!(
                    "board size {size:?}: {what} must be a whole number of inner corners ≥ 2, found {s:?}"
                )),
            }
        };
        if !(square_mm.is_finite() && square_mm > 0.0) {
            return Err(format!(
                "square size must be a positive number of millimetres, found {square_mm}"
            ));
        }
        Ok(Board {
            cols: n(c, "COLS")?,
            rows: n(r, "ROWS")?,
            square_mm,
        })
    }

    fn pattern(&self) -> Size {
        Size::new(self.cols as i32, self.rows as i32)
    }

    /// The corners on the board's plane, metres, row by row as OpenCV finds them.
    fn object_points(&self) -> Vector<Point3f> {
        let s = (self.square_mm / 1000.0) as f32;
        (0..self.rows)
            .flat_map(|r| {
                (0..self.cols).map(move |c| Point3f::new(c as f32 * s, r as f32 * s, 0.0))
            })
            .collect()
    }
}

/// An image not used, and why.
#[derive(Debug, Clone, PartialEq)]
pub struct Refusal {
    pub name: String,
    pub reason: String,
}

/// One used image's RMS reprojection error, pixels.
#[derive(Debug, Clone, PartialEq)]
pub struct ImageError {
    pub name: String,
    pub rms_px: f64,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Calibration {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    /// k1 k2 p1 p2 k3.
    pub dist: [f64; 5],
    /// Over all corners of all used images, pixels.
    pub rms_px: f64,
    pub width: u32,
    pub height: u32,
    pub per_image: Vec<ImageError>,
    pub refused: Vec<Refusal>,
}

#[derive(Debug, thiserror::Error)]
pub enum CalibrationError {
    #[error("{}", too_few_message(*.found, *.needed, .refused))]
    TooFewBoards {
        found: usize,
        needed: usize,
        refused: Vec<Refusal>,
    },
    #[error("OpenCV failed: {0}")]
    OpenCv(#[from] opencv::Error),
}

fn too_few_message(found: usize, needed: usize, refused: &[Refusal]) -> String {
    let mut s =
        format!("the board was found in {found} image(s); calibration needs at least {needed}");
    for r in refused {
        s.push_str(&format!("\n  refused {}: {}", r.name, r.reason));
    }
    s
}

/// Fewest boards `calibrateCamera` is asked to fit 4 intrinsics and 5 distortion
/// coefficients (and 6 pose parameters an image) to.
pub const MIN_BOARDS: usize = 3;

/// The board's inner corners in a grey image, refined to sub-pixel; None when not found.
pub fn find_corners(grey: &Mat, board: &Board) -> opencv::Result<Option<Vector<Point2f>>> {
    let mut corners: Vector<Point2f> = Vector::new();
    let flags = calib3d::CALIB_CB_ADAPTIVE_THRESH | calib3d::CALIB_CB_NORMALIZE_IMAGE;
    if !calib3d::find_chessboard_corners(grey, board.pattern(), &mut corners, flags)? {
        return Ok(None);
    }
    let criteria = TermCriteria::new(
        core::TermCriteria_Type::COUNT as i32 | core::TermCriteria_Type::EPS as i32,
        30,
        0.001,
    )?;
    imgproc::corner_sub_pix(
        grey,
        &mut corners,
        Size::new(11, 11),
        Size::new(-1, -1),
        criteria,
    )?;
    Ok(Some(corners))
}

/// Calibrate from named grey images (8-bit). Images without the board, or of a size other
/// than the first usable one, are refused; fewer than [`MIN_BOARDS`] boards is an error that
/// lists every refusal.
pub fn calibrate(images: &[(String, Mat)], board: &Board) -> Result<Calibration, CalibrationError> {
    let mut refused = Vec::new();
    let mut used = Vec::new();
    let mut image_points: Vector<Vector<Point2f>> = Vector::new();
    let mut size: Option<Size> = None;
    for (name, grey) in images {
        let here = grey.size()?;
        if let Some(s) = size.filter(|s| *s != here) {
            refused.push(Refusal {
                name: name.clone(),
                reason: format!(
                    "{}×{} pixels, the other images are {}×{}",
                    here.width, here.height, s.width, s.height
                ),
            });
            continue;
        }
        match find_corners(grey, board)? {
            Some(c) => {
                size = Some(here);
                used.push(name.clone());
                image_points.push(c);
            }
            None => refused.push(Refusal {
                name: name.clone(),
                reason: format!(
                    "no {}x{} chessboard found (check the board size counts inner corners)",
                    board.cols, board.rows
                ),
            }),
        }
    }
    let Some(size) = size.filter(|_| used.len() >= MIN_BOARDS) else {
        return Err(CalibrationError::TooFewBoards {
            found: used.len(),
            needed: MIN_BOARDS,
            refused,
        });
    };
    let object_points: Vector<Vector<Point3f>> =
        (0..used.len()).map(|_| board.object_points()).collect();
    let mut k = Mat::default();
    let mut dist = Mat::default();
    let (mut rvecs, mut tvecs) = (Vector::<Mat>::new(), Vector::<Mat>::new());
    let (mut sd_in, mut sd_ex, mut per_view) = (Mat::default(), Mat::default(), Mat::default());
    let criteria = TermCriteria::new(
        core::TermCriteria_Type::COUNT as i32 | core::TermCriteria_Type::EPS as i32,
        30,
        f64::EPSILON,
    )?;
    let rms_px = calib3d::calibrate_camera_extended(
        &object_points,
        &image_points,
        size,
        &mut k,
        &mut dist,
        &mut rvecs,
        &mut tvecs,
        &mut sd_in,
        &mut sd_ex,
        &mut per_view,
        0,
        criteria,
    )?;
    let at = |r: i32, c: i32| k.at_2d::<f64>(r, c).copied();
    let mut d = [0.0; 5];
    for (i, v) in d.iter_mut().enumerate() {
        *v = *dist.at::<f64>(i as i32)?;
    }
    let per_image = used
        .into_iter()
        .enumerate()
        .map(|(i, name)| {
            Ok(ImageError {
                name,
                rms_px: *per_view.at::<f64>(i as i32)?,
            })
        })
        .collect::<opencv::Result<Vec<_>>>()?;
    Ok(Calibration {
        fx: at(0, 0)?,
        fy: at(1, 1)?,
        cx: at(0, 2)?,
        cy: at(1, 2)?,
        dist: d,
        rms_px,
        width: size.width as u32,
        height: size.height as u32,
        per_image,
        refused,
    })
}

/// Read an image file as grey 8-bit; None when OpenCV cannot read it as an image.
pub fn read_grey(path: &std::path::Path) -> opencv::Result<Option<Mat>> {
    let m =
        opencv::imgcodecs::imread(&path.to_string_lossy(), opencv::imgcodecs::IMREAD_GRAYSCALE)?;
    Ok((!m.empty()).then_some(m))
}
