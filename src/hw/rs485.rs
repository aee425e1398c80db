//! One RS485 bus: a Modbus RTU master (tokio-modbus) on a byte stream, and the scheduler that
//! owns it. Half duplex means one transaction at a time; the scheduler keeps an inter-frame
//! gap, times every try out, retries boundedly, rebuilds the link after any failure (so a
//! half-read or late frame never poisons the next transaction) and serves urgent requests
//! (stops) before normal ones. It knows register numbers only as numbers given by drivers.

use std::collections::VecDeque;
use std::fmt;
use std::pin::Pin;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::task::{Context, Poll};
use std::time::{Duration, Instant};

use tokio::io::{AsyncRead, AsyncReadExt, AsyncWrite, AsyncWriteExt, ReadBuf};
use tokio::sync::{mpsc, oneshot};
use tokio_modbus::client::Client;
use tokio_modbus::prelude::SlaveContext;
use tokio_modbus::{Request, Response, Slave};

/// Anything the bus can talk over: a serial port, a pty end, an in-memory duplex.
pub trait ByteStream: AsyncRead + AsyncWrite + Send + Unpin + 'static {}
impl<T: AsyncRead + AsyncWrite + Send + Unpin + 'static> ByteStream for T {}

/// Where the bus's bytes go. A path is reopened after the link breaks; a stream is used once.
pub enum PortSpec {
    Path { path: String, baud: u32 },
    Stream(Box<dyn ByteStream>),
}

impl PortSpec {
    pub fn describe(&self) -> String {
        match self {
            PortSpec::Path { path, .. } => path.clone(),
            PortSpec::Stream(_) => "<stream>".into(),
        }
    }
}

/// Open a serial port (or a pty slave path) as a byte stream, 8N1.
pub fn open_serial(path: &str, baud: u32) -> std::io::Result<Box<dyn ByteStream>> {
    use tokio_serial::SerialPortBuilderExt;
    let s = tokio_serial::new(path, baud)
        .data_bits(tokio_serial::DataBits::Eight)
        .parity(tokio_serial::Parity::None)
        .stop_bits(tokio_serial::StopBits::One)
        .open_native_async()
        .map_err(|e| std::io::Error::other(format!("{path}: {e}")))?;
    Ok(Box::new(s))
}

#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ModbusOp {
    Read { addr: u16, count: u16 },
    WriteOne { addr: u16, value: u16 },
    WriteMany { addr: u16, values: Vec<u16> },
}

impl fmt::Display for ModbusOp {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ModbusOp::Read { addr, count: 1 } => write!(f, "read 0x{addr:04X}"),
            ModbusOp::Read { addr, count } => {
                write!(f, "read 0x{addr:04X}..0x{:04X}", addr + count - 1)
            }
            ModbusOp::WriteOne { addr, value } => write!(f, "write 0x{addr:04X}={value}"),
            ModbusOp::WriteMany { addr, values } => {
                write!(f, "write 0x{addr:04X}={values:?}")
            }
        }
    }
}

/// A normal request decided longer ago than this is dropped unsent (the control loop calls a
/// gap this long a freeze, too: `operator_timeout_ms` by default).
pub const STALE_AFTER_S: f64 = 0.5;

