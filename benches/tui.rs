//! Time to draw one console frame (state → ratatui buffer) at 80×24 and 200×60, with a
//! camera picture, a part-driven survey, defects and a robot state: the work the UI loop
//! does per redraw, without the terminal write. Target ≤ 2 ms (docs/performance-tui.md).

use criterion::{criterion_group, criterion_main, Criterion};
use crossterm::event::{KeyCode, KeyEvent, KeyModifiers};
use pipescout::profile::Profile;
use pipescout::source::FrameSource;
use pipescout::surveylog::{Evidence, Record};
use pipescout::synth::camera::SimCamera;
use pipescout::tui::app::{App, AppEvent, Mode, PipeInfo, Screen};
use pipescout::tui::view::RobotView;
use pipescout::tui::{draw, KeyConfig};
use ratatui::backend::TestBackend;
use ratatui::Terminal;

fn state(screen: Screen) -> App {
    let profile = Profile::demo();
    let mut a = App::new(
        Mode::Demo,
        PipeInfo::from_profile(&profile),
        KeyConfig::default(),
        false,
    )
    .expect("default keys are valid");
    a.handle(AppEvent::Tick {
        mono_s: 30.0,
        wall: "10:42:07".into(),
    });
    a.handle(AppEvent::Key(KeyEvent::new(
        KeyCode::Up,
        KeyModifiers::NONE,
    )));
    for i in 1..=3u64 {
        a.handle(AppEvent::Record(Record::Joint {
            frame: i * 60,
            t_s: i as f64 * 6.0,
            chainage_m: i as f64 * 2.0,
            count: i,
            how: None,
        }));
    }
    for (c, code, z) in [("roots", "BBA", 7.3), ("crack", "BAB", 13.1)] {
        a.handle(AppEvent::Record(Record::Defect {
            frame: 200,
            t_s: 20.0,
            class: c.into(),
            confidence: 0.8,
            chainage_m: z,
            depth_m: Some(1.1),
            code: code.into(),
            clock: Some(2.0),
            source: None,
            remark: None,
            continuous: None,
            detected: Default::default(),
        }));
    }
    let mut pose = Record::pose(226, 22.6, 6.8);
    if let Record::Pose { evidence, .. } = &mut pose {
        *evidence = Some(Evidence::Odometry);
    }
    a.handle(AppEvent::Record(pose));
    a.handle(AppEvent::Robot(RobotView::at_rest()));
    // The simulated camera 6.1 m into the demo pipe, as the console would show it.
    let mut camera = SimCamera::new(&profile, 1, Box::new(|| 6.1), true);
    let frame = camera.next_frame().expect("a frame").expect("rendered");
    let picture =
        pipescout::tui::survey::picture_of(&frame, None, profile.camera.width).expect("a picture");
    a.handle(AppEvent::Camera(picture));
    a.screen = screen;
    a
}

fn bench(c: &mut Criterion) {
    for (w, h) in [(80u16, 24u16), (200, 60)] {
        for screen in [Screen::Survey, Screen::Camera, Screen::Drives] {
            let app = state(screen);
            let mut term = Terminal::new(TestBackend::new(w, h)).expect("test backend");
            c.bench_function(&format!("draw {} {w}x{h}", screen.title()), |b| {
                b.iter(|| {
                    term.draw(|f| draw(&app, f)).expect("draw");
                })
            });
        }
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
