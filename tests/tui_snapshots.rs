//! Snapshot tests of the operator's console: each builds an `App` state from events (as
//! the UI loop would) and draws it with ratatui's `TestBackend`. Text snapshots show what a
//! person sees; where colour carries meaning (e-stop, faults, defect status) the styles of
//! the cells that carry it are asserted as well, and checked again with NO_COLOR.

use crossterm::event::{KeyCode, KeyEvent, KeyModifiers};
use pipescout::hw::{OperatorCommand, RobotState};
use pipescout::profile::Profile;
use pipescout::surveylog::{Evidence, Record};
use pipescout::tui::app::{App, AppEvent, Effect, Mode, PipeInfo, ReplayStatus, Screen};
use pipescout::tui::view::{
    CameraFrame, Circle, CutterState, DefectBox, LinkHealth, RobotView, Tool,
};
use pipescout::tui::{draw, KeyConfig, OperatorIntent};
use ratatui::backend::TestBackend;
use ratatui::buffer::Buffer;
use ratatui::style::{Color, Modifier};
use ratatui::Terminal;
use std::sync::Arc;

fn app(mode: Mode) -> App {
    let mut a = App::new(
        mode,
        PipeInfo::from_profile(&Profile::demo()),
        KeyConfig::default(),
        false,
    )
    .expect("default keys are valid");
    a.handle(AppEvent::Tick {
        mono_s: 12.0,
        wall: "10:42:07".into(),
    });
    a.log_file = Some("logs/demo-pipe-20261214T1030.jsonl".into());
    a.frame_rate = Some(10.0);
    a
}

fn key(a: &mut App, code: KeyCode) -> Vec<Effect> {
    a.handle(AppEvent::Key(KeyEvent::new(code, KeyModifiers::NONE)))
}

fn pose(a: &mut App, frame: u64, t_s: f64, chainage_m: f64, ev: Evidence) {
    let mut r = Record::pose(frame, t_s, chainage_m);
    if let Record::Pose { evidence, .. } = &mut r {
        *evidence = Some(ev);
    }
    a.handle(AppEvent::Record(r));
}

fn joint(a: &mut App, t_s: f64, chainage_m: f64, count: u64) {
    a.handle(AppEvent::Record(Record::Joint {
        frame: (t_s * 10.0) as u64,
        t_s,
        chainage_m,
        count,
        how: Some("detected".into()),
    }));
}

fn defect(a: &mut App, t_s: f64, class: &str, code: &str, chainage_m: f64, clock: f64) {
    a.handle(AppEvent::Record(Record::Defect {
        frame: (t_s * 10.0) as u64,
        t_s,
        class: class.into(),
        confidence: 0.81,
        chainage_m,
        depth_m: Some(1.2),
        code: code.into(),
        clock: Some(clock),
        source: None,
        remark: None,
        continuous: None,
        detected: Default::default(),
    }));
}

/// A survey part-way down the demo pipe: driven to 6.8 m, three joints counted.
fn surveying() -> App {
    let mut a = app(Mode::Demo);
    a.handle(AppEvent::Robot(RobotView {
        speed_m_s: 0.3,
        left_wheel_rpm: 57.3,
        right_wheel_rpm: 57.3,
        ..RobotView::at_rest()
    }));
    key(&mut a, KeyCode::Up);
    for (i, z) in [2.0, 4.0, 6.0].iter().enumerate() {
        joint(&mut a, z / 0.3, *z, i as u64 + 1);
    }
    pose(&mut a, 226, 22.6, 6.8, Evidence::Odometry);
    a
}

fn render(a: &App, w: u16, h: u16) -> Buffer {
    let mut t = Terminal::new(TestBackend::new(w, h)).expect("test backend");
    t.draw(|f| draw(a, f)).expect("draw");
    t.backend().buffer().clone()
}

fn text(b: &Buffer) -> String {
    let w = b.area.width as usize;
    b.content
        .chunks(w)
        .map(|row| {
            let mut line = String::new();
            let mut skip = 0;
            for c in row {
                if skip > 0 {
                    skip -= 1;
                    continue;
                }
                line.push_str(c.symbol());
                skip = unicode_width(c.symbol()).saturating_sub(1);
            }
            line.trim_end().to_string()
        })
        .collect::<Vec<_>>()
        .join("\n")
}

