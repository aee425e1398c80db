//! The UI loop and the terminal it owns. [`run_tui`] puts the terminal in raw mode on the
//! alternate screen, starts the key reader, the clock and the signal watcher (each a
//! thread that only sends into the one event channel), and then does nothing but take
//! events, update the [`App`], hand intents to the safety gate and redraw. Slow work
//! (vision, bus I/O, reading a replay) is the callers' threads, which send into the same
//! channel. The terminal is restored on return, on panic, and on SIGTERM / SIGHUP (which
//! also stop motion through the gate first).

use super::app::{App, AppEvent, Effect, EventKind, Mode, ReplayControl};
use super::draw::draw;
use super::intent::{IntentSink, OperatorIntent};
use crossterm::event::{self, Event, KeyEventKind};
use crossterm::terminal::{
    disable_raw_mode, enable_raw_mode, EnterAlternateScreen, LeaveAlternateScreen,
};
use crossterm::{cursor, execute};
use ratatui::backend::CrosstermBackend;
use ratatui::Terminal;
use std::io::IsTerminal;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, Sender};
use std::sync::Arc;
use std::time::{Duration, Instant};
use thiserror::Error;

#[derive(Debug, Error)]
pub enum TuiError {
    #[error("no terminal on standard output: run with --headless (the survey log and progress lines work without one)")]
    NoTerminal,
    #[error("terminal: {0}")]
    Io(#[from] std::io::Error),
}

/// The one channel everything sends into.
pub fn channel() -> (Sender<AppEvent>, Receiver<AppEvent>) {
    mpsc::channel()
}

/// True when the console can run (standard output and input are terminals).
pub fn have_terminal() -> bool {
    std::io::stdout().is_terminal() && std::io::stdin().is_terminal()
}

/// `NO_COLOR` set to anything but empty turns colour off (no-color.org).
pub fn no_color_from_env() -> bool {
    std::env::var_os("NO_COLOR").is_some_and(|v| !v.is_empty())
}

/// Writes an `operator` record (survey time, words) to the survey log.
pub type OperatorLog<'a> = Box<dyn FnMut(f64, &str) + 'a>;

/// What the loop hands its effects to.
pub struct Wiring<'a> {
    /// The safety gate (or the demo's simulated robot, or [`super::intent::NoRobot`]).
    pub sink: &'a mut dyn IntentSink,
    /// The replay feed's controls, in replay mode.
    pub replay: Option<Sender<ReplayControl>>,
    /// Writes an `operator` record to the survey log (t_s, words).
    pub log_operator: OperatorLog<'a>,
    /// Writes a record the console made (an operator's observation) to the survey log.
    pub log_record: RecordLog<'a>,
}

pub type RecordLog<'a> = Box<dyn FnMut(&crate::surveylog::Record) + 'a>;

/// Key-to-screen latencies the loop measured (time from the key reader reading a key to
/// the redraw that shows its effect being flushed to the terminal).
#[derive(Debug, Default, Clone)]
pub struct LoopStats {
    pub key_to_screen_ms: Vec<f64>,
    pub draws: u64,
    pub draw_ms_total: f64,
}

/// The terminal's stderr while the console diverts it (-1 when not diverted).
static SAVED_STDERR: std::sync::atomic::AtomicI32 = std::sync::atomic::AtomicI32::new(-1);

/// While the console owns the terminal, anything written to stderr (tracing warnings from
/// the hardware layer, the pipeline) would scribble over the screen: send it to a file
/// instead. Returns the file, named to the operator after the console closes.
fn divert_stderr() -> Option<std::path::PathBuf> {
    use std::os::fd::AsRawFd;
    if !std::io::stderr().is_terminal() {
        return None;
    }
    let path = std::env::temp_dir().join(format!("pipescout-console-{}.log", std::process::id()));
    let file = std::fs::File::create(&path).ok()?;
    // SAFETY: dup/dup2/close on the process's own fd 2 and a file we just opened; no Rust
    // object owns fd 2, and `file` stays open until dup2 has copied it.
    unsafe {
        let saved = libc::dup(2);
        if saved < 0 {
            return None;
        }
        if libc::dup2(file.as_raw_fd(), 2) < 0 {
            libc::close(saved);
            return None;
        }
        SAVED_STDERR.store(saved, Ordering::SeqCst);
    }
    Some(path)
}

/// Put the terminal's stderr back (idempotent; the panic hook calls it too).
fn restore_stderr() {
    let saved = SAVED_STDERR.swap(-1, Ordering::SeqCst);
    if saved >= 0 {
        // SAFETY: `saved` is the dup of the original fd 2 made by `divert_stderr`.
        unsafe {
            libc::dup2(saved, 2);
            libc::close(saved);
        }
    }
}

