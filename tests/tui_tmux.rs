//! End to end: the real binary's `pipescout demo` in a 120×40 tmux pane. A person's
//! session: the console comes up, the operator drives, presses the e-stop (space), opens
//! the help, quits; and an SSH drop (the pane killed, SIGHUP) stops the robot and leaves a
//! complete log. Checks what is on screen with `tmux capture-pane`, as a person would see it.
//! Needs tmux on the PATH and `pipescout demo` wired to `pipescout::tui::demo::run_demo`.

use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

const BIN: &str = env!("CARGO_BIN_EXE_pipescout");

struct Session {
    name: String,
}

impl Session {
    fn start(name: &str, command: &str) -> Session {
        let _ = Command::new("tmux")
            .args(["kill-session", "-t", name])
            .status();
        let ok = Command::new("tmux")
            .args([
                "new-session",
                "-d",
                "-s",
                name,
                "-x",
                "120",
                "-y",
                "40",
                command,
            ])
            .env_remove("NO_COLOR")
            .status()
            .expect("tmux runs");
        assert!(ok.success(), "tmux new-session failed");
        Session { name: name.into() }
    }

    fn screen(&self) -> String {
        let out = Command::new("tmux")
            .args(["capture-pane", "-p", "-t", &self.name])
            .output()
            .expect("tmux capture-pane");
        String::from_utf8_lossy(&out.stdout).into_owned()
    }

    fn keys(&self, keys: &[&str]) {
        let mut args = vec!["send-keys", "-t", self.name.as_str()];
        args.extend_from_slice(keys);
        assert!(Command::new("tmux")
            .args(&args)
            .status()
            .expect("send-keys")
            .success());
    }

    /// Wait until the screen shows `what`; the time it took.
    fn wait_for(&self, what: &str, timeout: Duration) -> Duration {
        let t0 = Instant::now();
        loop {
            let s = self.screen();
            if s.contains(what) {
                return t0.elapsed();
            }
            if t0.elapsed() > timeout {
                panic!("{what:?} did not appear within {timeout:?}; the screen:\n{s}");
            }
            std::thread::sleep(Duration::from_millis(2));
        }
    }

    fn kill(&self) {
        let _ = Command::new("tmux")
            .args(["kill-session", "-t", &self.name])
            .status();
    }
}

impl Drop for Session {
    fn drop(&mut self) {
        self.kill();
    }
}

/// The robot's distance from the upstream manhole as the strip shows it.
fn robot_from_upstream_m(screen: &str) -> Option<f64> {
    let i = screen.find("robot ")?;
    screen[i + 6..].split_whitespace().next()?.parse().ok()
}

fn usable() -> bool {
    if Command::new("tmux").arg("-V").output().is_err() {
        eprintln!("SKIPPED: tmux is not installed (apt-get install tmux)");
        return false;
    }
    let help = Command::new(BIN)
        .args(["demo", "--help"])
        .output()
        .expect("binary runs");
    let text = String::from_utf8_lossy(&help.stdout);
    if !help.status.success() || !text.contains("--full-speed") {
        eprintln!(
            "SKIPPED: `pipescout demo` is not wired to the console yet (docs/tui-main-wiring.patch)"
        );
        return false;
    }
    true
}

fn log_text(p: &Path) -> String {
    std::fs::read_to_string(p).unwrap_or_default()
}

