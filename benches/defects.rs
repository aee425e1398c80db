//! Criterion bench of the defect detector on one core at its input size: the real path
//! (letterbox, blob, OpenCV DNN forward of the shipped ONNX, decode, NMS) on 320×240 frames
//! the synthesiser renders with defects. `cargo bench --bench defects`.

use criterion::{criterion_group, criterion_main, Criterion};
use pipescout::perception::defects::DefectDetector;
use pipescout::profile::Profile;
use pipescout::source::decode_image;
use pipescout::synth::dataset::render_defect_image;

fn bench_detector(c: &mut Criterion) {
    // One core, as the survey's budget is counted.
    opencv::core::set_num_threads(1).expect("opencv threads");
    let profile = Profile::demo();
    let frames: Vec<_> = (0..8)
        .map(|i| {
            let img = render_defect_image(&profile, 77, i, None).expect("render");
            decode_image(&img.jpeg).expect("decode")
        })
        .collect();
    let mut det = DefectDetector::shipped().expect("shipped model");
    let mut i = 0;
    c.bench_function("defects_detect_320x240_one_core", |b| {
        b.iter(|| {
            i = (i + 1) % frames.len();
            det.detect(&frames[i]).expect("detect")
        })
    });
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(30);
    targets = bench_detector
}
criterion_main!(benches);
