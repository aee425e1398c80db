//! CAN transports behind one trait, [`CanBus`]: Linux SocketCAN (production, through the
//! `socketcan` crate), SLCAN (Lawicel ASCII) over any serial byte stream (USB CAN adapters, a
//! pty pair to the simulator), and an in-memory pair for tests. This module moves 8-byte
//! frames; it knows nothing of motors (see `devices` for the RMD-X protocol).

use async_trait::async_trait;
use std::fmt;
use std::time::Duration;
use tokio::io::{AsyncRead, AsyncReadExt, AsyncWrite, AsyncWriteExt};
use tokio::sync::mpsc;

/// One classic CAN data frame.
#[derive(Clone, Copy, PartialEq, Eq)]
pub struct CanFrame {
    pub id: u32,
    pub extended: bool,
    pub len: u8,
    pub data: [u8; 8],
}

impl CanFrame {
    /// A standard-id frame; data beyond 8 bytes is cut off.
    pub fn new(id: u32, data: &[u8]) -> CanFrame {
        let mut d = [0u8; 8];
        let len = data.len().min(8);
        d[..len].copy_from_slice(&data[..len]);
        CanFrame {
            id,
            extended: id > 0x7FF,
            len: len as u8,
            data: d,
        }
    }

    pub fn payload(&self) -> &[u8] {
        &self.data[..self.len as usize]
    }
}

impl fmt::Debug for CanFrame {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{:03X}#", self.id)?;
        for b in self.payload() {
            write!(f, "{b:02X}")?;
        }
        Ok(())
    }
}

#[derive(Debug, thiserror::Error)]
pub enum CanError {
    #[error("CAN I/O error: {0}")]
    Io(#[from] std::io::Error),
    #[error("CAN adapter refused {0:?} (answered BEL)")]
    Refused(String),
    #[error("CAN bus closed")]
    Closed,
}

/// A CAN bus as drivers see it. `recv` must be cancel-safe (drivers wrap it in timeouts).
#[async_trait]
pub trait CanBus: Send {
    async fn send(&mut self, frame: CanFrame) -> Result<(), CanError>;
    /// [`CanBus::send`], the frame not to go out after `send_by_s` on the boot clock
    /// ([`super::boot_clock_s`]): a back-end that hands frames to another thread drops one
    /// that reaches the wire later (taken before a freeze, written after it). Back-ends that
    /// write at once need nothing more than `send`.
    async fn send_by(&mut self, frame: CanFrame, send_by_s: f64) -> Result<(), CanError> {
        let _ = send_by_s;
        self.send(frame).await
    }
    async fn recv(&mut self) -> Result<CanFrame, CanError>;
    /// For messages: `slcan /dev/ttyACM0`, `socketcan can0`, `memory`.
    fn describe(&self) -> String;
}

// ---------------------------------------------------------------- SLCAN

/// SLCAN bitrate command for a bit rate (`S0`..`S8`).
pub fn slcan_bitrate_code(bitrate: u32) -> Option<char> {
    let c = match bitrate {
        10_000 => '0',
        20_000 => '1',
        50_000 => '2',
        100_000 => '3',
        125_000 => '4',
        250_000 => '5',
        500_000 => '6',
        800_000 => '7',
        1_000_000 => '8',
        _ => return None,
    };
    Some(c)
}

/// Encode a frame as an SLCAN transmit command, CR included: `t1418A400640028230000\r`.
pub fn slcan_encode(frame: &CanFrame) -> String {
    let mut s = if frame.extended {
        format!("T{:08X}{}", frame.id & 0x1FFF_FFFF, frame.len)
    } else {
        format!("t{:03X}{}", frame.id & 0x7FF, frame.len)
    };
    for b in frame.payload() {
        s.push_str(&format!("{b:02X}"));
    }
    s.push('\r');
    s
}

/// Decode one SLCAN line (without its CR) that carries a frame (`t…` / `T…`).
pub fn slcan_decode(line: &[u8]) -> Option<CanFrame> {
    let text = std::str::from_utf8(line).ok()?;
    let (extended, id_len) = match text.as_bytes().first()? {
        b't' => (false, 3),
        b'T' => (true, 8),
        _ => return None,
    };
    let id = u32::from_str_radix(text.get(1..1 + id_len)?, 16).ok()?;
    // An 11-bit standard or 29-bit extended id, nothing wider (found by fuzzing: `t823…`).
    if id > if extended { 0x1FFF_FFFF } else { 0x7FF } {
        return None;
    }
    let len = text.get(1 + id_len..2 + id_len)?.parse::<u8>().ok()?;
    if len > 8 {
        return None;
    }
    let hex = text.get(2 + id_len..)?;
    // Some adapters append a 4-digit timestamp: accept data followed by at most that.
    if hex.len() < 2 * len as usize {
        return None;
    }
    let mut data = [0u8; 8];
    for (i, d) in data.iter_mut().enumerate().take(len as usize) {
        *d = u8::from_str_radix(hex.get(2 * i..2 * i + 2)?, 16).ok()?;
    }
    Some(CanFrame {
        id,
        extended,
        len,
        data,
    })
}

/// An SLCAN adapter on a byte stream (a serial port or one end of a pty pair).
pub struct SlcanBus<T> {
    io: T,
    buf: Vec<u8>,
    name: String,
    /// Commands sent whose CR/BEL answer has not been read yet.
    pending_acks: usize,
}

impl<T: AsyncRead + AsyncWrite + Unpin + Send> SlcanBus<T> {
    /// Close, set the bit rate and open the channel. Answers are read as frames arrive.
    pub async fn open(mut io: T, bitrate: u32, name: &str) -> Result<SlcanBus<T>, CanError> {
        let code = slcan_bitrate_code(bitrate).ok_or_else(|| {
            CanError::Io(std::io::Error::new(
                std::io::ErrorKind::InvalidInput,
                format!("SLCAN has no code for {bitrate} bit/s"),
            ))
        })?;
        io.write_all(format!("C\rS{code}\rO\r").as_bytes()).await?;
        io.flush().await?;
        Ok(SlcanBus {
            io,
            buf: Vec::new(),
            name: name.to_string(),
            pending_acks: 3,
        })
    }
}

#[async_trait]
impl<T: AsyncRead + AsyncWrite + Unpin + Send> CanBus for SlcanBus<T> {
    async fn send(&mut self, frame: CanFrame) -> Result<(), CanError> {
        self.io.write_all(slcan_encode(&frame).as_bytes()).await?;
        self.io.flush().await?;
        self.pending_acks += 1;
        Ok(())
    }