fn restore_terminal() {
    restore_stderr();
    // Best effort: the terminal may already be gone (SSH drop); nothing useful to do on error.
    let _ = disable_raw_mode();
    let _ = execute!(std::io::stdout(), LeaveAlternateScreen, cursor::Show);
}

/// Raw mode + alternate screen for as long as it lives, and a panic hook that restores
/// the terminal before the panic message prints.
struct TerminalGuard;

impl TerminalGuard {
    fn enter() -> Result<TerminalGuard, TuiError> {
        let previous = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            restore_terminal();
            previous(info);
        }));
        enable_raw_mode()?;
        execute!(std::io::stdout(), EnterAlternateScreen, cursor::Hide)?;
        Ok(TerminalGuard)
    }
}

impl Drop for TerminalGuard {
    fn drop(&mut self) {
        restore_terminal();
        // Leave later panics to the default hook's printing (the terminal is normal again).
        let _ = std::panic::take_hook();
    }
}

/// Spawn the key reader, clock and signal watcher; they stop when `stop` is set or the
/// channel closes.
fn spawn_inputs(tx: &Sender<AppEvent>, stop: &Arc<AtomicBool>) -> std::io::Result<()> {
    let (ktx, kstop) = (tx.clone(), stop.clone());
    std::thread::Builder::new()
        .name("tui-keys".into())
        .spawn(move || {
            while !kstop.load(Ordering::Relaxed) {
                match event::poll(Duration::from_millis(50)) {
                    Ok(false) => continue,
                    Ok(true) => {}
                    Err(e) => {
                        let _ = ktx.send(AppEvent::Hangup(format!("terminal lost: {e}")));
                        return;
                    }
                }
                let sent = match event::read() {
                    Ok(Event::Key(k)) if k.kind != KeyEventKind::Release => {
                        ktx.send(AppEvent::KeyAt(k, Instant::now()))
                    }
                    Ok(Event::Resize(w, h)) => ktx.send(AppEvent::Resize(w, h)),
                    Ok(_) => Ok(()),
                    Err(e) => {
                        let _ = ktx.send(AppEvent::Hangup(format!("terminal lost: {e}")));
                        return;
                    }
                };
                if sent.is_err() {
                    return;
                }
            }
        })?;
    let (ttx, tstop) = (tx.clone(), stop.clone());
    std::thread::Builder::new()
        .name("tui-clock".into())
        .spawn(move || {
            let start = Instant::now();
            while !tstop.load(Ordering::Relaxed) {
                let wall = chrono::Local::now().format("%H:%M:%S").to_string();
                let tick = AppEvent::Tick {
                    mono_s: start.elapsed().as_secs_f64(),
                    wall,
                };
                if ttx.send(tick).is_err() {
                    return;
                }
                std::thread::sleep(Duration::from_millis(250));
            }
        })?;
    use signal_hook::consts::{SIGHUP, SIGINT, SIGTERM};
    let mut signals = signal_hook::iterator::Signals::new([SIGTERM, SIGHUP, SIGINT])?;
    let handle = signals.handle();
    let (stx, sstop) = (tx.clone(), stop.clone());
    std::thread::Builder::new()
        .name("tui-signals".into())
        .spawn(move || {
            for sig in signals.forever() {
                let name = match sig {
                    SIGTERM => "SIGTERM",
                    SIGHUP => "SIGHUP (terminal hung up)",
                    _ => "SIGINT",
                };
                let _ = stx.send(AppEvent::Hangup(name.into()));
            }
        })?;
    // Close the signal iterator when the loop stops.
    std::thread::Builder::new()
        .name("tui-signals-close".into())
        .spawn(move || {
            while !sstop.load(Ordering::Relaxed) {
                std::thread::sleep(Duration::from_millis(100));
            }
            handle.close();
        })?;
    Ok(())
}

/// Carry out effects: intents to the gate (a refusal becomes an event), replay controls
/// to the feed, operator words to the log.
pub fn apply_effects(app: &mut App, effects: Vec<Effect>, wiring: &mut Wiring<'_>) {
    for e in effects {
        match e {
            Effect::Robot(intent) => {
                if app.mode == Mode::Replay {
                    continue;
                }
                let words = app.describe(&intent);
                if let Err(reason) = wiring.sink.send(intent) {
                    app.note(EventKind::Refused, format!("refused {words}: {reason}"));
                }
            }
            Effect::Replay(c) => {
                if let Some(tx) = &wiring.replay {
                    let _ = tx.send(c);
                }
            }
            Effect::LogOperator(words) => (wiring.log_operator)(app.t_s, &words),
            Effect::LogRecord(r) => (wiring.log_record)(&r),
        }
    }
}