fn unicode_width(s: &str) -> usize {
    use ratatui::text::Span;
    Span::raw(s).width()
}

/// The cells of the first occurrence of `needle` on screen.
fn find(b: &Buffer, needle: &str) -> Option<(u16, u16)> {
    let t = text(b);
    for (y, line) in t.lines().enumerate() {
        if let Some(i) = line.find(needle) {
            let x = line[..i].chars().count() as u16;
            return Some((x, y as u16));
        }
    }
    None
}

fn cell_at<'a>(b: &'a Buffer, needle: &str) -> &'a ratatui::buffer::Cell {
    let (x, y) =
        find(b, needle).unwrap_or_else(|| panic!("{needle:?} not on screen:\n{}", text(b)));
    &b[(x, y)]
}

#[test]
fn survey_screen_before_a_fix_says_no_fix_yet() {
    let a = app(Mode::Demo);
    let b = render(&a, 80, 24);
    insta::assert_snapshot!("survey_no_fix_80x24", text(&b));
    assert!(text(&b).contains("NO FIX YET"));
    assert!(text(&b).contains("robot: no position yet"));
}

#[test]
fn survey_screen_shows_chainage_robot_and_joints_on_the_strip() {
    let a = surveying();
    let b = render(&a, 80, 24);
    insta::assert_snapshot!("survey_driving_80x24", text(&b));
    let robot = cell_at(&b, "◆");
    assert_eq!(robot.fg, Color::Cyan, "the robot stands out on the strip");
}

#[test]
fn at_a_joint_the_strip_says_so_for_three_seconds() {
    let mut a = surveying();
    joint(&mut a, 26.7, 8.0, 4);
    pose(&mut a, 267, 26.7, 8.0, Evidence::Joint);
    let b = render(&a, 80, 24);
    insta::assert_snapshot!("survey_at_joint_80x24", text(&b));
    assert!(text(&b).contains("AT JOINT 4 (8.00 m)"));
    pose(&mut a, 300, 30.0, 9.0, Evidence::Odometry);
    assert!(!text(&render(&a, 80, 24)).contains("AT JOINT"));
    // A joint counted ahead of where the estimate puts the robot is not "at" it.
    joint(&mut a, 31.0, 10.0, 5);
    pose(&mut a, 310, 31.0, 9.14, Evidence::Odometry);
    let t = text(&render(&a, 80, 24));
    assert!(
        t.contains("JOINT 5 COUNTED at 10.00 m") && !t.contains("AT JOINT"),
        "{t}"
    );
}

#[test]
fn a_manhole_correction_is_announced_and_logged_in_events() {
    let mut a = surveying();
    for (i, z) in [8.0, 10.0, 12.0, 14.0, 16.0, 18.0].iter().enumerate() {
        joint(&mut a, z / 0.3, *z, i as u64 + 4);
    }
    a.handle(AppEvent::Record(Record::Manhole {
        frame: 690,
        t_s: 69.0,
        id: "MH2".into(),
        chainage_m: 20.0,
        correction_m: Some(-0.42),
        how: Some("recognised".into()),
    }));
    pose(&mut a, 690, 69.0, 20.0, Evidence::Manhole);
    let b = render(&a, 80, 24);
    insta::assert_snapshot!("survey_manhole_correction_80x24", text(&b));
    let t = text(&b);
    assert!(t.contains("MANHOLE MH2 recognised: corrected -0.42 m"));
    assert!(text(&render(&a, 120, 40)).contains("manhole MH2 at 20.00 m, corrected -0.42 m"));
    // Past MH2 the strip shows the next segment, MH2 to MH3.
    assert!(t.contains("MH2 20.0 m") && t.contains("40.0 m MH3"));
}