/// The boot-clock time after which a request's bytes must not go out, by a retry either.
///
/// A set-point (`motion`) is not sent later than [`STALE_AFTER_S`] after it was decided: a
/// freeze while it waits for its answer times the try out on waking, and the retry sent the
/// old wheel speed after SIGCONT (CI, 2026-12-24). Polls and stops are retried as long as their
/// tries last (a late read is harmless, and a dead device must still be found by its polls'
/// failures, whatever the profile's timeouts add up to). Both buses' schedulers use this.
pub fn send_by_s(motion: bool, queued_at_s: f64) -> f64 {
    if motion {
        queued_at_s + STALE_AFTER_S
    } else {
        f64::INFINITY
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Priority {
    /// Stops and e-stops: served before anything queued, and preempt retries of normal work.
    Urgent,
    /// A stop's first round: urgent, and tried once, so a device that does not answer holds
    /// up the other devices' stops by one timeout, not by all its retries.
    UrgentOnce,
    Normal,
    /// A normal request that moves something (a non-zero wheel speed, an actuator move, the
    /// cutter on, a roll move): dropped unsent while the robot's e-stop is latched, even if
    /// it was queued before the latch.
    Motion,
}

impl Priority {
    pub fn is_urgent(self) -> bool {
        matches!(self, Priority::Urgent | Priority::UrgentOnce)
    }
}

/// A failed transaction, naming the device, the bus and the register.
#[derive(Debug, Clone, thiserror::Error)]
#[error("{device} (rs485 {port}, slave {slave}): {what}")]
pub struct BusError {
    pub device: String,
    pub port: String,
    pub slave: u8,
    pub what: String,
    pub kind: BusErrorKind,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BusErrorKind {
    /// No (valid) answer within the timeout on every try.
    NoAnswer,
    /// The device answered with a Modbus exception.
    Exception,
    /// The port could not be opened or broke.
    Link,
    /// A stop took the bus; this normal request gave way.
    Preempted,
    /// The scheduler is gone (robot shutting down).
    Closed,
}

struct Transaction {
    device: Arc<str>,
    slave: u8,
    op: ModbusOp,
    single_try: bool,
    motion: bool,
    /// When it was queued, on the clock that counts through a freeze ([`super::boot_clock_s`]).
    queued_at_s: f64,
    reply: oneshot::Sender<Result<Vec<u16>, BusError>>,
}

/// Counters a measurement or the TUI can read.
#[derive(Debug, Default)]
pub struct BusStats {
    pub transactions: AtomicU64,
    pub failures: AtomicU64,
    pub busy_us: AtomicU64,
}

/// Cheap to clone; every driver on the bus holds one.
#[derive(Clone)]
pub struct Rs485Handle {
    name: Arc<str>,
    port: Arc<str>,
    urgent: mpsc::UnboundedSender<Transaction>,
    normal: mpsc::Sender<Transaction>,
    pub stats: Arc<BusStats>,
    /// Set while the e-stop is latched: motion requests are dropped at the queue's head.
    motion_inhibited: Arc<AtomicBool>,
    /// When the set-points now being sent were decided (boot clock, f64 bits; 0 = unset).
    decided_at: Arc<AtomicU64>,
}

#[derive(Debug, Clone)]
pub struct Rs485Settings {
    pub name: String,
    pub timeout: Duration,
    pub retries: u32,
    pub gap: Duration,
    /// The per-try timeout of [`Priority::UrgentOnce`] (an e-stop's first round).
    pub stop_timeout: Duration,
}

impl From<&crate::profile::hardware::Rs485BusConfig> for Rs485Settings {
    fn from(c: &crate::profile::hardware::Rs485BusConfig) -> Self {
        Rs485Settings {
            name: c.name.clone(),
            timeout: Duration::from_millis(c.timeout_ms),
            retries: c.retries,
            gap: Duration::from_millis(c.gap_ms),
            stop_timeout: Duration::from_millis(c.stop_timeout_ms.min(c.timeout_ms)),
        }
    }
}

impl Rs485Handle {
    /// Start the bus scheduler on the current tokio runtime.
    pub fn spawn(settings: Rs485Settings, port: PortSpec) -> Rs485Handle {
        let (utx, urx) = mpsc::unbounded_channel();
        let (ntx, nrx) = mpsc::channel(64);
        let stats = Arc::new(BusStats::default());
        let motion_inhibited = Arc::new(AtomicBool::new(false));
        let port_name: Arc<str> = port.describe().into();
        let sched = Scheduler {
            settings: settings.clone(),
            port_name: port_name.clone(),
            spec: Some(port),
            link: None,
            ctx: None,
            urgent: urx,
            normal: nrx,
            stats: stats.clone(),
            last_open_try: None,
            motion_inhibited: motion_inhibited.clone(),
        };
        tokio::spawn(sched.run());
        Rs485Handle {
            name: settings.name.into(),
            port: port_name,
            urgent: utx,
            normal: ntx,
            stats,
            motion_inhibited,
            decided_at: Arc::new(AtomicU64::new(0)),
        }
    }

    pub fn name(&self) -> &str {
        &self.name
    }

    /// While set, [`Priority::Motion`] requests are dropped unsent (the e-stop latch).
    pub fn inhibit_motion(&self, on: bool) {
        self.motion_inhibited.store(on, Ordering::SeqCst);
    }

    /// The control loop's tick that decides the coming motion requests started at `boot_s`
    /// ([`super::boot_clock_s`]): their age counts from then, so one queued after a freeze
    /// that began mid-tick is as stale as the tick.
    pub fn mark_decision_time(&self, boot_s: f64) {
        self.decided_at.store(boot_s.to_bits(), Ordering::SeqCst);
    }

    pub fn port(&self) -> &str {
        &self.port
    }

    pub async fn call(
        &self,
        priority: Priority,
        device: &Arc<str>,
        slave: u8,
        op: ModbusOp,
    ) -> Result<Vec<u16>, BusError> {
        let (tx, rx) = oneshot::channel();
        let closed = |what: &str| BusError {
            device: device.to_string(),
            port: self.port.to_string(),
            slave,
            what: what.into(),
            kind: BusErrorKind::Closed,
        };
        let t = Transaction {
            device: device.clone(),
            slave,
            op,
            single_try: priority == Priority::UrgentOnce,
            motion: priority == Priority::Motion,
            queued_at_s: match (priority, self.decided_at.load(Ordering::SeqCst)) {
                (Priority::Motion, bits) if bits != 0 => f64::from_bits(bits),
                _ => super::boot_clock_s(),
            },
            reply: tx,
        };
        let sent = match priority {
            Priority::Urgent | Priority::UrgentOnce => self.urgent.send(t).is_ok(),
            Priority::Normal | Priority::Motion => self.normal.send(t).await.is_ok(),
        };
        if !sent {
            return Err(closed("bus scheduler stopped"));
        }
        rx.await
            .unwrap_or_else(|_| Err(closed("bus scheduler dropped the request")))
    }
}

struct Scheduler {
    settings: Rs485Settings,
    port_name: Arc<str>,
    spec: Option<PortSpec>,
    link: Option<Link>,
    ctx: Option<tokio_modbus::client::Context>,
    urgent: mpsc::UnboundedReceiver<Transaction>,
    normal: mpsc::Receiver<Transaction>,
    stats: Arc<BusStats>,
    last_open_try: Option<Instant>,
    motion_inhibited: Arc<AtomicBool>,
}

enum TryError {
    Timeout,
    Bad(String),
    Exception(String),
    Link(String),
}

impl Scheduler {
    async fn run(mut self) {
        let mut last_end = Instant::now();
        loop {
            let (t, urgent) = tokio::select! {
                biased;
                Some(t) = self.urgent.recv() => (t, true),
                Some(t) = self.normal.recv() => (t, false),
                else => break,
            };
            if t.motion && self.motion_inhibited.load(Ordering::SeqCst) {
                let what = format!("{}: dropped, the e-stop is latched", t.op);
                let e = self.error(&t, BusErrorKind::Preempted, what);
                let _ = t.reply.send(Err(e));
                continue;
            }
            let gap_end = last_end + self.settings.gap;
            tokio::time::sleep_until(gap_end.into()).await;
            let started = Instant::now();
            let result = self.execute(&t, urgent).await;
            last_end = Instant::now();
            self.stats.transactions.fetch_add(1, Ordering::Relaxed);
            self.stats
                .busy_us
                .fetch_add((last_end - started).as_micros() as u64, Ordering::Relaxed);
            if result.is_err() {
                self.stats.failures.fetch_add(1, Ordering::Relaxed);
            }
            let _ = t.reply.send(result);
        }
    }

    fn error(&self, t: &Transaction, kind: BusErrorKind, what: String) -> BusError {
        BusError {
            device: t.device.to_string(),
            port: self.port_name.to_string(),
            slave: t.slave,
            what,
            kind,
        }
    }

    fn ensure_link(&mut self) -> Result<(), String> {
        if self.link.as_ref().is_some_and(|l| l.alive()) && self.ctx.is_some() {
            return Ok(());
        }
        if self.link.as_ref().is_some_and(|l| l.alive()) {
            // Fresh framing on the same link: drops any half-decoded frame.
            if let Some(l) = &self.link {
                self.ctx = Some(tokio_modbus::client::rtu::attach(l.transport()));
            }
            return Ok(());
        }
        self.ctx = None;
        self.link = None;
        let stream = match self.spec.take() {
            Some(PortSpec::Stream(s)) => s,
            Some(PortSpec::Path { path, baud }) => {
                // Reopen at most every 100 ms so a missing adapter does not spin.
                if self
                    .last_open_try
                    .is_some_and(|t| t.elapsed() < Duration::from_millis(100))
                {
                    self.spec = Some(PortSpec::Path { path, baud });
                    return Err("port is closed (reopening)".into());
                }
                self.last_open_try = Some(Instant::now());
                let r = open_serial(&path, baud);
                self.spec = Some(PortSpec::Path { path, baud });
                r.map_err(|e| format!("cannot open port: {e}"))?
            }
            None => return Err("link broke and a stream cannot be reopened".into()),
        };
        let link = Link::start(stream);
        self.ctx = Some(tokio_modbus::client::rtu::attach(link.transport()));
        self.link = Some(link);
        Ok(())
    }

    async fn execute(&mut self, t: &Transaction, urgent: bool) -> Result<Vec<u16>, BusError> {
        let tries = if t.single_try {
            1
        } else {
            self.settings.retries + 1
        };
        let mut last = String::new();
        // Decided before a freeze (SIGSTOP, suspend) — checked at the last moment before the
        // bytes go out: a request that old is not what anybody wants now. No news to the
        // caller.
        let waited_s = super::boot_clock_s() - t.queued_at_s;
        if !urgent && waited_s > STALE_AFTER_S {
            let what = format!("{}: dropped, decided {:.0} ms ago", t.op, waited_s * 1e3);
            return Err(self.error(t, BusErrorKind::Preempted, what));
        }
        let send_by_s = send_by_s(t.motion, t.queued_at_s);
        for attempt in 0..tries {
            let now_s = super::boot_clock_s();
            if now_s > send_by_s {
                let what = format!(
                    "{}: not tried again, decided {:.0} ms ago ({last})",
                    t.op,
                    (now_s - t.queued_at_s) * 1e3
                );
                return Err(self.error(t, BusErrorKind::Preempted, what));
            }
            if attempt > 0 {
                if !urgent && !self.urgent.is_empty() {
                    return Err(self.error(
                        t,
                        BusErrorKind::Preempted,
                        format!("{} gave way to a stop after {attempt} tries ({last})", t.op),
                    ));
                }
                tokio::time::sleep(self.settings.gap).await;
            }
            if let Err(e) = self.ensure_link() {
                return Err(self.error(t, BusErrorKind::Link, format!("{}: {e}", t.op)));
            }
            if let Some(l) = &self.link {
                l.drain();
                l.send_by(send_by_s);
            }
            let timeout = if t.single_try {
                self.settings.stop_timeout
            } else {
                self.settings.timeout
            };
            match self.try_once(t, timeout).await {
                Ok(v) => return Ok(v),
                Err(TryError::Exception(e)) => {
                    return Err(self.error(
                        t,
                        BusErrorKind::Exception,
                        format!("{} refused: {e}", t.op),
                    ))
                }
                Err(TryError::Timeout) => {
                    last = "no answer".into();
                    self.ctx = None;
                }
                Err(TryError::Bad(e)) => {
                    last = format!("bad answer: {e}");
                    self.ctx = None;
                }
                Err(TryError::Link(e)) => {
                    last = format!("link error: {e}");
                    self.ctx = None;
                    if let Some(l) = &self.link {
                        l.kill();
                    }
                }
            }
        }
        let what = if last == "no answer" {
            format!("no answer to {} after {tries} tries", t.op)
        } else {
            format!("{} failed after {tries} tries, last: {last}", t.op)
        };
        Err(self.error(t, BusErrorKind::NoAnswer, what))
    }

    async fn try_once(&mut self, t: &Transaction, timeout: Duration) -> Result<Vec<u16>, TryError> {
        let Some(ctx) = self.ctx.as_mut() else {
            return Err(TryError::Link("not connected".into()));
        };
        ctx.set_slave(Slave(t.slave));
        // Through `Client::call`, not tokio-modbus's `Reader`/`Writer` helpers: those check
        // the answer (word count, echoed address and value) with `debug_assert!` only, which
        // panics the bus task in debug builds and lets a wrong answer through in release
        // (found by fuzzing: docs/reliability.md). Every answer is checked here instead.
        let fut = async {
            match &t.op {
                ModbusOp::Read { addr, count } => {
                    ctx.call(Request::ReadHoldingRegisters(*addr, *count)).await
                }
                ModbusOp::WriteOne { addr, value } => {
                    ctx.call(Request::WriteSingleRegister(*addr, *value)).await
                }
                ModbusOp::WriteMany { addr, values } => {
                    ctx.call(Request::WriteMultipleRegisters(
                        *addr,
                        std::borrow::Cow::Borrowed(values),
                    ))
                    .await
                }
            }
        };
        match tokio::time::timeout(timeout, fut).await {
            Err(_) => Err(TryError::Timeout),
            Ok(Ok(Ok(r))) => check_answer(&t.op, r).map_err(TryError::Bad),
            Ok(Ok(Err(exc))) => Err(TryError::Exception(format!("{exc:?}"))),
            Ok(Err(tokio_modbus::Error::Protocol(p))) => Err(TryError::Bad(p.to_string())),
            Ok(Err(tokio_modbus::Error::Transport(e))) => {
                if e.kind() == std::io::ErrorKind::InvalidData {
                    Err(TryError::Bad(e.to_string()))
                } else {
                    Err(TryError::Link(e.to_string()))
                }
            }
        }
    }
}

/// The words of a read, or nothing for a write, when the answer is the one `op` asked for:
/// as many words as asked; a write's echo naming the same address and value (or count).
fn check_answer(op: &ModbusOp, answer: Response) -> Result<Vec<u16>, String> {
    match (op, answer) {
        (ModbusOp::Read { count, .. }, Response::ReadHoldingRegisters(words)) => {
            if words.len() == *count as usize {
                Ok(words)
            } else {
                Err(format!("{} words instead of {count}", words.len()))
            }
        }
        (ModbusOp::WriteOne { addr, value }, Response::WriteSingleRegister(a, v)) => {
            if (a, v) == (*addr, *value) {
                Ok(Vec::new())
            } else {
                Err(format!(
                    "write echoed register {a} = {v}, not {addr} = {value}"
                ))
            }
        }
        (ModbusOp::WriteMany { addr, values }, Response::WriteMultipleRegisters(a, n)) => {
            if (a, n as usize) == (*addr, values.len()) {
                Ok(Vec::new())
            } else {
                Err(format!(
                    "write echoed {n} registers from {a}, not {} from {addr}",
                    values.len()
                ))
            }
        }
        (_, other) => Err(format!("answer to another function: {other:?}")),
    }
}

// ------------------------------------------------------------------ link

/// A byte stream split into a reader and a writer task, so the scheduler can throw away
/// stale bytes between transactions and rebuild the Modbus framing without reopening the port.
struct Link {
    shared: Arc<Mutex<LinkRx>>,
    write_tx: mpsc::UnboundedSender<Outgoing>,
    /// The latest boot-clock time the current try's bytes may go out (f64 bits).
    send_by: Arc<AtomicU64>,
    alive: Arc<AtomicBool>,
    tasks: Vec<tokio::task::JoinHandle<()>>,
}

struct LinkRx {
    rx: mpsc::UnboundedReceiver<Vec<u8>>,
    leftover: VecDeque<u8>,
}

impl Link {
    fn start(stream: Box<dyn ByteStream>) -> Link {
        let (mut rd, mut wr) = tokio::io::split(stream);
        let (in_tx, in_rx) = mpsc::unbounded_channel::<Vec<u8>>();
        let (out_tx, mut out_rx) = mpsc::unbounded_channel::<Outgoing>();
        let alive = Arc::new(AtomicBool::new(true));
        let a1 = alive.clone();
        let reader = tokio::spawn(async move {
            let mut buf = [0u8; 512];
            loop {
                match rd.read(&mut buf).await {
                    Ok(0) | Err(_) => break,
                    Ok(n) => {
                        if in_tx.send(buf[..n].to_vec()).is_err() {
                            break;
                        }
                    }
                }
            }
            a1.store(false, Ordering::SeqCst);
        });
        let a2 = alive.clone();
        let writer = tokio::spawn(async move {
            while let Some(out) = out_rx.recv().await {
                // The last look before the wire: bytes handed over before a freeze and
                // written after it would carry a stale set-point. Unsent, the try times out.
                if super::boot_clock_s() > out.send_by_s {
                    continue;
                }
                if wr.write_all(&out.bytes).await.is_err() || wr.flush().await.is_err() {
                    break;
                }
            }
            a2.store(false, Ordering::SeqCst);
        });
        Link {
            shared: Arc::new(Mutex::new(LinkRx {
                rx: in_rx,
                leftover: VecDeque::new(),
            })),
            write_tx: out_tx,
            send_by: Arc::new(AtomicU64::new(f64::INFINITY.to_bits())),
            alive,
            tasks: vec![reader, writer],
        }
    }

    fn alive(&self) -> bool {
        self.alive.load(Ordering::SeqCst)
    }

    fn kill(&self) {
        self.alive.store(false, Ordering::SeqCst);
    }

    fn drain(&self) {
        if let Ok(mut s) = self.shared.lock() {
            s.leftover.clear();
            while s.rx.try_recv().is_ok() {}
        }
    }

    /// Bytes written from now on are dropped unsent after `boot_s` ([`super::boot_clock_s`]).
    fn send_by(&self, boot_s: f64) {
        self.send_by.store(boot_s.to_bits(), Ordering::SeqCst);
    }

    fn transport(&self) -> LinkTransport {
        LinkTransport {
            shared: self.shared.clone(),
            write_tx: self.write_tx.clone(),
            send_by: self.send_by.clone(),
        }
    }
}

impl Drop for Link {
    fn drop(&mut self) {
        for t in &self.tasks {
            t.abort();
        }
    }
}

struct LinkTransport {
    shared: Arc<Mutex<LinkRx>>,
    write_tx: mpsc::UnboundedSender<Outgoing>,
    send_by: Arc<AtomicU64>,
}

/// Bytes for the wire and the time after which they must not go out.
struct Outgoing {
    bytes: Vec<u8>,
    send_by_s: f64,
}

impl fmt::Debug for LinkTransport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("LinkTransport")
    }
}

impl AsyncRead for LinkTransport {
    fn poll_read(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &mut ReadBuf<'_>,
    ) -> Poll<std::io::Result<()>> {
        let Ok(mut s) = self.shared.lock() else {
            return Poll::Ready(Err(std::io::Error::other("link poisoned")));
        };
        if s.leftover.is_empty() {
            match s.rx.poll_recv(cx) {
                Poll::Ready(Some(v)) => s.leftover.extend(v),
                Poll::Ready(None) => return Poll::Ready(Ok(())),
                Poll::Pending => return Poll::Pending,
            }
        }
        let n = buf.remaining().min(s.leftover.len());
        let bytes: Vec<u8> = s.leftover.drain(..n).collect();
        buf.put_slice(&bytes);
        Poll::Ready(Ok(()))
    }
}

impl AsyncWrite for LinkTransport {
    fn poll_write(
        self: Pin<&mut Self>,
        _cx: &mut Context<'_>,
        buf: &[u8],
    ) -> Poll<std::io::Result<usize>> {
        let out = Outgoing {
            bytes: buf.to_vec(),
            send_by_s: f64::from_bits(self.send_by.load(Ordering::SeqCst)),
        };
        match self.write_tx.send(out) {
            Ok(()) => Poll::Ready(Ok(buf.len())),
            Err(_) => Poll::Ready(Err(std::io::ErrorKind::BrokenPipe.into())),
        }
    }
    fn poll_flush(self: Pin<&mut Self>, _cx: &mut Context<'_>) -> Poll<std::io::Result<()>> {
        Poll::Ready(Ok(()))
    }
    fn poll_shutdown(self: Pin<&mut Self>, _cx: &mut Context<'_>) -> Poll<std::io::Result<()>> {
        Poll::Ready(Ok(()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::hw::boot_clock_s;

    /// A device that never answers: counts the bytes it was sent until `quiet` passes
    /// without any.
    async fn bytes_heard(mut device: tokio::io::DuplexStream, quiet: Duration) -> usize {
        let mut heard = 0;
        let mut buf = [0u8; 256];
        while let Ok(Ok(n)) = tokio::time::timeout(quiet, device.read(&mut buf)).await {
            if n == 0 {
                break;
            }
            heard += n;
        }
        heard
    }

    /// A bus to a device that never answers (tries of 300 ms, `retries` retries), and the
    /// count of the bytes the device was sent.
    fn silent_bus(retries: u32) -> (Rs485Handle, tokio::task::JoinHandle<usize>) {
        let (ours, device) = tokio::io::duplex(4096);
        let settings = Rs485Settings {
            name: "test-bus".into(),
            timeout: Duration::from_millis(300),
            retries,
            gap: Duration::from_millis(5),
            stop_timeout: Duration::from_millis(50),
        };
        let bus = Rs485Handle::spawn(settings, PortSpec::Stream(Box::new(ours)));
        (
            bus,
            tokio::spawn(bytes_heard(device, Duration::from_millis(1500))),
        )
    }

    /// A freeze while a set-point waits for its answer wakes to a timed-out try: its
    /// retries must not send the old set-point again. Without a freeze the same happens
    /// to a set-point whose tries outlast [`STALE_AFTER_S`] — which this test uses.
    #[tokio::test]
    async fn a_set_point_that_grows_stale_unanswered_is_not_tried_again() {
        let (bus, listener) = silent_bus(5);
        // Decided 0.3 s ago: the first try goes out, the second would be 0.6 s old.
        bus.mark_decision_time(boot_clock_s() - 0.3);
        let hub: Arc<str> = "hub-test".into();
        let op = ModbusOp::WriteMany {
            addr: 0x2088,
            values: vec![35, 65501],
        };
        let e = bus.call(Priority::Motion, &hub, 3, op).await.unwrap_err();
        assert_eq!(e.kind, BusErrorKind::Preempted, "{e}");
        assert!(e.what.contains("not tried again"), "{e}");
        // slave, function, address, count, byte count, 2 words, CRC: one frame of 13 bytes.
        assert_eq!(
            listener.await.unwrap(),
            13,
            "the set-point went out more than once"
        );
    }

    /// A poll is tried as often as the profile says, however long its tries take: a dead
    /// device is found by its polls' failures ("no answer"), never excused as a stale request.
    #[tokio::test]
    async fn a_poll_of_a_silent_device_uses_every_try_and_fails_as_no_answer() {
        let (bus, listener) = silent_bus(2);
        let hub: Arc<str> = "hub-test".into();
        let op = ModbusOp::Read {
            addr: 0x20AB,
            count: 4,
        };
        let e = bus.call(Priority::Normal, &hub, 3, op).await.unwrap_err();
        assert_eq!(e.kind, BusErrorKind::NoAnswer, "{e}");
        // slave, function, address, count, CRC: 8 bytes a try, three tries over 0.9 s.
        assert_eq!(listener.await.unwrap(), 3 * 8);
    }

    /// Bytes handed to the link before a freeze and reaching its writer after it are not
    /// written: the writer is the last look before the wire.
    #[tokio::test]
    async fn the_link_drops_bytes_past_their_send_by_time() {
        let (ours, mut device) = tokio::io::duplex(4096);
        let link = Link::start(Box::new(ours));
        let mut transport = link.transport();
        link.send_by(boot_clock_s() - 1.0);
        transport.write_all(b"stale").await.unwrap();
        link.send_by(f64::INFINITY);
        transport.write_all(b"fresh").await.unwrap();
        let mut buf = [0u8; 16];
        let n = tokio::time::timeout(Duration::from_secs(2), device.read(&mut buf))
            .await
            .expect("the fresh bytes arrive")
            .unwrap();
        assert_eq!(&buf[..n], b"fresh");
    }

    #[test]
    fn answers_are_checked_against_what_was_asked() {
        let read = ModbusOp::Read { addr: 16, count: 4 };
        assert_eq!(
            check_answer(&read, Response::ReadHoldingRegisters(vec![1, 2, 3, 4])),
            Ok(vec![1, 2, 3, 4])
        );
        assert_eq!(
            check_answer(&read, Response::ReadHoldingRegisters(vec![0])),
            Err("1 words instead of 4".into())
        );
        let one = ModbusOp::WriteOne { addr: 5, value: 9 };
        assert_eq!(
            check_answer(&one, Response::WriteSingleRegister(5, 9)),
            Ok(vec![])
        );
        assert!(check_answer(&one, Response::WriteSingleRegister(5, 8)).is_err());
        assert!(check_answer(&one, Response::WriteSingleRegister(6, 9)).is_err());
        let many = ModbusOp::WriteMany {
            addr: 7,
            values: vec![1, 2],
        };
        assert_eq!(
            check_answer(&many, Response::WriteMultipleRegisters(7, 2)),
            Ok(vec![])
        );
        assert!(check_answer(&many, Response::WriteMultipleRegisters(7, 1)).is_err());
        assert!(check_answer(&read, Response::WriteSingleRegister(16, 4)).is_err());
    }
}
