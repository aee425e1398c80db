//! The one writer of a survey log. Everybody who logs (the survey session, the robot's
//! control loop, the e-stop path, the console's operator records) holds a cheap
//! [`LogHandle`] and hands it records; one thread owns the file. Each record reaches the
//! kernel as one `write` as soon as the thread takes it (so a SIGKILL loses at most what is
//! still queued, microseconds' worth), and fsyncs are batched: after an event once the
//! queue is empty, and at least every half second — never on the caller's thread, so the
//! control loop and the stop path never wait for a disk.
//!
//! A failed write is not a warning: the handle remembers it ([`LogHandle::failure`]) and
//! refuses further records, and the session stops the survey with the message (on screen and
//! in the exit code). A survey that goes on unlogged is worse than one that stops.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use super::{Record, SurveyLogWriter};

/// Poses are fsynced at least this often (events at once, off the caller's thread).
const SYNC_EVERY: Duration = Duration::from_millis(500);

enum Msg {
    Record(Box<Record>),
    /// Write and fsync everything queued before, then answer.
    Sync(mpsc::Sender<Result<(), String>>),
}

/// A handle on the survey log's writer thread; clone it freely.
#[derive(Clone)]
pub struct LogHandle {
    tx: mpsc::Sender<Msg>,
    failure: Arc<Mutex<Option<String>>>,
    path: Option<Arc<PathBuf>>,
    lines: Arc<AtomicU64>,
    /// Nanoseconds the writer thread has spent serialising, writing and fsyncing.
    busy_ns: Arc<AtomicU64>,
}

impl LogHandle {
    /// Start the writer thread on `writer`.
    pub fn spawn(writer: SurveyLogWriter) -> std::io::Result<LogHandle> {
        let (tx, rx) = mpsc::channel::<Msg>();
        let failure = Arc::new(Mutex::new(None));
        let lines = Arc::new(AtomicU64::new(0));
        let path = writer.path().map(|p| Arc::new(p.to_path_buf()));
        let busy_ns = Arc::new(AtomicU64::new(0));
        let (f, l, b) = (failure.clone(), lines.clone(), busy_ns.clone());
        std::thread::Builder::new()
            .name("survey-log".into())
            .spawn(move || write_loop(writer, rx, f, l, b))?;
        Ok(LogHandle {
            tx,
            failure,
            path,
            lines,
            busy_ns,
        })
    }

    /// Queue a record. `Err` once a write has failed (the message says why and where).
    pub fn write(&self, r: &Record) -> Result<(), String> {
        if let Some(f) = self.failure() {
            return Err(f);
        }
        self.tx
            .send(Msg::Record(Box::new(r.clone())))
            .map_err(|_| "survey log: the writer has stopped".to_string())
    }

    /// Wait until everything queued so far is written and fsynced.
    pub fn sync(&self) -> Result<(), String> {
        let (tx, rx) = mpsc::channel();
        self.tx
            .send(Msg::Sync(tx))
            .map_err(|_| "survey log: the writer has stopped".to_string())?;
        rx.recv()
            .map_err(|_| "survey log: the writer has stopped".to_string())?
    }

    /// Why writing failed, if it did.
    pub fn failure(&self) -> Option<String> {
        self.failure
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .clone()
    }

    pub fn path(&self) -> Option<&Path> {
        self.path.as_deref().map(|p| p.as_path())
    }

    /// Time the writer thread has spent writing so far (serialising, `write`, fsync), on
    /// its own thread beside the survey's.
    pub fn writer_busy(&self) -> Duration {
        Duration::from_nanos(self.busy_ns.load(Ordering::Relaxed))
    }

    /// Lines written to the file so far.
    pub fn lines_written(&self) -> u64 {
        self.lines.load(Ordering::Relaxed)
    }
}

/// Records that come before the log's header (the robot starts logging before the survey
/// writes its header) wait this long for it, so the header is the first line as the data
/// contract says; a log that never gets one (the robot alone) is written after this.
const HEADER_WAIT: Duration = Duration::from_secs(2);

/// The file side of the log: writes in order, the header first.
struct FileSide {
    w: SurveyLogWriter,
    failure: Arc<Mutex<Option<String>>>,
    lines: Arc<AtomicU64>,
    name: String,
    /// Records waiting for the header, and until when they wait.
    held: Option<(Vec<Record>, std::time::Instant)>,
    unsynced: bool,
}

impl FileSide {
    fn failed(&self) -> Option<String> {
        self.failure
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .clone()
    }

    fn fail(&self, e: std::io::Error) {
        let mut f = self.failure.lock().unwrap_or_else(|p| p.into_inner());
        f.get_or_insert_with(|| format!("{}: write failed: {e}", self.name));
    }

    /// Write one record now; whether it was an event (to be made durable at once).
    fn put(&mut self, r: &Record) -> bool {
        if self.failed().is_some() {
            return false;
        }
        match self.w.write_unsynced(r) {
            Ok(()) => {
                self.lines.fetch_add(1, Ordering::Relaxed);
                self.unsynced = true;
                r.is_event()
            }
            Err(e) => {
                self.fail(e);
                false
            }
        }
    }