fn with_defects() -> App {
    let mut a = surveying();
    defect(&mut a, 20.0, "roots", "BBA", 7.3, 2.0);
    defect(&mut a, 40.0, "crack", "BAB", 13.1, 11.0);
    defect(&mut a, 90.0, "settled_deposit", "BBC", 27.5, 6.0);
    a
}

/// The demo robot standing still as its devices report it: wheels stopped, press retracted,
/// the arm at its park pose.
fn standing_still(p: &Profile) -> RobotState {
    use pipescout::hw::devices::{ActuatorState, HubState, RollState};
    use pipescout::hw::robot::DeviceReading;
    fn reading<S>(state: S) -> DeviceReading<S> {
        DeviceReading {
            state: Some(state),
            name: String::new(),
            link: Default::default(),
            last_error: None,
        }
    }
    let park: Vec<Option<f64>> = p
        .hardware
        .arm_pitch
        .iter()
        .map(|j| Some(j.park_deg))
        .collect();
    RobotState {
        hubs: p
            .hardware
            .hubs
            .iter()
            .map(|_| reading(HubState::default()))
            .collect(),
        press: reading(ActuatorState::default()),
        roll: reading(RollState::default()),
        joint_angles_deg: park,
        ..RobotState::default()
    }
}

#[test]
fn defects_screen_marks_what_the_fitted_tool_cleans_and_ticks_only_reported_steps() {
    let mut a = with_defects();
    let profile = Arc::new(Profile::demo());
    a.profile = Some(profile.clone());
    key(&mut a, KeyCode::Char('3'));
    assert_eq!(a.screen, Screen::Defects);
    // The cutter fitted (`t` cycles the profile's table: camera, cutter, …).
    key(&mut a, KeyCode::Char('t'));
    assert_eq!(a.tool, Tool::Cutter);
    a.handle(AppEvent::Robot(RobotView {
        tool: Tool::Cutter,
        ..RobotView::at_rest()
    }));
    a.handle(AppEvent::RobotState(Arc::new(standing_still(&profile))));
    // Target the roots (selected first) and go to the work area: a slow drive forward.
    key(&mut a, KeyCode::Enter);
    let fx = key(&mut a, KeyCode::Char('n'));
    let drive = fx.iter().find_map(|e| match e {
        Effect::Robot(OperatorIntent::Cleaning { commands, .. }) => commands.first().cloned(),
        _ => None,
    });
    assert!(
        matches!(drive, Some(OperatorCommand::Drive { left_rpm, .. }) if left_rpm > 0.0),
        "{fx:?}"
    );
    // The wheels have not reported the robot there: the step is not ticked, and asking for
    // the next is refused with the reason.
    key(&mut a, KeyCode::Char('n'));
    assert!(a
        .cleaning_refusal
        .as_deref()
        .is_some_and(|r| r.contains("waiting for the devices")));
    key(&mut a, KeyCode::Char('.'));
    let b = render(&a, 80, 24);
    insta::assert_snapshot!("defects_screen_80x24", text(&b));
    let t = text(&b);
    assert!(t.contains("*BBA") && !t.contains("*BAB"), "{t}");
    assert!(t.contains("▶ go to work area"), "{t}");
    assert_eq!(cell_at(&b, "targeted").fg, Color::LightRed);
    assert_eq!(cell_at(&b, "found").fg, Color::Yellow);
    assert_eq!(cell_at(&b, "refused:").fg, Color::Red);
}

#[test]
fn estop_is_shown_in_red_and_blocks_motion_keys() {
    let mut a = surveying();
    let fx = key(&mut a, KeyCode::Char(' '));
    assert!(fx.contains(&Effect::Robot(OperatorIntent::EStop)));
    let after = key(&mut a, KeyCode::Up);
    assert!(
        !after.iter().any(|e| matches!(e, Effect::Robot(_))),
        "no motion intent while the e-stop is latched"
    );
    let b = render(&a, 80, 24);
    insta::assert_snapshot!("estop_engaged_80x24", text(&b));
    // Styles too: the buffer's debug form lists every style run.
    insta::assert_debug_snapshot!("estop_engaged_80x24_styles", b);
    let c = cell_at(&b, "E-STOP ENGAGED");
    assert_eq!((c.fg, c.bg), (Color::White, Color::Red));
    assert!(c.modifier.contains(Modifier::BOLD));
}

