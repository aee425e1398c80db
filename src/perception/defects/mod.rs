//! Defect detection: an ONNX YOLO model run with OpenCV DNN, one frame in, the defects it
//! shows out (class, confidence, box in the frame's own pixels). The project ships its own
//! model (`models/defects.onnx`, trained by `scripts/train_defects.py`, compiled into the
//! binary); a crew can load another with its side file `MODEL.classes.toml`. YOLOv5 and
//! YOLOv8/11 output layouts are both read (see [`decode`]). Knows nothing of chainage,
//! tracking or logs: the survey's defect tracker turns detections into events.

pub mod classes;
pub mod decode;

use classes::{Channels, ClassTable, ClassTableError};
use decode::{BoxPx, Candidate, Layout, Letterbox};
use opencv::core::{Mat, Rect2d, Scalar, Size, Vector};
use opencv::dnn;
use opencv::prelude::*;
use std::path::Path;

/// The shipped model and its class table, part of the program (nothing is downloaded).
pub const SHIPPED_MODEL: &[u8] = include_bytes!("../../../models/defects.onnx");
pub const SHIPPED_CLASSES: &str = include_str!("../../../models/defects.classes.toml");

/// Confidence below which a candidate is dropped, and the IoU above which NMS drops the
/// weaker of two same-class boxes. 0.4 keeps precision high on the held-out synthetic set
/// (docs/defects.md); a survey would rather miss a frame than log a phantom defect, as the
/// tracker sees a real one in many frames.
pub const MIN_CONFIDENCE: f32 = 0.4;
pub const NMS_IOU: f32 = 0.45;
/// Value of the letterbox bands (YOLO's grey).
const PAD_VALUE: f64 = 114.0;

/// One defect seen in one frame, in the frame's own pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Detection {
    pub class_id: usize,
    pub confidence: f32,
    pub bbox: BoxPx,
}

