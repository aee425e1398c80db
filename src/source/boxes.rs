//! A run's optional `boxes/` labels (CONTRACT section 1): one YOLO-format text file per
//! labelled frame, named as the frame with `.txt`, lines `class cx cy w h` normalised to the
//! image size; class 0 is a joint ring, 1 an obstacle or defect. A missing file means the
//! frame is not labelled; an empty one, labelled with nothing in it.

use super::SourceError;
use std::path::{Path, PathBuf};

/// The class of a joint ring in `boxes/`.
pub const JOINT_CLASS: u32 = 0;

/// One labelled box, normalised to the image size.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct YoloBox {
    pub class: u32,
    pub cx: f64,
    pub cy: f64,
    pub w: f64,
    pub h: f64,
}

impl YoloBox {
    /// The box as one line of a YOLO label file.
    pub fn to_line(&self) -> String {
        format!(
            "{} {:.6} {:.6} {:.6} {:.6}",
            self.class, self.cx, self.cy, self.w, self.h
        )
    }

    /// A ring's radius in pixels of a `w × h` image from its box: from both sides when the
    /// whole ring is boxed, from the longer one when it runs off the picture.
    pub fn ring_radius_px(&self, w: f64, h: f64) -> f64 {
        if self.touches_border() {
            (self.w * w).max(self.h * h) / 2.0
        } else {
            (self.w * w + self.h * h) / 4.0
        }
    }

    /// Whether the box touches the image's border (the object runs off the picture, so the
    /// box shows only part of it).
    pub fn touches_border(&self) -> bool {
        const EDGE: f64 = 0.005;
        self.cx - self.w / 2.0 <= EDGE
            || self.cy - self.h / 2.0 <= EDGE
            || self.cx + self.w / 2.0 >= 1.0 - EDGE
            || self.cy + self.h / 2.0 >= 1.0 - EDGE
    }
}

/// The label file of frame image `frame` in run `run`: `RUN/boxes/<frame stem>.txt`.
pub fn boxes_path(run: &Path, frame: &Path) -> PathBuf {
    let stem = frame.file_stem().unwrap_or_default();
    run.join("boxes")
        .join(Path::new(stem).with_extension("txt"))
}

/// Parse a YOLO label file's text; `path` names it in errors.
pub fn parse_boxes(path: &Path, text: &str) -> Result<Vec<YoloBox>, SourceError> {
    let err = |line: usize, message: String| SourceError::Csv {
        path: path.display().to_string(),
        line: line as u64,
        message,
    };
    let mut out = Vec::new();
    for (i, raw) in text.lines().enumerate() {
        let line = raw.trim();
        if line.is_empty() {
            continue;
        }
        let fields: Vec<&str> = line.split_whitespace().collect();
        if fields.len() != 5 {
            return Err(err(
                i + 1,
                format!("expected `class cx cy w h`, found {} fields", fields.len()),
            ));
        }
        let class: u32 = fields[0].parse().map_err(|_| {
            err(
                i + 1,
                format!("class must be a whole number, found `{}`", fields[0]),
            )
        })?;
        let mut v = [0.0f64; 4];
        for (slot, (name, text)) in v
            .iter_mut()
            .zip(["cx", "cy", "w", "h"].iter().zip(&fields[1..]))
        {
            *slot = text
                .parse()
                .ok()
                .filter(|x: &f64| x.is_finite() && (0.0..=1.0).contains(x))
                .ok_or_else(|| {
                    err(
                        i + 1,
                        format!("{name} must be a number in 0..1 (normalised), found `{text}`"),
                    )
                })?;
        }
        out.push(YoloBox {
            class,
            cx: v[0],
            cy: v[1],
            w: v[2],
            h: v[3],
        });
    }
    Ok(out)
}

/// The boxes of one frame: None when the frame has no label file.
pub fn read_boxes(run: &Path, frame: &Path) -> Result<Option<Vec<YoloBox>>, SourceError> {
    let path = boxes_path(run, frame);
    match std::fs::read_to_string(&path) {
        Ok(text) => parse_boxes(&path, &text).map(Some),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(e) => Err(SourceError::Run {
            path: path.display().to_string(),
            message: format!("cannot read: {e}"),
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_label_file_round_trips() {
        let b = YoloBox {
            class: 0,
            cx: 0.5,
            cy: 0.45,
            w: 0.6,
            h: 0.8,
        };
        let parsed = parse_boxes(Path::new("x.txt"), &format!("{}\n\n", b.to_line())).unwrap();
        assert_eq!(parsed, vec![b]);
        assert!(!b.touches_border());
    }

    #[test]
    fn bad_lines_name_the_file_line_and_field() {
        let e = parse_boxes(
            Path::new("boxes/000040.txt"),
            "0 0.5 0.5 0.2 0.2\n0 0.5 1.7 0.2 0.2\n",
        )
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("boxes/000040.txt") && e.contains('2') && e.contains("cy"),
            "{e}"
        );
        let e = parse_boxes(Path::new("b.txt"), "joint 0.5 0.5 0.2 0.2")
            .unwrap_err()
            .to_string();
        assert!(e.contains("class"), "{e}");
        let e = parse_boxes(Path::new("b.txt"), "0 0.5 0.5")
            .unwrap_err()
            .to_string();
        assert!(e.contains("3 fields"), "{e}");
    }
}