#[test]
fn estop_works_from_help_and_from_a_question_on_every_screen() {
    for screen in ["1", "2", "3", "4", "5"] {
        let mut a = surveying();
        key(&mut a, KeyCode::Char(screen.chars().next().unwrap_or('1')));
        key(&mut a, KeyCode::Char('?'));
        key(&mut a, KeyCode::Char('c'));
        assert!(a.confirm.is_some() && a.show_help);
        let fx = key(&mut a, KeyCode::Char(' '));
        assert!(
            fx.contains(&Effect::Robot(OperatorIntent::EStop)),
            "screen {screen}"
        );
        assert!(a.estop && a.confirm.is_none());
        assert!(text(&render(&a, 80, 24)).contains("E-STOP ENGAGED"));
    }
}

#[test]
fn estop_without_colour_is_reverse_video_and_words() {
    let mut a = surveying();
    a.no_color = true;
    key(&mut a, KeyCode::Char(' '));
    let b = render(&a, 80, 24);
    let c = cell_at(&b, "E-STOP ENGAGED");
    assert_eq!((c.fg, c.bg), (Color::Reset, Color::Reset));
    assert!(c.modifier.contains(Modifier::REVERSED | Modifier::BOLD));
    assert!(
        b.content
            .iter()
            .all(|c| matches!(c.fg, Color::Reset) && matches!(c.bg, Color::Reset)),
        "NO_COLOR: no cell has a colour"
    );
}

fn faulty_robot() -> RobotView {
    let mut r = RobotView {
        speed_m_s: 0.0,
        roll_temperature_c: 78.0,
        roll_current_a: 4.4,
        cutter: CutterState::Armed,
        tool: Tool::Cutter,
        gimbal_tilt_deg: -10.0,
        ..RobotView::at_rest()
    };
    r.actuators[0].stroke_mm = 60.0;
    r.actuators[1].stroke_mm = 58.5;
    r.arm_joints_deg[1].1 = 35.0;
    for d in &mut r.devices {
        match d.name.as_str() {
            "roll" => d.faults = vec!["over temperature".into()],
            "hub-left" => d.link = LinkHealth::Lost,
            "gimbal" => d.link = LinkHealth::Degraded,
            _ => {}
        }
    }
    r
}

#[test]
fn drives_screen_shows_a_device_fault_and_a_lost_link_in_red() {
    let mut a = surveying();
    a.handle(AppEvent::Robot(faulty_robot()));
    a.handle(AppEvent::Record(Record::Fault {
        t_s: 23.0,
        device: "roll".into(),
        fault: "over temperature (78 °C)".into(),
    }));
    key(&mut a, KeyCode::Char('4'));
    let b = render(&a, 80, 24);
    insta::assert_snapshot!("drives_fault_80x24", text(&b));
    insta::assert_debug_snapshot!("drives_fault_80x24_styles", b);
    assert_eq!(cell_at(&b, "over temperature").fg, Color::Red);
    assert_eq!(cell_at(&b, "LOST").fg, Color::Red);
    assert_eq!(cell_at(&b, "degraded").fg, Color::Yellow);
    assert_eq!(cell_at(&b, "ARMED").fg, Color::Yellow);
    // The survey screen's robot panel names the faulty devices too.
    key(&mut a, KeyCode::Char('1'));
    let t = text(&render(&a, 80, 24));
    assert!(t.contains("FAULT: hub-left, roll"), "{t}");
}

#[test]
fn a_tiny_terminal_still_shows_estop_chainage_and_what_to_do() {
    let mut a = surveying();
    a.handle(AppEvent::Robot(faulty_robot()));
    let b = render(&a, 40, 10);
    insta::assert_snapshot!("tiny_40x10", text(&b));
    let t = text(&b);
    assert!(t.contains("e-stop: clear") && t.contains("6.80 m") && t.contains("need 80×24"));
}