#[derive(Debug, thiserror::Error)]
pub enum DefectError {
    #[error("defect model {model}: {message}")]
    Model { model: String, message: String },
    #[error(transparent)]
    Classes(#[from] ClassTableError),
    #[error("defect model: opencv: {0}")]
    OpenCv(#[from] opencv::Error),
}

pub struct DefectDetector {
    net: dnn::Net,
    classes: ClassTable,
    layout: Layout,
    candidates: usize,
    min_confidence: f32,
    nms_iou: f32,
    scaled: Mat,
    input: Mat,
}

impl DefectDetector {
    /// The project's own model, compiled in.
    pub fn shipped() -> Result<DefectDetector, DefectError> {
        let classes = ClassTable::from_toml_str(SHIPPED_CLASSES, "<shipped defects.classes.toml>")?;
        let net = dnn::read_net_from_onnx_buffer(&Vector::from_slice(SHIPPED_MODEL))?;
        DefectDetector::from_net(net, classes, "<shipped defects.onnx>")
    }

    /// A model file and the class table beside it (`MODEL.classes.toml`).
    pub fn load(model: &Path) -> Result<DefectDetector, DefectError> {
        let name = model.display().to_string();
        if !model.is_file() {
            return Err(DefectError::Model {
                model: name,
                message: "no such file".into(),
            });
        }
        let side = ClassTable::side_file_of(model);
        let classes = ClassTable::load(&side)?;
        let net = dnn::read_net_from_onnx(&name).map_err(|e| DefectError::Model {
            model: name.clone(),
            message: format!("OpenCV cannot load it as ONNX: {}", e.message),
        })?;
        DefectDetector::from_net(net, classes, &name)
    }

    /// Run the network once on a blank input to learn its output layout, so a model that
    /// fits neither layout is refused at load, not in the middle of a survey.
    fn from_net(
        mut net: dnn::Net,
        classes: ClassTable,
        name: &str,
    ) -> Result<DefectDetector, DefectError> {
        net.set_preferable_backend(dnn::DNN_BACKEND_OPENCV)?;
        net.set_preferable_target(dnn::DNN_TARGET_CPU)?;
        let (w, h) = (classes.input.width as i32, classes.input.height as i32);
        let blank = Mat::new_rows_cols_with_default(h, w, opencv::core::CV_8UC3, Scalar::all(0.0))?;
        let mut d = DefectDetector {
            net,
            layout: Layout::YoloV5,
            candidates: 0,
            classes,
            min_confidence: MIN_CONFIDENCE,
            nms_iou: NMS_IOU,
            scaled: Mat::default(),
            input: Mat::default(),
        };
        let out = d.forward(&blank).map_err(|e| DefectError::Model {
            model: name.into(),
            message: format!(
                "OpenCV cannot run it on a {w}x{h} input (the side file's input size): {}",
                e.message
            ),
        })?;
        let dims = out.mat_size().to_vec();
        let n = d.classes.len();
        let (layout, candidates) =
            Layout::of_output(&dims, n).ok_or_else(|| DefectError::Model {
                model: name.into(),
                message: format!(
                    "output {dims:?} fits neither YOLOv5 [1, N, {}] nor YOLOv8 [1, {}, N] \
                     for the {n} classes of its side file",
                    5 + n,
                    4 + n
                ),
            })?;
        d.layout = layout;
        d.candidates = candidates;
        Ok(d)
    }

    pub fn classes(&self) -> &ClassTable {
        &self.classes
    }

    pub fn layout(&self) -> Layout {
        self.layout
    }

    pub fn set_min_confidence(&mut self, c: f32) {
        self.min_confidence = c;
    }

    /// Letterbox `bgr` into the network's input and run it; the raw output tensor.
    fn forward(&mut self, bgr: &Mat) -> opencv::Result<Mat> {
        let (w, h) = (
            self.classes.input.width as i32,
            self.classes.input.height as i32,
        );
        let lb = Letterbox::fit(bgr.cols(), bgr.rows(), w, h);
        let src = if lb.inner_w != bgr.cols() || lb.inner_h != bgr.rows() {
            opencv::imgproc::resize(
                bgr,
                &mut self.scaled,
                Size::new(lb.inner_w, lb.inner_h),
                0.0,
                0.0,
                opencv::imgproc::INTER_AREA,
            )?;
            &self.scaled
        } else {
            bgr
        };
        let (top, left) = (lb.pad_y as i32, lb.pad_x as i32);
        opencv::core::copy_make_border(
            src,
            &mut self.input,
            top,
            h - lb.inner_h - top,
            left,
            w - lb.inner_w - left,
            opencv::core::BORDER_CONSTANT,
            Scalar::all(PAD_VALUE),
        )?;
        let blob = dnn::blob_from_image(
            &self.input,
            1.0 / 255.0,
            Size::new(w, h),
            Scalar::all(0.0),
            self.classes.input.channels == Channels::Rgb,
            false,
            opencv::core::CV_32F,
        )?;
        self.net.set_input(&blob, "", 1.0, Scalar::all(0.0))?;
        self.net.forward_single("")
    }

    /// The defects in one frame (BGR, or grey), boxes in its own pixels, best first.
    pub fn detect(&mut self, frame: &Mat) -> Result<Vec<Detection>, DefectError> {
        let bgr_owned;
        let bgr = if frame.channels() == 1 {
            let mut m = Mat::default();
            opencv::imgproc::cvt_color_def(frame, &mut m, opencv::imgproc::COLOR_GRAY2BGR)?;
            bgr_owned = m;
            &bgr_owned
        } else {
            frame
        };
        let out = self.forward(bgr)?;
        let data = out.data_typed::<f32>()?;
        let cands = decode::decode(
            self.layout,
            data,
            self.candidates,
            self.classes.len(),
            self.min_confidence,
        );
        let kept = nms_per_class(&cands, self.min_confidence, self.nms_iou)?;
        let lb = Letterbox::fit(
            bgr.cols(),
            bgr.rows(),
            self.classes.input.width as i32,
            self.classes.input.height as i32,
        );
        let mut dets: Vec<Detection> = kept
            .into_iter()
            .map(|c| Detection {
                class_id: c.class_id,
                confidence: c.confidence,
                bbox: lb.to_image(&c.bbox, bgr.cols(), bgr.rows()),
            })
            .filter(|d| d.bbox.area() > 0.0)
            .collect();
        dets.sort_by(|a, b| b.confidence.total_cmp(&a.confidence));
        Ok(dets)
    }
}

/// OpenCV's NMS, class by class (a root and a crack may overlap; two roots boxes may not).
fn nms_per_class(
    cands: &[Candidate],
    min_confidence: f32,
    nms_iou: f32,
) -> opencv::Result<Vec<Candidate>> {
    let mut kept = Vec::new();
    let mut classes: Vec<usize> = cands.iter().map(|c| c.class_id).collect();
    classes.sort_unstable();
    classes.dedup();
    for class in classes {
        let of: Vec<&Candidate> = cands.iter().filter(|c| c.class_id == class).collect();
        let boxes: Vector<Rect2d> = of
            .iter()
            .map(|c| {
                let b = c.bbox;
                Rect2d::new(
                    b.x0 as f64,
                    b.y0 as f64,
                    b.width() as f64,
                    b.height() as f64,
                )
            })
            .collect();
        let scores: Vector<f32> = of.iter().map(|c| c.confidence).collect();
        let mut idx = Vector::<i32>::new();
        dnn::nms_boxes_f64(&boxes, &scores, min_confidence, nms_iou, &mut idx, 1.0, 0)?;
        kept.extend(idx.iter().filter_map(|i| of.get(i as usize).map(|c| **c)));
    }
    Ok(kept)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nms_keeps_the_best_of_overlapping_boxes_of_one_class_only() {
        let c = |class_id, confidence, cx| Candidate {
            class_id,
            confidence,
            bbox: BoxPx::from_centre(cx, 50.0, 20.0, 20.0),
        };
        let cands = [
            c(0, 0.9, 50.0),
            c(0, 0.8, 52.0),
            c(1, 0.7, 51.0),
            c(0, 0.6, 150.0),
        ];
        let mut kept = nms_per_class(&cands, 0.4, 0.45).unwrap();
        kept.sort_by(|a, b| b.confidence.total_cmp(&a.confidence));
        let got: Vec<(usize, f32)> = kept.iter().map(|k| (k.class_id, k.confidence)).collect();
        assert_eq!(got, vec![(0, 0.9), (1, 0.7), (0, 0.6)]);
    }

    #[test]
    fn the_shipped_model_loads_and_reads_a_yolov5_layout() {
        let d = DefectDetector::shipped().expect("shipped model loads");
        assert_eq!(d.layout(), Layout::YoloV5);
        assert_eq!(d.classes().len(), 6);
    }

    #[test]
    fn the_yolov8_layout_export_of_the_same_network_finds_the_same_defects() {
        let path = Path::new(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/models/defects-v8.onnx"
        ));
        let mut v8 = DefectDetector::load(path).expect("v8-layout model loads");
        assert_eq!(v8.layout(), Layout::YoloV8);
        let mut v5 = DefectDetector::shipped().unwrap();
        let profile = crate::profile::Profile::demo();
        let mut seen = 0;
        for i in 0..6 {
            let img = crate::synth::dataset::render_defect_image(&profile, 4242, i, None).unwrap();
            let mat = crate::source::decode_image(&img.jpeg).unwrap();
            let (a, b) = (v5.detect(&mat).unwrap(), v8.detect(&mat).unwrap());
            assert_eq!(a.len(), b.len(), "image {i}");
            for (x, y) in a.iter().zip(&b) {
                assert_eq!(x.class_id, y.class_id);
                assert!((x.confidence - y.confidence).abs() < 1e-3);
                assert!(x.bbox.iou(&y.bbox) > 0.99);
            }
            seen += a.len();
        }
        assert!(seen > 0, "six images with defects should show some");
    }

    #[test]
    fn a_missing_model_or_side_file_is_named() {
        let e = DefectDetector::load(Path::new("/nonexistent/m.onnx"))
            .err()
            .expect("refused");
        assert!(
            e.to_string().contains("/nonexistent/m.onnx: no such file"),
            "{e}"
        );
        let dir = tempfile::tempdir().unwrap();
        let m = dir.path().join("m.onnx");
        std::fs::write(&m, b"not onnx").unwrap();
        let e = DefectDetector::load(&m).err().expect("refused");
        assert!(e.to_string().contains("m.classes.toml: cannot read"), "{e}");
        std::fs::write(dir.path().join("m.classes.toml"), SHIPPED_CLASSES).unwrap();
        let e = DefectDetector::load(&m).err().expect("refused");
        assert!(e.to_string().contains("cannot load it as ONNX"), "{e}");
    }
}