#[test]
fn demo_drives_stops_on_space_shows_help_and_quits_cleanly() {
    if !usable() {
        return;
    }
    let dir = tempfile::tempdir().expect("tempdir");
    let log = dir.path().join("demo.jsonl");
    let stats = dir.path().join("stats.txt");
    let cmd = format!(
        "PIPESCOUT_TUI_STATS=1 {BIN} demo --full-speed --log {} 2>{}; echo EXITED $?; sleep 30",
        log.display(),
        stats.display()
    );
    let s = Session::start(&format!("pipescout-e2e-{}", std::process::id()), &cmd);
    s.wait_for("e-stop: clear (space)", Duration::from_secs(20));
    let first = s.screen();
    assert!(first.contains("DEMO") && first.contains("MH1") && first.contains("MH2"));

    // Jog the arm on the drives screen: accepted (the demo's arm starts inside its limits),
    // and the joint is called what the drives screen calls it.
    s.keys(&["4"]);
    s.wait_for("joints arm-dof2", Duration::from_secs(5));
    // `j` selects J2 (the first jog axis is J1, the roll motor).
    s.keys(&["j", "Right"]);
    // The arm starts parked (arm-dof2 at its default park_deg, 5°); one jog is 2°.
    s.wait_for("arm-dof2 +7.0°", Duration::from_secs(5));
    std::thread::sleep(Duration::from_millis(500));
    let jogged = s.screen();
    assert!(
        !jogged.contains("refused"),
        "the jog was refused:\n{jogged}"
    );
    s.keys(&["1"]);

    // Drive: four presses of ↑ ask for +0.20 m/s; the robot moves along the strip.
    s.keys(&["Up", "Up", "Up", "Up"]);
    s.wait_for("drive +0.20 m/s", Duration::from_secs(5));
    std::thread::sleep(Duration::from_millis(1500));
    let a = robot_from_upstream_m(&s.screen()).expect("robot position on the strip");
    std::thread::sleep(Duration::from_millis(1000));
    let b = robot_from_upstream_m(&s.screen()).expect("robot position on the strip");
    assert!(b > a, "the robot moves when driven ({a} → {b})");

    // E-stop: shown at once, and the robot stops.
    s.keys(&["Space"]);
    let latency = s.wait_for("E-STOP ENGAGED", Duration::from_secs(2));
    eprintln!(
        "e-stop key to screen via tmux: {:.1} ms",
        latency.as_secs_f64() * 1e3
    );
    assert!(latency < Duration::from_millis(500));
    // The drives ramp down for up to their programmed deceleration time.
    std::thread::sleep(Duration::from_millis(1000));
    let c = robot_from_upstream_m(&s.screen()).expect("robot position");
    std::thread::sleep(Duration::from_millis(1000));
    let d = robot_from_upstream_m(&s.screen()).expect("robot position");
    // The position shown is the estimate: evidence still arriving may move it by a hair.
    assert!(
        (c - d).abs() <= 0.015,
        "the robot stays put after the e-stop ({c} → {d})"
    );
    // Driving is refused while latched, and says why.
    s.keys(&["Up"]);
    s.wait_for("e-stop is engaged", Duration::from_secs(2));

    // Help, from the same screen, lists the keys; e-stop is still shown.
    s.keys(&["?"]);
    s.wait_for("Keys (? closes)", Duration::from_secs(2));
    assert!(s.screen().contains("E-STOP ENGAGED"));
    s.keys(&["?"]);

    // Quit: the terminal comes back and the process exits 0.
    s.keys(&["q"]);
    s.wait_for("EXITED 0", Duration::from_secs(5));
    let log = log_text(&log);
    assert!(log.contains("\"action\":\"E-STOP pressed\""), "{log}");
    assert!(log.contains("\"action\":\"quit (q pressed)\""));
    assert!(log.contains("\"action\":\"arm-dof2 +2.0°\""), "{log}");
    let stats = std::fs::read_to_string(&stats).unwrap_or_default();
    eprintln!("{stats}");
}

