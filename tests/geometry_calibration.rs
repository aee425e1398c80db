//! Chessboard calibration on OpenCV's own sample images (package opencv-doc: left01–left14,
//! 9×6 inner corners, 25 mm squares). Skipped, with the reason printed, when they are absent.

use pipescout::perception::geometry::calibration::{calibrate, read_grey, Board};

const DATA: &str = "/usr/share/doc/opencv-doc/examples/data";

#[test]
fn opencv_sample_chessboards_give_opencvs_intrinsics() {
    let names: Vec<String> = (1..=14).map(|i| format!("left{i:02}.jpg")).collect();
    let mut images = Vec::new();
    for n in &names {
        let p = std::path::Path::new(DATA).join(n);
        if let Some(m) = read_grey(&p).unwrap() {
            images.push((n.clone(), m));
        }
    }
    if images.len() < 13 {
        println!("SKIPPED (not run): OpenCV's sample chessboards are not in {DATA} (apt-get install opencv-doc)");
        return;
    }
    let cal = calibrate(&images, &Board::parse("9x6", 25.0).unwrap()).unwrap();
    println!("{cal:?}");
    assert!(cal.rms_px < 1.0, "{cal:?}");
    // OpenCV's published result for this set (left_intrinsics.yml): fx = fy = 535.9,
    // cx = 342.3, cy = 235.6 (fixed aspect ratio; this fit leaves it free).
    for (got, want) in [
        (cal.fx, 535.9),
        (cal.fy, 535.9),
        (cal.cx, 342.3),
        (cal.cy, 235.6),
    ] {
        assert!((got / want - 1.0).abs() < 0.01, "{got} vs {want}: {cal:?}");
    }
    assert_eq!(cal.per_image.len(), 13);
}