    /// Take a record: hold it while the header is awaited, else write it.
    fn take(&mut self, r: Record) -> bool {
        let is_header = matches!(r, Record::Header { .. });
        match self.held.as_mut() {
            Some((held, _)) if !is_header => {
                held.push(r);
                false
            }
            Some(_) => {
                let event = self.put(&r);
                event | self.release()
            }
            None => self.put(&r),
        }
    }

    /// Stop holding: write what waited, in order.
    fn release(&mut self) -> bool {
        let Some((held, _)) = self.held.take() else {
            return false;
        };
        held.iter().fold(false, |e, r| self.put(r) | e)
    }

    fn sync(&mut self) {
        if let Err(e) = self.w.sync() {
            self.fail(e);
        }
        self.unsynced = false;
    }
}

fn write_loop(
    w: SurveyLogWriter,
    rx: mpsc::Receiver<Msg>,
    failure: Arc<Mutex<Option<String>>>,
    lines: Arc<AtomicU64>,
    busy_ns: Arc<AtomicU64>,
) {
    let name = w
        .path()
        .map_or("survey log".to_string(), |p| p.display().to_string());
    let mut f = FileSide {
        w,
        failure,
        lines,
        name,
        held: Some((Vec::new(), std::time::Instant::now() + HEADER_WAIT)),
        unsynced: false,
    };
    loop {
        // Take what is queued in one go: one fsync covers the whole batch.
        let mut batch = match rx.recv_timeout(SYNC_EVERY) {
            Ok(m) => vec![m],
            Err(mpsc::RecvTimeoutError::Timeout) => Vec::new(),
            Err(mpsc::RecvTimeoutError::Disconnected) => break,
        };
        while batch.len() < 4096 {
            match rx.try_recv() {
                Ok(m) => batch.push(m),
                Err(_) => break,
            }
        }
        let busy = std::time::Instant::now();
        let mut event = false;
        let mut replies = Vec::new();
        for m in batch {
            match m {
                Msg::Record(r) => event |= f.take(*r),
                Msg::Sync(reply) => {
                    // Asked to make everything durable: nothing may stay held.
                    event |= f.release();
                    replies.push(reply);
                }
            }
        }
        if f.held
            .as_ref()
            .is_some_and(|(_, until)| std::time::Instant::now() >= *until)
        {
            event |= f.release();
        }
        let due = f.w.since_sync() >= SYNC_EVERY;
        if f.unsynced && (event || due || !replies.is_empty()) {
            f.sync();
        }
        busy_ns.fetch_add(busy.elapsed().as_nanos() as u64, Ordering::Relaxed);
        for reply in replies {
            let _ = reply.send(f.failed().map_or(Ok(()), Err));
        }
    }
    f.release();
    f.sync();
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::surveylog::{LogSink, MemorySink};

    struct FailingSink;
    impl LogSink for FailingSink {
        fn append_line(&mut self, _line: &str) -> std::io::Result<()> {
            Err(std::io::Error::other("No space left on device"))
        }
        fn sync(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }

    fn pose(frame: u64) -> Record {
        Record::Operator {
            t_s: frame as f64,
            action: format!("note {frame}"),
        }
    }

    #[test]
    fn records_from_many_handles_arrive_whole_and_in_send_order() {
        let mem = MemorySink::default();
        let log = LogHandle::spawn(SurveyLogWriter::with_sink(Box::new(mem.clone()))).unwrap();
        let other = log.clone();
        for i in 0..100 {
            if i % 2 == 0 { &log } else { &other }
                .write(&pose(i))
                .unwrap();
        }
        log.sync().unwrap();
        let lines = mem.0.lock().unwrap().clone();
        assert_eq!(lines.len(), 100);
        for (i, l) in lines.iter().enumerate() {
            assert!(l.contains(&format!("note {i}\"")), "{l}");
        }
        assert_eq!(log.lines_written(), 100);
    }

    #[test]
    fn records_before_the_header_wait_for_it() {
        let mem = MemorySink::default();
        let log = LogHandle::spawn(SurveyLogWriter::with_sink(Box::new(mem.clone()))).unwrap();
        log.write(&pose(1)).unwrap();
        log.write(&Record::Header {
            tool: "pipescout".into(),
            version: "0".into(),
            profile: "p".into(),
            started_at: "now".into(),
            source: None,
            detector: None,
            model: None,
            robot: None,
            frame_size: None,
        })
        .unwrap();
        log.write(&pose(2)).unwrap();
        log.sync().unwrap();
        let lines = mem.0.lock().unwrap().clone();
        assert!(lines[0].contains("\"header\""), "{lines:?}");
        assert!(
            lines[1].contains("note 1") && lines[2].contains("note 2"),
            "{lines:?}"
        );
    }

    #[test]
    fn a_failed_write_is_remembered_and_refuses_further_records() {
        let log = LogHandle::spawn(SurveyLogWriter::with_sink(Box::new(FailingSink))).unwrap();
        log.write(&pose(1)).unwrap();
        let e = log.sync().unwrap_err();
        assert!(e.contains("No space left on device"), "{e}");
        assert!(log.failure().is_some());
        assert!(log.write(&pose(2)).is_err());
    }
}
