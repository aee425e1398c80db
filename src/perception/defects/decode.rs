//! The arithmetic of a YOLO detector around the network: the letterbox that fits a frame
//! into the network's input, and the decoding of its output tensor in the two layouts in
//! use — YOLOv5's 1×N×(5+C) (box, objectness, class scores per row) and YOLOv8/YOLO11's
//! 1×(4+C)×N (box then class scores, one column per candidate, no objectness). Plain
//! slices in, plain boxes out: tested on hand-built tensors, no OpenCV.

/// How the network's output is laid out.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Layout {
    /// 1×N×(5+C): cx, cy, w, h, objectness, C class scores per candidate.
    YoloV5,
    /// 1×(4+C)×N: the same per candidate minus objectness, stored one channel per row.
    YoloV8,
}

impl Layout {
    /// Which layout a 3-D output of `dims` is, for a model of `classes` classes, and how
    /// many candidates it holds. None when it fits neither.
    pub fn of_output(dims: &[i32], classes: usize) -> Option<(Layout, usize)> {
        let [1, a, b] = dims else {
            return None;
        };
        let (a, b) = (*a as usize, *b as usize);
        if b == 5 + classes {
            Some((Layout::YoloV5, a))
        } else if a == 4 + classes {
            Some((Layout::YoloV8, b))
        } else {
            None
        }
    }
}

/// A box in some image's pixels: x0, y0 (top left) to x1, y1.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BoxPx {
    pub x0: f32,
    pub y0: f32,
    pub x1: f32,
    pub y1: f32,
}

impl BoxPx {
    pub fn from_centre(cx: f32, cy: f32, w: f32, h: f32) -> BoxPx {
        BoxPx {
            x0: cx - w / 2.0,
            y0: cy - h / 2.0,
            x1: cx + w / 2.0,
            y1: cy + h / 2.0,
        }
    }

    pub fn width(&self) -> f32 {
        (self.x1 - self.x0).max(0.0)
    }

    pub fn height(&self) -> f32 {
        (self.y1 - self.y0).max(0.0)
    }

    pub fn area(&self) -> f32 {
        self.width() * self.height()
    }

    pub fn centre(&self) -> (f32, f32) {
        ((self.x0 + self.x1) / 2.0, (self.y0 + self.y1) / 2.0)
    }

    pub fn iou(&self, o: &BoxPx) -> f32 {
        let w = (self.x1.min(o.x1) - self.x0.max(o.x0)).max(0.0);
        let h = (self.y1.min(o.y1) - self.y0.max(o.y0)).max(0.0);
        let inter = w * h;
        let union = self.area() + o.area() - inter;
        if union > 0.0 {
            inter / union
        } else {
            0.0
        }
    }
}

/// One candidate above the confidence threshold, before NMS, in network-input pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Candidate {
    pub class_id: usize,
    pub confidence: f32,
    pub bbox: BoxPx,
}

/// The best class of a candidate's scores, and its score.
fn best_class(scores: impl Iterator<Item = f32>) -> (usize, f32) {
    scores
        .enumerate()
        .fold((0, f32::NEG_INFINITY), |best, (i, s)| {
            if s > best.1 {
                (i, s)
            } else {
                best
            }
        })
}