    async fn recv(&mut self) -> Result<CanFrame, CanError> {
        loop {
            while let Some(end) = self.buf.iter().position(|b| *b == b'\r' || *b == 0x07) {
                let line: Vec<u8> = self.buf.drain(..=end).collect();
                let body = &line[..line.len() - 1];
                if let Some(f) = slcan_decode(body) {
                    return Ok(f);
                }
                // CR (ok), `z`/`Z` (transmitted) or BEL (error) answer a command of ours.
                self.pending_acks = self.pending_acks.saturating_sub(1);
                if line.last() == Some(&0x07) {
                    tracing::warn!(bus = %self.name, "SLCAN adapter answered BEL (error)");
                }
            }
            if self.buf.len() > 4096 {
                // Noise with no line end: drop it rather than grow without bound.
                self.buf.clear();
            }
            let mut tmp = [0u8; 256];
            let n = self.io.read(&mut tmp).await?;
            if n == 0 {
                return Err(CanError::Closed);
            }
            self.buf.extend_from_slice(&tmp[..n]);
        }
    }

    fn describe(&self) -> String {
        format!("slcan {}", self.name)
    }
}

// ---------------------------------------------------------------- in memory

/// One end of an in-memory CAN link; frames sent on one end arrive at the other.
pub struct MemoryCan {
    tx: mpsc::UnboundedSender<CanFrame>,
    rx: mpsc::UnboundedReceiver<CanFrame>,
}

pub fn memory_pair() -> (MemoryCan, MemoryCan) {
    let (atx, arx) = mpsc::unbounded_channel();
    let (btx, brx) = mpsc::unbounded_channel();
    (
        MemoryCan { tx: atx, rx: brx },
        MemoryCan { tx: btx, rx: arx },
    )
}

#[async_trait]
impl CanBus for MemoryCan {
    async fn send(&mut self, frame: CanFrame) -> Result<(), CanError> {
        self.tx.send(frame).map_err(|_| CanError::Closed)
    }
    async fn recv(&mut self) -> Result<CanFrame, CanError> {
        self.rx.recv().await.ok_or(CanError::Closed)
    }
    fn describe(&self) -> String {
        "memory".into()
    }
}

// ---------------------------------------------------------------- SocketCAN

/// A Linux SocketCAN interface. The socket is blocking; a reader and a writer thread bridge
/// it to the async side (the `socketcan` crate is built without its tokio feature).
pub struct SocketCanBus {
    ifname: String,
    tx: mpsc::UnboundedSender<(CanFrame, f64)>,
    rx: mpsc::UnboundedReceiver<CanFrame>,
}

/// The writer thread's loop: each frame written unless its send-by time (boot clock) has
/// passed, until the channel closes or a write fails.
fn write_frames(
    out_rx: &mut mpsc::UnboundedReceiver<(CanFrame, f64)>,
    mut write: impl FnMut(&CanFrame) -> std::io::Result<()>,
) {
    while let Some((f, send_by_s)) = out_rx.blocking_recv() {
        // The last look before the wire: a set-point taken before a freeze and written
        // after it is stale (see rs485::STALE_AFTER_S).
        if super::boot_clock_s() > send_by_s {
            continue;
        }
        if write(&f).is_err() {
            return;
        }
    }
}

impl SocketCanBus {
    pub fn open(ifname: &str) -> Result<SocketCanBus, CanError> {
        use socketcan::Socket;
        let sock = socketcan::CanSocket::open(ifname)?;
        sock.set_read_timeout(Duration::from_millis(100))?;
        let sock = std::sync::Arc::new(sock);
        let (in_tx, in_rx) = mpsc::unbounded_channel();
        let (out_tx, mut out_rx) = mpsc::unbounded_channel::<(CanFrame, f64)>();
        let reader = sock.clone();
        std::thread::Builder::new()
            .name(format!("socketcan-rx {ifname}"))
            .spawn(move || loop {
                match reader.read_frame() {
                    Ok(f) => {
                        if let Some(f) = from_socketcan(&f) {
                            if in_tx.send(f).is_err() {
                                return;
                            }
                        }
                    }
                    Err(e)
                        if matches!(
                            e.kind(),
                            std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                        ) =>
                    {
                        if in_tx.is_closed() {
                            return;
                        }
                    }
                    Err(_) => return,
                }
            })?;
        std::thread::Builder::new()
            .name(format!("socketcan-tx {ifname}"))
            .spawn(move || {
                write_frames(&mut out_rx, |f| match to_socketcan(f) {
                    Some(frame) => sock.write_frame(&frame),
                    None => Ok(()),
                })
            })?;
        Ok(SocketCanBus {
            ifname: ifname.to_string(),
            tx: out_tx,
            rx: in_rx,
        })
    }
}

fn to_socketcan(f: &CanFrame) -> Option<socketcan::CanFrame> {
    use socketcan::{EmbeddedFrame, ExtendedId, Id, StandardId};
    let id: Id = if f.extended {
        Id::Extended(ExtendedId::new(f.id)?)
    } else {
        Id::Standard(StandardId::new(f.id as u16)?)
    };
    socketcan::CanFrame::new(id, f.payload())
}

fn from_socketcan(f: &socketcan::CanFrame) -> Option<CanFrame> {
    use socketcan::{EmbeddedFrame, Id};
    let (id, extended) = match f.id() {
        Id::Standard(s) => (u32::from(s.as_raw()), false),
        Id::Extended(e) => (e.as_raw(), true),
    };
    let mut fr = CanFrame::new(id, f.data());
    fr.extended = extended;
    Some(fr)
}

#[async_trait]
impl CanBus for SocketCanBus {
    async fn send(&mut self, frame: CanFrame) -> Result<(), CanError> {
        self.send_by(frame, f64::INFINITY).await
    }
    async fn send_by(&mut self, frame: CanFrame, send_by_s: f64) -> Result<(), CanError> {
        self.tx
            .send((frame, send_by_s))
            .map_err(|_| CanError::Closed)
    }
    async fn recv(&mut self) -> Result<CanFrame, CanError> {
        self.rx.recv().await.ok_or(CanError::Closed)
    }
    fn describe(&self) -> String {
        format!("socketcan {}", self.ifname)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// SocketCAN's writer thread drops a frame whose send-by time has passed and writes the
    /// rest in order (the socket itself needs a kernel with SocketCAN: not tested here).
    #[test]
    fn the_socketcan_writer_drops_frames_past_their_send_by_time() {
        let (tx, mut rx) = mpsc::unbounded_channel();
        let now = crate::hw::boot_clock_s();
        tx.send((CanFrame::new(0x141, &[1]), now - 1.0)).unwrap();
        tx.send((CanFrame::new(0x141, &[2]), f64::INFINITY))
            .unwrap();
        tx.send((CanFrame::new(0x141, &[3]), now + 60.0)).unwrap();
        drop(tx);
        let mut written = Vec::new();
        write_frames(&mut rx, |f| {
            written.push(f.data[0]);
            Ok(())
        });
        assert_eq!(written, vec![2, 3]);
    }

    #[test]
    fn slcan_round_trips_standard_and_extended_frames() {
        let f = CanFrame::new(0x141, &[0xA4, 0, 0x64, 0, 0x28, 0x23, 0, 0]);
        assert_eq!(slcan_encode(&f), "t1418A400640028230000\r");
        let line = slcan_encode(&f);
        assert_eq!(slcan_decode(line.trim_end().as_bytes()), Some(f));
        let e = CanFrame::new(0x1234_5678, &[1, 2]);
        assert_eq!(slcan_encode(&e), "T1234567820102\r");
        assert_eq!(slcan_decode(b"T1234567820102"), Some(e));
    }

    #[test]
    fn slcan_decode_rejects_garbage() {
        for bad in [
            &b""[..],
            b"t",
            b"t14",
            b"t1419",
            b"t1412A",
            b"x1410",
            b"tZZZ0",
        ] {
            assert_eq!(
                slcan_decode(bad),
                None,
                "{:?}",
                String::from_utf8_lossy(bad)
            );
        }
    }
}