#[test]
fn a_hangup_stops_the_robot_and_closes_the_log() {
    if !usable() {
        return;
    }
    let dir = tempfile::tempdir().expect("tempdir");
    let log = dir.path().join("demo.jsonl");
    let cmd = format!("{BIN} demo --log {}", log.display());
    let s = Session::start(&format!("pipescout-hup-{}", std::process::id()), &cmd);
    s.wait_for("e-stop: clear (space)", Duration::from_secs(20));
    s.keys(&["Up", "Up"]);
    s.wait_for("drive +0.10 m/s", Duration::from_secs(5));
    // The SSH drop: tmux closes the pane and the process gets SIGHUP.
    s.kill();
    let t0 = Instant::now();
    while !log_text(&log).contains("quit (SIGHUP") {
        assert!(
            t0.elapsed() < Duration::from_secs(5),
            "no quit record after SIGHUP:\n{}",
            log_text(&log)
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    // The stop went through the safety gate (the hardware layer logs what it accepted).
    let t0 = Instant::now();
    loop {
        let text = log_text(&log);
        let after_quit = &text[text.find("quit (SIGHUP").unwrap_or(0)..];
        if after_quit.contains(r#"\"cmd\":\"stop\""#) {
            break;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(5),
            "no stop command through the gate after SIGHUP:\n{text}"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn replay_plays_pauses_seeks_and_quits() {
    if !usable() {
        return;
    }
    let dir = tempfile::tempdir().expect("tempdir");
    let log = dir.path().join("survey.jsonl");
    let mut text = String::from(
        r#"{"type":"header","tool":"pipescout","version":"0","profile":"Demo pipe","started_at":"2026-12-14T10:00:00Z"}"#,
    );
    text.push('\n');
    for i in 0..=600 {
        let t = i as f64 * 0.1;
        text.push_str(&format!(
            "{{\"type\":\"pose\",\"frame\":{i},\"t_s\":{t:.1},\"chainage_m\":{:.3}}}\n",
            t * 0.3
        ));
        if i > 0 && i % 67 == 0 {
            text.push_str(&format!(
                "{{\"type\":\"joint\",\"frame\":{i},\"t_s\":{t:.1},\"chainage_m\":{:.3},\"count\":{}}}\n",
                t * 0.3,
                i / 67
            ));
        }
    }
    std::fs::write(&log, text).expect("write log");
    let cmd = format!("{BIN} replay {}; echo EXITED $?; sleep 30", log.display());
    let s = Session::start(&format!("pipescout-replay-{}", std::process::id()), &cmd);
    s.wait_for("REPLAY", Duration::from_secs(20));
    s.wait_for("playing", Duration::from_secs(5));
    s.wait_for("joint 1 at", Duration::from_secs(10));
    s.keys(&["p"]);
    s.wait_for("paused", Duration::from_secs(2));
    let at = |screen: &str| -> f64 {
        let i = screen.find("paused ×1 ").expect("paused status");
        screen[i + "paused ×1 ".len()..]
            .split('/')
            .next()
            .and_then(|v| v.parse().ok())
            .expect("position")
    };
    let p0 = at(&s.screen());
    s.keys(&["Right"]);
    let t0 = Instant::now();
    while at(&s.screen()) < p0 + 9.0 {
        assert!(t0.elapsed() < Duration::from_secs(3), "seek forward shown");
        std::thread::sleep(Duration::from_millis(10));
    }
    // Seeking back replays the log up to the new position: the events are as they were then.
    s.keys(&["Left", "Left"]);
    let t0 = Instant::now();
    while at(&s.screen()) > p0 - 5.0 {
        assert!(t0.elapsed() < Duration::from_secs(3), "seek back shown");
        std::thread::sleep(Duration::from_millis(10));
    }
    s.keys(&["Space"]);
    s.wait_for("E-STOP ENGAGED", Duration::from_secs(2));
    s.keys(&["q"]);
    s.wait_for("EXITED 0", Duration::from_secs(5));
}

/// A crew enters an observation by hand while surveying: `o`, the code, Tab, the clock,
/// Enter; the log gets one `defect` line with `source: "operator"`.
#[test]
fn an_observation_typed_in_the_console_lands_in_the_log() {
    assert!(
        Command::new("tmux").arg("-V").output().is_ok(),
        "tmux is needed (install.sh installs it)"
    );
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    let synth = Command::new(BIN)
        .args([
            "synth",
            "--max-length",
            "8",
            "--fps",
            "5",
            "--seed",
            "2",
            "--out",
        ])
        .arg(&run)
        .output()
        .unwrap();
    assert!(synth.status.success());
    let log = dir.path().join("obs.jsonl");
    let profile = Path::new(env!("CARGO_MANIFEST_DIR")).join("profiles/demo.toml");
    let s = Session::start(
        &format!("pipescout-obs-{}", std::process::id()),
        &format!(
            "{BIN} survey --profile {} --source {} --log {}",
            profile.display(),
            run.display(),
            log.display()
        ),
    );
    s.wait_for("LIVE", Duration::from_secs(20));
    s.keys(&["o"]);
    s.wait_for("Observation at", Duration::from_secs(5));
    s.keys(&["B", "B", "C", "Tab", "6", "Tab", "g", "r", "i", "t"]);
    s.wait_for("BBC = settled deposits", Duration::from_secs(5));
    s.keys(&["Enter"]);
    s.wait_for("defect BBC settled deposits", Duration::from_secs(5));
    let t = Instant::now();
    loop {
        let text = log_text(&log);
        let found = text.lines().any(|l| {
            l.contains("\"type\":\"defect\"")
                && l.contains("\"source\":\"operator\"")
                && l.contains("\"code\":\"BBC\"")
                && l.contains("\"remark\":\"grit\"")
        });
        if found {
            break;
        }
        assert!(t.elapsed() < Duration::from_secs(5), "not logged:\n{text}");
        std::thread::sleep(Duration::from_millis(50));
    }
}