/// Candidates of `data` (the output tensor, row-major) whose confidence is at least
/// `min_confidence`. YOLOv5's confidence is objectness × the best class score; YOLOv8's is
/// the best class score. `data` must hold `candidates × (5 + classes)` (or `4 + classes`)
/// values; a short tensor yields the candidates it holds whole.
pub fn decode(
    layout: Layout,
    data: &[f32],
    candidates: usize,
    classes: usize,
    min_confidence: f32,
) -> Vec<Candidate> {
    let mut out = Vec::new();
    match layout {
        Layout::YoloV5 => {
            let row = 5 + classes;
            for r in data.chunks_exact(row).take(candidates) {
                let obj = r[4];
                if obj < min_confidence {
                    continue;
                }
                let (class_id, s) = best_class(r[5..].iter().copied());
                let confidence = obj * s;
                if confidence >= min_confidence {
                    out.push(Candidate {
                        class_id,
                        confidence,
                        bbox: BoxPx::from_centre(r[0], r[1], r[2], r[3]),
                    });
                }
            }
        }
        Layout::YoloV8 => {
            if data.len() < (4 + classes) * candidates {
                return out;
            }
            let at = |ch: usize, i: usize| data[ch * candidates + i];
            for i in 0..candidates {
                let (class_id, confidence) = best_class((0..classes).map(|c| at(4 + c, i)));
                if confidence >= min_confidence {
                    out.push(Candidate {
                        class_id,
                        confidence,
                        bbox: BoxPx::from_centre(at(0, i), at(1, i), at(2, i), at(3, i)),
                    });
                }
            }
        }
    }
    out
}

/// How a frame sits in the network's input: scaled by `scale` (aspect kept) and offset by
/// grey bands of `pad_x`, `pad_y` pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Letterbox {
    pub scale: f32,
    pub pad_x: f32,
    pub pad_y: f32,
    /// The scaled frame's size inside the input, pixels.
    pub inner_w: i32,
    pub inner_h: i32,
}

impl Letterbox {
    /// Fit an `image_w × image_h` frame into an `input_w × input_h` input, centred.
    pub fn fit(image_w: i32, image_h: i32, input_w: i32, input_h: i32) -> Letterbox {
        let scale = (input_w as f32 / image_w as f32).min(input_h as f32 / image_h as f32);
        let inner_w = ((image_w as f32 * scale).round() as i32).min(input_w);
        let inner_h = ((image_h as f32 * scale).round() as i32).min(input_h);
        Letterbox {
            scale,
            pad_x: ((input_w - inner_w) / 2) as f32,
            pad_y: ((input_h - inner_h) / 2) as f32,
            inner_w,
            inner_h,
        }
    }

    /// A box in input pixels back in the frame's own pixels, clipped to the frame.
    pub fn to_image(&self, b: &BoxPx, image_w: i32, image_h: i32) -> BoxPx {
        let (w, h) = (image_w as f32, image_h as f32);
        let f = |v: f32, pad: f32, max: f32| ((v - pad) / self.scale).clamp(0.0, max);
        BoxPx {
            x0: f(b.x0, self.pad_x, w),
            y0: f(b.y0, self.pad_y, h),
            x1: f(b.x1, self.pad_x, w),
            y1: f(b.y1, self.pad_y, h),
        }
    }
}