/// Run the console until the operator quits, a signal arrives or the terminal goes.
/// `tx` is a sender of the same channel as `rx` (kept for the input threads). Returns the
/// final state (for a summary line) and the loop's measurements.
pub fn run_tui(
    mut app: App,
    tx: Sender<AppEvent>,
    rx: Receiver<AppEvent>,
    mut wiring: Wiring<'_>,
) -> Result<(App, LoopStats), TuiError> {
    if !have_terminal() {
        return Err(TuiError::NoTerminal);
    }
    app.date = chrono::Local::now().format("%Y-%m-%d").to_string();
    let guard = TerminalGuard::enter()?;
    let diverted = divert_stderr();
    let stop = Arc::new(AtomicBool::new(false));
    spawn_inputs(&tx, &stop)?;
    drop(tx);
    let mut terminal = Terminal::new(CrosstermBackend::new(std::io::stdout()))?;
    let mut stats = LoopStats::default();
    let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        event_loop(&mut app, &rx, &mut terminal, &mut wiring, &mut stats)
    }));
    // Whatever ended the loop, motion stops before the console goes away.
    if app.mode != Mode::Replay {
        let _ = wiring.sink.send(OperatorIntent::StopMotion);
    }
    stop.store(true, Ordering::Relaxed);
    drop(terminal);
    drop(guard);
    if let Some(p) = diverted {
        if std::fs::metadata(&p).is_ok_and(|m| m.len() > 0) {
            eprintln!("messages logged while the console ran: {}", p.display());
        } else {
            let _ = std::fs::remove_file(&p);
        }
    }
    match result {
        Ok(r) => r.map(|()| (app, stats)),
        Err(panic) => std::panic::resume_unwind(panic),
    }
}

/// Redraw at most this often when only the survey moved (keys redraw at once).
const FRAME_INTERVAL: Duration = Duration::from_millis(33);
/// A new camera picture is taken at most this often; the newest one waits meanwhile. Each
/// picture rewrites most of its cells, so this bounds what goes down an SSH link.
pub const PICTURE_INTERVAL: Duration = Duration::from_millis(100);
/// How often the UI loop tells the gate the operator is there (the hardware's default
/// operator timeout is 500 ms).
pub const HEARTBEAT_INTERVAL: Duration = Duration::from_millis(100);

fn event_loop(
    app: &mut App,
    rx: &Receiver<AppEvent>,
    terminal: &mut Terminal<CrosstermBackend<std::io::Stdout>>,
    wiring: &mut Wiring<'_>,
    stats: &mut LoopStats,
) -> Result<(), TuiError> {
    terminal.clear()?;
    let mut last_draw = Instant::now() - FRAME_INTERVAL;
    let mut dirty = true;
    let mut pending_keys: Vec<Instant> = Vec::new();
    let mut hung_up = false;
    let mut pending_picture: Option<AppEvent> = None;
    let mut last_heartbeat = Instant::now();
    let mut last_picture = Instant::now() - PICTURE_INTERVAL;
    loop {
        let first = match rx.recv_timeout(FRAME_INTERVAL) {
            Ok(ev) => Some(ev),
            Err(RecvTimeoutError::Timeout) => None,
            Err(RecvTimeoutError::Disconnected) => return Ok(()),
        };
        // Take everything already queued, so a burst of frames costs one redraw.
        let mut batch: Vec<AppEvent> = first.into_iter().collect();
        while batch.len() < 4096 {
            match rx.try_recv() {
                Ok(ev) => batch.push(ev),
                Err(_) => break,
            }
        }
        if pending_picture.is_some() && last_picture.elapsed() >= PICTURE_INTERVAL {
            batch.extend(pending_picture.take());
        }
        for ev in batch {
            if let AppEvent::Camera(_) = ev {
                if last_picture.elapsed() < PICTURE_INTERVAL {
                    pending_picture = Some(ev);
                    continue;
                }
                last_picture = Instant::now();
            }
            let ev = match ev {
                AppEvent::KeyAt(k, at) => {
                    pending_keys.push(at);
                    AppEvent::Key(k)
                }
                AppEvent::Hangup(why) => {
                    hung_up = true;
                    AppEvent::Hangup(why)
                }
                other => other,
            };
            if let AppEvent::Resize(..) = ev {
                terminal.autoresize()?;
            }
            let effects = app.handle(ev);
            apply_effects(app, effects, wiring);
            dirty = true;
        }
        if app.should_quit {
            return Ok(());
        }
        // The loop wakes at least every FRAME_INTERVAL, so the watchdog is fed ~10 times a
        // second for as long as the console runs.
        if last_heartbeat.elapsed() >= HEARTBEAT_INTERVAL {
            wiring.sink.heartbeat();
            last_heartbeat = Instant::now();
        }
        let due = !pending_keys.is_empty() || last_draw.elapsed() >= FRAME_INTERVAL;
        if dirty && due {
            let t0 = Instant::now();
            match terminal.draw(|f| draw(app, f)) {
                Ok(_) => {}
                // After a hang-up the terminal is gone; keep stopping cleanly.
                Err(_) if hung_up => return Ok(()),
                Err(e) => return Err(e.into()),
            }
            let done = Instant::now();
            stats.draws += 1;
            stats.draw_ms_total += (done - t0).as_secs_f64() * 1e3;
            for at in pending_keys.drain(..) {
                stats.key_to_screen_ms.push((done - at).as_secs_f64() * 1e3);
            }
            last_draw = done;
            dirty = false;
        }
    }
}