#[test]
fn help_lists_every_key_of_the_mode() {
    let mut a = surveying();
    key(&mut a, KeyCode::Char('?'));
    let b = render(&a, 80, 24);
    insta::assert_snapshot!("help_demo_80x24", text(&b));
    let t = text(&b);
    for must in [
        "space",
        "E-STOP",
        "quit (stops motion first)",
        "ARM tool motor",
        "PgUp",
        "cleaning",
    ] {
        assert!(t.contains(must), "help lacks {must:?}");
    }
    let mut r = app(Mode::Replay);
    key(&mut r, KeyCode::Char('?'));
    let t = text(&render(&r, 80, 24));
    assert!(t.contains("pause / play") && !t.contains("ARM tool motor"));
}

#[test]
fn arming_the_cutter_asks_first() {
    let mut a = surveying();
    assert!(key(&mut a, KeyCode::Char('c')).is_empty());
    let b = render(&a, 80, 24);
    insta::assert_snapshot!("confirm_arm_cutter_80x24", text(&b));
    assert!(key(&mut a, KeyCode::Char('n')).is_empty());
    key(&mut a, KeyCode::Char('c'));
    let fx = key(&mut a, KeyCode::Char('y'));
    assert!(fx.contains(&Effect::Robot(OperatorIntent::ArmCutter)));
}

/// A 64×48 grey test picture with a ring and a box drawn by the overlay.
fn test_picture() -> CameraFrame {
    let (w, h) = (64usize, 48usize);
    let mut bgr = Vec::with_capacity(w * h * 3);
    for y in 0..h {
        for x in 0..w {
            let d = (((x as f64 - 32.0).powi(2) + (y as f64 - 24.0).powi(2)).sqrt() * 6.0) as u8;
            bgr.extend_from_slice(&[d / 2, d, d]);
        }
    }
    CameraFrame::from_bgr(
        &bgr,
        w,
        h,
        64,
        Some(Circle {
            cx: 32.0,
            cy: 24.0,
            r: 16.0,
        }),
        vec![DefectBox {
            x: 40.0,
            y: 6.0,
            w: 10.0,
            h: 8.0,
            code: "BBA".into(),
        }],
        226,
    )
}

#[test]
fn camera_screen_draws_the_joint_circle_and_defect_box_on_the_picture() {
    let mut a = surveying();
    a.handle(AppEvent::Camera(test_picture()));
    key(&mut a, KeyCode::Char('2'));
    let b = render(&a, 80, 24);
    let green = b
        .content
        .iter()
        .filter(|c| c.fg == Color::Rgb(0, 255, 0) || c.bg == Color::Rgb(0, 255, 0))
        .count();
    let orange = b
        .content
        .iter()
        .filter(|c| c.fg == Color::Rgb(255, 64, 0) || c.bg == Color::Rgb(255, 64, 0))
        .count();
    assert!(green > 40, "joint circle drawn ({green} cells)");
    assert!(orange > 10, "defect box drawn ({orange} cells)");
    assert!(text(&b).contains("BBA"), "box labelled with its code");
    assert!(text(&b).contains("frame 226 · joint ring r 16 px"));
    // Without colour: an ASCII picture with `o` for the ring and `#` for the box.
    a.no_color = true;
    let b = render(&a, 80, 24);
    insta::assert_snapshot!("camera_no_color_80x24", text(&b));
    let t = text(&b);
    assert!(t.matches('o').count() > 30 && t.matches('#').count() > 10);
}

#[test]
fn events_screen_lists_newest_first() {
    let mut a = with_defects();
    a.handle(AppEvent::Record(Record::Refused {
        t_s: 95.0,
        device: "cutter".into(),
        command: "run".into(),
        reason: "not armed".into(),
    }));
    key(&mut a, KeyCode::Char('5'));
    let b = render(&a, 80, 24);
    insta::assert_snapshot!("events_80x24", text(&b));
    let t = text(&b);
    let refused = t.find("refused run on cutter").expect("refusal shown");
    let first_joint = t.find("joint 1 at 2.00 m").expect("joint shown");
    assert!(refused < first_joint, "newest first");
}