/// The clock position (hours, in (0, 12], 12 = crown, 3 = right looking downstream) of a
/// point of the image about the image centre: a forward camera on the pipe's axis sees the
/// wall at clock c in the direction c from the centre.
pub fn clock_of(x: f32, y: f32, image_w: i32, image_h: i32) -> f64 {
    let dx = (x - image_w as f32 / 2.0) as f64;
    let dy = (y - image_h as f32 / 2.0) as f64;
    let turns = dx.atan2(-dy).rem_euclid(std::f64::consts::TAU) / std::f64::consts::TAU;
    let h = turns * 12.0;
    if h < 0.05 {
        12.0
    } else {
        h
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn yolov5_rows_decode_to_boxes_with_objectness_times_class_score() {
        // Two classes, three candidates: a strong class-1 box, a weak one, a strong class-0.
        #[rustfmt::skip]
        let data = [
            100.0, 50.0, 20.0, 10.0, 0.9, 0.1, 0.8,
            10.0, 10.0, 4.0, 4.0, 0.2, 0.9, 0.1,
            30.0, 40.0, 8.0, 6.0, 0.8, 0.7, 0.2,
        ];
        let c = decode(Layout::YoloV5, &data, 3, 2, 0.25);
        assert_eq!(c.len(), 2);
        assert_eq!(c[0].class_id, 1);
        assert!((c[0].confidence - 0.72).abs() < 1e-6);
        assert_eq!(
            c[0].bbox,
            BoxPx {
                x0: 90.0,
                y0: 45.0,
                x1: 110.0,
                y1: 55.0
            }
        );
        assert_eq!(c[1].class_id, 0);
        assert!((c[1].confidence - 0.56).abs() < 1e-6);
    }

    #[test]
    fn yolov8_columns_decode_to_the_same_boxes() {
        // The same three candidates, transposed: channel-major, no objectness.
        #[rustfmt::skip]
        let data = [
            100.0, 10.0, 30.0, // cx
            50.0, 10.0, 40.0,  // cy
            20.0, 4.0, 8.0,    // w
            10.0, 4.0, 6.0,    // h
            0.09, 0.18, 0.56,  // class 0
            0.72, 0.02, 0.16,  // class 1
        ];
        let c = decode(Layout::YoloV8, &data, 3, 2, 0.25);
        assert_eq!(c.len(), 2);
        assert_eq!((c[0].class_id, c[0].confidence), (1, 0.72));
        assert_eq!(c[0].bbox, BoxPx::from_centre(100.0, 50.0, 20.0, 10.0));
        assert_eq!((c[1].class_id, c[1].confidence), (0, 0.56));
        assert_eq!(c[1].bbox, BoxPx::from_centre(30.0, 40.0, 8.0, 6.0));
        // A tensor too short for its shape decodes to nothing rather than reading past it.
        assert!(decode(Layout::YoloV8, &data[..10], 3, 2, 0.25).is_empty());
    }

    #[test]
    fn the_layout_is_told_from_the_output_shape() {
        assert_eq!(
            Layout::of_output(&[1, 1600, 11], 6),
            Some((Layout::YoloV5, 1600))
        );
        assert_eq!(
            Layout::of_output(&[1, 10, 1600], 6),
            Some((Layout::YoloV8, 1600))
        );
        assert_eq!(Layout::of_output(&[1, 10, 1600], 5), None);
        assert_eq!(Layout::of_output(&[1600, 11], 6), None);
    }

    #[test]
    fn a_letterboxed_box_maps_back_to_the_frame() {
        // 320×240 into 320×256: same scale, 8-pixel bands above and below.
        let lb = Letterbox::fit(320, 240, 320, 256);
        assert_eq!((lb.scale, lb.pad_x, lb.pad_y), (1.0, 0.0, 8.0));
        let b = lb.to_image(&BoxPx::from_centre(160.0, 136.0, 40.0, 20.0), 320, 240);
        assert_eq!((b.x0, b.y0, b.x1, b.y1), (140.0, 118.0, 180.0, 138.0));
        // 720×576 into 320×256: scale 4/9, bands at the sides, clipped at the frame.
        let lb = Letterbox::fit(720, 576, 320, 256);
        assert!((lb.scale - 0.4444).abs() < 1e-3);
        assert_eq!((lb.inner_w, lb.inner_h, lb.pad_y), (320, 256, 0.0));
        let b = lb.to_image(&BoxPx::from_centre(300.0, 10.0, 100.0, 40.0), 720, 576);
        assert_eq!((b.x1, b.y0), (720.0, 0.0));
    }

    #[test]
    fn clock_positions_go_round_from_the_crown() {
        let c = |x, y| clock_of(x, y, 320, 240);
        assert!((c(160.0, 20.0) - 12.0).abs() < 1e-9);
        assert!((c(300.0, 120.0) - 3.0).abs() < 1e-9);
        assert!((c(160.0, 230.0) - 6.0).abs() < 1e-9);
        assert!((c(20.0, 120.0) - 9.0).abs() < 1e-9);
    }

    #[test]
    fn iou_of_boxes() {
        let a = BoxPx::from_centre(10.0, 10.0, 10.0, 10.0);
        let b = BoxPx::from_centre(15.0, 10.0, 10.0, 10.0);
        assert!((a.iou(&b) - 50.0 / 150.0).abs() < 1e-6);
        assert_eq!(a.iou(&BoxPx::from_centre(50.0, 50.0, 2.0, 2.0)), 0.0);
    }
}