impl LoopStats {
    /// (median, 95th percentile, max) key-to-screen latency in ms, if any key was pressed.
    pub fn latency_summary(&self) -> Option<(f64, f64, f64)> {
        if self.key_to_screen_ms.is_empty() {
            return None;
        }
        let mut v = self.key_to_screen_ms.clone();
        v.sort_by(f64::total_cmp);
        let at = |q: f64| v[((v.len() - 1) as f64 * q).round() as usize];
        Some((at(0.5), at(0.95), v[v.len() - 1]))
    }
}

/// With `PIPESCOUT_TUI_STATS` set, print the loop's measurements on stderr after the
/// console has closed (the terminal is normal again by then).
pub fn report_latency(stats: &LoopStats) {
    if std::env::var_os("PIPESCOUT_TUI_STATS").is_none() {
        return;
    }
    let mean_draw = stats.draw_ms_total / stats.draws.max(1) as f64;
    eprintln!(
        "tui: {} draws, mean draw+flush {mean_draw:.2} ms",
        stats.draws
    );
    if let Some((p50, p95, max)) = stats.latency_summary() {
        eprintln!(
            "tui: {} keys, key-to-screen median {p50:.1} ms, p95 {p95:.1} ms, max {max:.1} ms",
            stats.key_to_screen_ms.len()
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::profile::Profile;
    use crate::tui::app::PipeInfo;
    use crate::tui::keys::KeyConfig;

    struct Refuser(Vec<OperatorIntent>);
    impl IntentSink for Refuser {
        fn send(&mut self, i: OperatorIntent) -> Result<(), String> {
            self.0.push(i);
            Err("press is clamped".into())
        }
    }

    #[test]
    fn a_refused_intent_shows_in_events_with_the_gates_reason() {
        let mut app = App::new(
            Mode::Demo,
            PipeInfo::from_profile(&Profile::demo()),
            KeyConfig::default(),
            false,
        )
        .unwrap();
        let mut sink = Refuser(Vec::new());
        let mut logged = Vec::new();
        let mut w = Wiring {
            sink: &mut sink,
            replay: None,
            log_operator: Box::new(|_, s| logged.push(s.to_string())),
            log_record: Box::new(|_| {}),
        };
        let fx = app.handle(AppEvent::Key(crossterm::event::KeyEvent::new(
            crossterm::event::KeyCode::Up,
            crossterm::event::KeyModifiers::NONE,
        )));
        apply_effects(&mut app, fx, &mut w);
        drop(w);
        assert_eq!(sink.0, vec![OperatorIntent::Drive { speed_m_s: 0.05 }]);
        assert_eq!(logged, vec!["drive +0.05 m/s".to_string()]);
        assert_eq!(
            app.events[0].text,
            "refused drive +0.05 m/s: press is clamped"
        );
        assert_eq!(app.events[0].kind, EventKind::Refused);
    }

    #[test]
    fn latency_summary_gives_median_p95_and_max() {
        let s = LoopStats {
            key_to_screen_ms: (1..=100).map(f64::from).collect(),
            ..LoopStats::default()
        };
        assert_eq!(s.latency_summary(), Some((51.0, 95.0, 100.0)));
        assert_eq!(LoopStats::default().latency_summary(), None);
    }
}
