//! `pipescout replay RUN` for the console: plays a survey log back at its own pace with
//! pause, single step, speed and seek, and, when the recorded run's frames are at hand,
//! shows each pose's picture. The feed is a thread that sends records (and pictures) into
//! the console's channel; seeking back sends a reset and re-sends the records up to the
//! new position at once, so the console's state is always what it was at that moment.

use super::app::{App, AppEvent, Mode, PipeInfo, ReplayControl, ReplayStatus};
use super::intent::NoRobot;
use super::keys::KeyConfig;
use super::runner::{self, LoopStats, Wiring};
use super::view::{CameraFrame, Circle};
use crate::profile::Profile;
use crate::surveylog::{read_log, Record, RingSeen};
use std::path::{Path, PathBuf};
use std::sync::mpsc::{Receiver, RecvTimeoutError, Sender};
use std::time::{Duration, Instant};

/// The time a record happened at, when it has one.
pub fn record_time(r: &Record) -> Option<f64> {
    match r {
        Record::Pose { t_s, .. }
        | Record::Joint { t_s, .. }
        | Record::Origin { t_s, .. }
        | Record::JointRejected { t_s, .. }
        | Record::Manhole { t_s, .. }
        | Record::Relocated { t_s, .. }
        | Record::Defect { t_s, .. }
        | Record::Command { t_s, .. }
        | Record::Refused { t_s, .. }
        | Record::Fault { t_s, .. }
        | Record::Actuators { t_s, .. }
        | Record::Operator { t_s, .. }
        | Record::Cleaning { t_s, .. } => Some(*t_s),
        _ => None,
    }
}

/// The pace and position of a replay, independent of threads and clocks: `advance` is
/// given the wall time that passed and says how many more records are due.
#[derive(Debug, Clone)]
pub struct ReplayClock {
    /// Time of each record (records without a time take the previous one's).
    pub times_s: Vec<f64>,
    /// Records already sent.
    pub next: usize,
    pub position_s: f64,
    pub paused: bool,
    pub speed: f64,
}

impl ReplayClock {
    pub fn new(records: &[Record]) -> ReplayClock {
        let mut last = 0.0f64;
        let times_s = records
            .iter()
            .map(|r| {
                last = record_time(r).unwrap_or(last).max(last);
                last
            })
            .collect();
        ReplayClock {
            times_s,
            next: 0,
            position_s: 0.0,
            paused: false,
            speed: 1.0,
        }
    }

    pub fn length_s(&self) -> f64 {
        self.times_s.last().copied().unwrap_or(0.0)
    }

    /// Move the position on by `wall_s` of real time; the range of records now due.
    pub fn advance(&mut self, wall_s: f64) -> std::ops::Range<usize> {
        if !self.paused {
            self.position_s = (self.position_s + wall_s * self.speed).min(self.length_s());
        }
        self.due()
    }

    fn due(&mut self) -> std::ops::Range<usize> {
        let start = self.next;
        while self.next < self.times_s.len() && self.times_s[self.next] <= self.position_s {
            self.next += 1;
        }
        start..self.next
    }

    /// Records up to and including the next pose (a single step while paused).
    pub fn step(&mut self, records: &[Record]) -> std::ops::Range<usize> {
        let start = self.next;
        while self.next < records.len() {
            let is_pose = matches!(records[self.next], Record::Pose { .. });
            self.position_s = self.times_s[self.next];
            self.next += 1;
            if is_pose {
                break;
            }
        }
        start..self.next
    }

    /// Seek by `by_s`; `Err(range)` when the console must be reset and sent `range` again.
    pub fn seek(&mut self, by_s: f64) -> Result<std::ops::Range<usize>, std::ops::Range<usize>> {
        let target = (self.position_s + by_s).clamp(0.0, self.length_s());
        if target >= self.position_s {
            self.position_s = target;
            Ok(self.due())
        } else {
            self.position_s = target;
            self.next = 0;
            Err(self.due())
        }
    }

    pub fn status(&self) -> ReplayStatus {
        ReplayStatus {
            paused: self.paused,
            speed: self.speed,
            position_s: self.position_s,
            length_s: self.length_s(),
        }
    }

    pub fn finished(&self) -> bool {
        self.next >= self.times_s.len()
    }
}

/// The sorted images of `RUN/frames/` (CONTRACT §1: name order is time order).
fn list_frames(run: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(run.join("frames"))
        .map(|rd| {
            rd.filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| {
                    p.extension().and_then(|e| e.to_str()).is_some_and(|e| {
                        matches!(e.to_ascii_lowercase().as_str(), "png" | "jpg" | "jpeg")
                    })
                })
                .collect()
        })
        .unwrap_or_default();
    v.sort();
    v
}

/// Frame `index` of the run with the joint ring its pose line carries.
fn picture(frames: &[PathBuf], index: u64, ring: Option<RingSeen>) -> Option<CameraFrame> {
    use opencv::prelude::*;
    let path = frames.get(index as usize)?;
    let bytes = std::fs::read(path).ok()?;
    let mat = crate::source::decode_image(&bytes).ok()?;
    let (w, h) = (mat.cols() as usize, mat.rows() as usize);
    let data = mat.data_bytes().ok()?;
    Some(CameraFrame::from_bgr(
        data,
        w,
        h,
        160,
        ring.map(|c| Circle {
            cx: c.cx,
            cy: c.cy,
            r: c.r,
        }),
        Vec::new(),
        index,
    ))
}