#[test]
fn replay_status_bar_shows_pace_and_position_and_robot_keys_do_nothing() {
    let mut a = app(Mode::Replay);
    a.handle(AppEvent::Replay(ReplayStatus {
        paused: true,
        speed: 4.0,
        position_s: 61.5,
        length_s: 140.0,
    }));
    pose(&mut a, 615, 61.5, 18.4, Evidence::Joint);
    let b = render(&a, 80, 24);
    insta::assert_snapshot!("replay_paused_80x24", text(&b));
    assert!(text(&b).contains("paused ×4 61.5/140.0 s"));
    assert_eq!(
        key(&mut a, KeyCode::Char('p')),
        vec![Effect::Replay(pipescout::tui::ReplayControl::TogglePause)]
    );
    assert!(
        key(&mut a, KeyCode::Char('s')).is_empty(),
        "no stop intent in replay"
    );
}

#[test]
fn large_terminal_uses_the_room() {
    let mut a = with_defects();
    a.handle(AppEvent::Camera(test_picture()));
    a.no_color = true;
    let b = render(&a, 200, 60);
    insta::assert_snapshot!("survey_200x60_no_color", text(&b));
}

#[test]
fn quitting_stops_motion_first() {
    let mut a = surveying();
    assert!(a.robot_moving(), "the fixture's robot drives");
    // While the robot moves, q asks first; n keeps surveying, y stops it and quits.
    assert!(key(&mut a, KeyCode::Char('q')).is_empty());
    assert_eq!(
        a.confirm,
        Some(pipescout::tui::app::Confirm::QuitWhileMoving)
    );
    assert!(!a.should_quit);
    let b = render(&a, 80, 24);
    assert!(
        text(&b).contains("Quit while the robot moves?"),
        "{}",
        text(&b)
    );
    assert!(key(&mut a, KeyCode::Char('n')).is_empty());
    assert!(!a.should_quit && a.confirm.is_none());
    key(&mut a, KeyCode::Char('q'));
    let fx = key(&mut a, KeyCode::Char('y'));
    assert_eq!(fx.first(), Some(&Effect::Robot(OperatorIntent::StopMotion)));
    assert!(a.should_quit);
    let mut a = surveying();
    let fx = a.handle(AppEvent::Hangup("SIGHUP".into()));
    assert_eq!(fx.first(), Some(&Effect::Robot(OperatorIntent::StopMotion)));
    assert!(a.should_quit);
}

#[test]
fn drive_keys_step_the_speed_and_each_press_is_one_event() {
    let mut a = app(Mode::Demo);
    for _ in 0..3 {
        key(&mut a, KeyCode::Up);
    }
    assert_eq!(a.speed_setpoint_m_s, 0.15);
    assert_eq!(a.events.len(), 3);
    key(&mut a, KeyCode::Char(' '));
    assert_eq!(a.events.len(), 4);
    assert_eq!(a.events[0].text, "E-STOP pressed");
}

#[test]
fn robot_faults_lost_links_and_a_gate_estop_appear_in_events_once() {
    let mut a = surveying();
    let before = a.events.len();
    a.handle(AppEvent::Robot(faulty_robot()));
    let mut r = faulty_robot();
    r.estop_engaged = true;
    a.handle(AppEvent::Robot(r.clone()));
    a.handle(AppEvent::Robot(r));
    let new: Vec<&str> = a
        .events
        .iter()
        .take(a.events.len() - before)
        .map(|e| e.text.as_str())
        .collect();
    assert_eq!(
        new,
        vec![
            "E-STOP latched by the robot",
            "FAULT roll: over temperature",
            "LINK LOST: hub-left (rs485 #1)",
        ]
    );
    assert!(a.estop, "the console shows the robot's e-stop");
}