/// The replay feed thread: paces `records`, obeys `controls`, ends when the channel closes.
pub fn spawn_feed(
    records: Vec<Record>,
    run_dir: Option<PathBuf>,
    tx: Sender<AppEvent>,
    controls: Receiver<ReplayControl>,
) -> std::io::Result<std::thread::JoinHandle<()>> {
    std::thread::Builder::new()
        .name("replay-feed".into())
        .spawn(move || {
            let frames = run_dir.as_deref().map(list_frames).unwrap_or_default();
            let mut clock = ReplayClock::new(&records);
            let mut last = Instant::now();
            let mut ended = false;
            let mut last_status = Instant::now();
            let send = |range: std::ops::Range<usize>, clock: &ReplayClock| -> bool {
                let mut last_pose = None;
                for r in &records[range] {
                    if let Record::Pose { frame, ring, .. } = r {
                        last_pose = Some((*frame, *ring));
                    }
                    if tx.send(AppEvent::Record(r.clone())).is_err() {
                        return false;
                    }
                }
                if let Some(pic) = last_pose.and_then(|(f, ring)| picture(&frames, f, ring)) {
                    if tx.send(AppEvent::Camera(pic)).is_err() {
                        return false;
                    }
                }
                tx.send(AppEvent::Replay(clock.status())).is_ok()
            };
            loop {
                let (range, control) = match controls.recv_timeout(Duration::from_millis(20)) {
                    Ok(c) => (
                        match c {
                            ReplayControl::TogglePause => {
                                clock.paused = !clock.paused;
                                clock.advance(0.0)
                            }
                            ReplayControl::Step => {
                                clock.paused = true;
                                clock.step(&records)
                            }
                            ReplayControl::Speed(x) => {
                                clock.speed = (clock.speed * x).clamp(0.125, 64.0);
                                clock.advance(0.0)
                            }
                            ReplayControl::SeekBy(s) => match clock.seek(s) {
                                Ok(r) => r,
                                Err(r) => {
                                    ended = false;
                                    if tx.send(AppEvent::Reset).is_err() {
                                        return;
                                    }
                                    r
                                }
                            },
                        },
                        true,
                    ),
                    Err(RecvTimeoutError::Timeout) => {
                        (clock.advance(last.elapsed().as_secs_f64()), false)
                    }
                    Err(RecvTimeoutError::Disconnected) => return,
                };
                last = Instant::now();
                // The status goes with new records, after a control, and 4 times a second
                // while playing; a paused or finished replay sends nothing.
                let playing = !clock.paused && !clock.finished();
                let status_due = playing && last_status.elapsed() >= Duration::from_millis(250);
                if !range.is_empty() || control || status_due {
                    last_status = Instant::now();
                    if !send(range, &clock) {
                        return;
                    }
                }
                if clock.finished() && !ended {
                    ended = true;
                    if tx.send(AppEvent::SourceEnded).is_err() {
                        return;
                    }
                }
            }
        })
}

/// Replay a survey log in the console. `run_dir` (the recorded run the log came from) adds
/// the pictures. Returns the loop's measurements.
pub fn run_replay(
    log: &Path,
    run_dir: Option<&Path>,
    profile: &Profile,
    keys: KeyConfig,
) -> anyhow::Result<LoopStats> {
    let contents = read_log(log)?;
    let mut app = App::new(
        Mode::Replay,
        PipeInfo::from_profile(profile),
        keys,
        runner::no_color_from_env(),
    )?;
    app.log_file = Some(log.display().to_string());
    let (tx, rx) = runner::channel();
    let (ctx, crx) = std::sync::mpsc::channel();
    let feed = spawn_feed(
        contents.records,
        run_dir.map(Path::to_path_buf),
        tx.clone(),
        crx,
    )?;
    let mut sink = NoRobot;
    let result = runner::run_tui(
        app,
        tx,
        rx,
        Wiring {
            sink: &mut sink,
            replay: Some(ctx),
            log_operator: Box::new(|_, _| {}),
            log_record: Box::new(|_| {}),
        },
    );
    let _ = feed.join();
    Ok(result?.1)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pose(t: f64) -> Record {
        Record::pose((t * 10.0) as u64, t, t * 0.3)
    }

    #[test]
    fn replay_sends_records_as_their_time_comes_and_scales_with_speed() {
        let recs: Vec<Record> = (0..10).map(|i| pose(i as f64)).collect();
        let mut c = ReplayClock::new(&recs);
        assert_eq!(c.advance(0.5), 0..1);
        c.speed = 4.0;
        assert_eq!(c.advance(1.0), 1..5);
        c.paused = true;
        assert_eq!(c.advance(5.0), 5..5);
        assert_eq!(c.step(&recs), 5..6);
    }

    #[test]
    fn seeking_back_asks_for_a_reset_and_resends_up_to_the_new_position() {
        let recs: Vec<Record> = (0..30).map(|i| pose(i as f64)).collect();
        let mut c = ReplayClock::new(&recs);
        c.advance(20.0);
        assert_eq!(c.seek(-10.0), Err(0..11));
        assert_eq!(c.seek(5.0), Ok(11..16));
        assert_eq!(c.seek(100.0), Ok(16..30));
        assert!(c.finished());
    }
}