/// The survey screen's defect panel lists every defect up to four (newest first), at the
/// smallest and a middling terminal.
#[test]
fn survey_defect_panel_shows_every_defect() {
    let codes = ["BBA", "BAB", "BBC", "BAG"];
    for (w, h) in [(80u16, 24u16), (120, 40)] {
        let mut a = surveying();
        for (n, code) in codes.iter().enumerate() {
            defect(
                &mut a,
                10.0 * (n + 1) as f64,
                "roots",
                code,
                2.0 + n as f64,
                3.0,
            );
            let t = text(&render(&a, w, h));
            for c in &codes[..=n] {
                assert!(
                    t.contains(&format!("{c} ")),
                    "{w}x{h}: {} defects, {c} not shown:\n{t}",
                    n + 1
                );
            }
        }
    }
}

/// Every screen at the smallest supported terminal and a common larger one.
#[test]
fn every_screen_at_80x24_and_120x40() {
    for (w, h) in [(80u16, 24u16), (120, 40)] {
        for (key_char, name) in [
            ('1', "survey"),
            ('2', "camera"),
            ('3', "defects"),
            ('4', "drives"),
            ('5', "events"),
        ] {
            let mut a = with_defects();
            a.handle(AppEvent::Camera(test_picture()));
            a.no_color = true;
            key(&mut a, KeyCode::Char(key_char));
            let t = text(&render(&a, w, h));
            insta::assert_snapshot!(format!("screen_{name}_{w}x{h}"), t);
        }
    }
}

/// Observation entry: `o` opens the form, the code is checked against the table (refused
/// with the nearest code), a valid entry becomes one `defect` line from the operator.
#[test]
fn an_observation_entered_by_hand_is_checked_and_logged() {
    let mut a = surveying();
    key(&mut a, KeyCode::Char('o'));
    assert!(a.entry.is_some());
    for c in "BBX".chars() {
        key(&mut a, KeyCode::Char(c));
    }
    assert!(key(&mut a, KeyCode::Enter).is_empty(), "refused");
    let t = text(&render(&a, 80, 24));
    assert!(t.contains("BBX is not in the code table"), "{t}");
    key(&mut a, KeyCode::Backspace);
    key(&mut a, KeyCode::Char('A'));
    key(&mut a, KeyCode::Tab);
    key(&mut a, KeyCode::Char('3'));
    key(&mut a, KeyCode::Tab);
    // `_` types a space: the space bar stays the e-stop, in the form too.
    for c in "fine_roots_at_joint".chars() {
        key(&mut a, KeyCode::Char(c));
    }
    key(&mut a, KeyCode::Tab);
    key(&mut a, KeyCode::Char('S'));
    let b = render(&a, 80, 24);
    insta::assert_snapshot!("observation_entry_80x24", text(&b));
    let fx = key(&mut a, KeyCode::Enter);
    assert!(a.entry.is_none());
    let Some(Effect::LogRecord(Record::Defect {
        code,
        clock,
        source,
        remark,
        continuous,
        chainage_m,
        ..
    })) = fx.first()
    else {
        panic!("no defect record: {fx:?}");
    };
    assert_eq!(code, "BBA");
    assert_eq!(*clock, Some(3.0));
    assert_eq!(source.as_deref(), Some("operator"));
    assert_eq!(remark.as_deref(), Some("fine roots at joint"));
    assert_eq!(continuous.as_deref(), Some("start"));
    assert!((chainage_m - 6.8).abs() < 1e-9);
    assert_eq!(a.defects.len(), 1, "shown in the defect list");
}

#[test]
fn a_defect_logged_when_its_track_ends_is_listed_at_the_time_of_its_best_view() {
    let mut a = app(Mode::Demo);
    joint(&mut a, 10.0, 2.0, 1);
    joint(&mut a, 20.0, 4.0, 2);
    // Seen best at 15 s, logged after the joint of 20 s (the track ended later).
    defect(&mut a, 15.0, "roots", "BBA", 3.1, 2.0);
    let times: Vec<f64> = a.events.iter().map(|e| e.t_s).collect();
    let mut newest_first = times.clone();
    newest_first.sort_by(|x, y| y.total_cmp(x));
    assert_eq!(times, newest_first, "events newest first: {times:?}");
    assert!(
        a.events
            .iter()
            .any(|e| e.t_s == 15.0 && e.text.contains("roots")),
        "{:?}",
        a.events.iter().map(|e| &e.text).collect::<Vec<_>>()
    );
}
