//! The serial motor board as a backend (docs/serial-protocol.md).
//!
//! An I/O thread makes the connection: it opens the device, says `Hello` and waits for
//! `HelloAck`, then hands the line to the control thread and sleeps until the line is
//! lost, to reopen it with backoff. Once connected, the control thread reads the line
//! itself at every tick, without blocking (a poll of zero timeout), and decodes what
//! came since the last: a thread woken for each of the board's 500 frames a second cost
//! more than the whole control loop (docs/benchmarks.md). So a lost board never blocks
//! the control loop either; the controller sees the loss as a fault.

use super::{Backend, BackendError, BackendKind, Health};
use proto::frame::{encode_frame, DecoderStats, FrameDecoder, MAX_FRAME};
use proto::serial::{BoardMessage, FaultCode, HostMessage, SERIAL_PROTOCOL_VERSION};
use proto::{ActuatorCommand, SensorSample};
use std::io::{ErrorKind, Read, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::time::{Duration, Instant};
use tracing::{info, warn};

/// A drive command lives this long on the board unless renewed.
pub const COMMAND_TTL: Duration = Duration::from_millis(100);
/// No sample for this long means the board is lost.
pub const SILENCE_LIMIT: Duration = Duration::from_millis(150);
const HANDSHAKE_TIMEOUT: Duration = Duration::from_millis(500);
const BACKOFF_MIN: Duration = Duration::from_millis(100);
const BACKOFF_MAX: Duration = Duration::from_secs(2);
/// How long the handshake's reads wait for bytes.
const HANDSHAKE_READ_TIMEOUT: Duration = Duration::from_millis(5);
/// The most a tick reads (64 reads of 1 KiB, 6.4 MB/s at 100 ticks a second: far more
/// than any baud rate carries), so a flooding line cannot hold the control loop.
const READS_PER_TICK: usize = 64;
/// How often the I/O thread looks at the stop flag while the line is up, should a
/// notification be missed.
const IDLE_CHECK: Duration = Duration::from_secs(1);

/// Why the line to the board is down, for the fault event and the log. The OS's and
/// the serial library's words are kept as text: their error types are neither `Clone`
/// nor comparable, and a loss is reported at every tick until the line is back.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LineLost {
    #[error("cannot open {}: {reason}", path.display())]
    Open { path: PathBuf, reason: String },
    /// The port could not be cloned into a writer, or its timeout not set.
    #[error("cannot {what} {}: {reason}", path.display())]
    Configure {
        what: &'static str,
        path: PathBuf,
        reason: String,
    },
    /// Nothing answered Hello within the handshake's time; what did come back tells a
    /// wrong port or baud rate from a board that is off.
    #[error("{} did not answer Hello within {} ms: {}", path.display(), HANDSHAKE_TIMEOUT.as_millis(), heard.describe(*baud))]
    NoAnswer {
        path: PathBuf,
        baud: u32,
        heard: Heard,
    },
    #[error("{}", fault_reason(*.0))]
    Refused(FaultCode),
    #[error("the device closed")]
    Closed,
    #[error("read failed: {0}")]
    Read(String),
    #[error("the board sent an {0}")]
    Implausible(proto::ImplausibleSample),
    #[error("no sample for {ms} ms")]
    Silent { ms: u128 },
    #[error("connecting to {}", .0.display())]
    Connecting(PathBuf),
    #[error("not connected")]
    NotConnected,
}

/// What came back from a device that did not answer Hello. No counts in it: the
/// reason is the fault event's message, and one that changed at every attempt would
/// raise a new event each time.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Heard {
    Nothing,
    /// Bytes, none of them a board's frame: another device, or another baud rate.
    NoFrames,
    /// Board frames, but not the answer: firmware of another protocol.
    FramesButNoAnswer,
}

impl Heard {
    fn of(bytes: usize, frames: u64) -> Heard {
        match (bytes, frames) {
            (0, _) => Heard::Nothing,
            (_, 0) => Heard::NoFrames,
            _ => Heard::FramesButNoAnswer,
        }
    }

    fn describe(self, baud: u32) -> String {
        match self {
            Heard::Nothing => {
                "nothing came back; is the board powered, and is this its port?".to_owned()
            }
            Heard::NoFrames => format!(
                "bytes came back, none of them a board's frame; is this the motor board's port, and does it run at {baud} baud?"
            ),
            Heard::FramesButNoAnswer => format!(
                "it sends frames but no answer; does its firmware speak serial protocol version {SERIAL_PROTOCOL_VERSION}?"
            ),
        }
    }
}

/// A connected line, read by the control thread.
struct Link {
    reader: Box<dyn serialport::SerialPort>,
    decoder: FrameDecoder,
    last_sample: Instant,
}

#[derive(Default)]
struct Shared {
    /// `Some` exactly while the board is connected.
    link: Option<Link>,
    writer: Option<Box<dyn serialport::SerialPort>>,
    /// Why the board is not connected, for the fault event.
    lost: Option<LineLost>,
    decoder: DecoderStats,
    frames_sent: u64,
}

impl Shared {
    fn connected(&self) -> bool {
        self.link.is_some()
    }

    /// The line failed: drop it, say why, and let the I/O thread reopen it.
    fn lose(&mut self, reason: LineLost) {
        self.link = None;
        self.writer = None;
        self.lost = Some(reason);
    }
}

/// The shared state, and the signal that the line was lost (or the backend dropped).
#[derive(Default)]
struct Line {
    shared: Mutex<Shared>,
    changed: Condvar,
}

impl Line {
    fn lock(&self) -> MutexGuard<'_, Shared> {
        self.shared
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner())
    }
}

/// A motor board on a serial line.
pub struct SerialBackend {
    line: Arc<Line>,
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
    seq: u32,
    buf: Box<[u8; 1024]>,
}

impl std::fmt::Debug for SerialBackend {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SerialBackend")
            .field("seq", &self.seq)
            .finish_non_exhaustive()
    }
}

impl SerialBackend {
    /// Starts talking to the board at `device`; returns at once, connecting in the
    /// background (the controller reports a fault until the board answers).
    pub fn open(device: &Path, baud: u32) -> SerialBackend {
        let line = Arc::new(Line::default());
        line.lock().lost = Some(LineLost::Connecting(device.to_owned()));
        let stop = Arc::new(AtomicBool::new(false));
        let (l, halt, path) = (line.clone(), stop.clone(), device.to_owned());
        let thread = std::thread::Builder::new()
            .name("serial-io".into())
            .spawn(move || io_loop(&path, baud, &l, &halt))
            .ok();
        SerialBackend {
            line,
            stop,
            thread,
            seq: 0,
            buf: Box::new([0; 1024]),
        }
    }

    /// Blocks until the board has answered the handshake, or `timeout` passes.
    pub fn wait_connected(&self, timeout: Duration) -> bool {
        let deadline = Instant::now() + timeout;
        while Instant::now() < deadline {
            if self.line.lock().connected() {
                return true;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        false
    }
}

impl Drop for SerialBackend {
    fn drop(&mut self) {
        // Tell the board to stop before going away (best effort). The flag is set
        // under the lock, so that the I/O thread, which looks at it under the lock
        // before it waits, is either told or already waiting for the notification.
        self.seq = self.seq.wrapping_add(1);
        {
            let mut s = self.line.lock();
            send(&mut s, &HostMessage::Stop { seq: self.seq });
            self.stop.store(true, Ordering::SeqCst);
        }
        self.line.changed.notify_all();
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}

fn send(s: &mut Shared, message: &HostMessage) -> bool {
    let mut frame = [0u8; MAX_FRAME];
    let Ok(bytes) = encode_frame(message, &mut frame) else {
        return false;
    };
    let Some(writer) = s.writer.as_mut() else {
        return false;
    };
    let written = writer.write_all(bytes).is_ok();
    if written {
        s.frames_sent += 1;
    }
    written
}

fn io_loop(path: &Path, baud: u32, line: &Line, stop: &AtomicBool) {
    let mut backoff = BACKOFF_MIN;
    while !stop.load(Ordering::SeqCst) {
        match connect(path, baud, line, stop) {
            Ok(true) => {
                // The control thread reads the line now; sleep until it is lost.
                let mut s = line.lock();
                while s.connected() && !stop.load(Ordering::SeqCst) {
                    s = line
                        .changed
                        .wait_timeout(s, IDLE_CHECK)
                        .map_or_else(|poisoned| poisoned.into_inner().0, |(s, _)| s);
                }
                if let Some(reason) = s.lost.as_ref().filter(|_| !s.connected()) {
                    warn!(device = %path.display(), "motor board lost: {reason}");
                }
                backoff = BACKOFF_MIN;
            }
            Ok(false) => return,
            Err(reason) => line.lock().lose(reason),
        }
        if stop.load(Ordering::SeqCst) {
            return;
        }
        rest(line, stop, backoff);
        backoff = (backoff * 2).min(BACKOFF_MAX);
    }
}

/// Waits `pause` before the next try, or until the backend is let go: a drop (the
/// agent's exit) must not wait out a backoff of up to [`BACKOFF_MAX`].
fn rest(line: &Line, stop: &AtomicBool, pause: Duration) {
    let s = line.lock();
    // Poisoned or not, the wait is over; the guard goes back at once.
    drop(
        line.changed
            .wait_timeout_while(s, pause, |_| !stop.load(Ordering::SeqCst)),
    );
}

/// Opens the line and shakes hands; on `Ok(true)` the line is handed to the control
/// thread, `Ok(false)` when asked to stop first.
fn connect(path: &Path, baud: u32, line: &Line, stop: &AtomicBool) -> Result<bool, LineLost> {
    let configure = |what| {
        move |e: serialport::Error| LineLost::Configure {
            what,
            path: path.to_owned(),
            reason: e.to_string(),
        }
    };
    let mut port = serialport::new(path.to_string_lossy(), baud)
        .timeout(HANDSHAKE_READ_TIMEOUT)
        .open()
        .map_err(|e| LineLost::Open {
            path: path.to_owned(),
            reason: super::serial_device::open_failure(&e),
        })?;
    let writer = port.try_clone().map_err(configure("share"))?;
    {
        let mut s = line.lock();
        s.writer = Some(writer);
        send(
            &mut s,
            &HostMessage::Hello {
                protocol_version: SERIAL_PROTOCOL_VERSION,
            },
        );
    }
    let mut decoder = FrameDecoder::default();
    let mut buf = [0u8; 1024];
    let hello_sent = Instant::now();
    let mut bytes_heard = 0;
    while !stop.load(Ordering::SeqCst) {
        if hello_sent.elapsed() > HANDSHAKE_TIMEOUT {
            return Err(LineLost::NoAnswer {
                path: path.to_owned(),
                baud,
                heard: Heard::of(bytes_heard, decoder.stats().frames),
            });
        }
        let n = match port.read(&mut buf) {
            Ok(0) => return Err(LineLost::Closed),
            Ok(n) => n,
            Err(e) if e.kind() == ErrorKind::TimedOut || e.kind() == ErrorKind::WouldBlock => {
                continue
            }
            Err(e) => return Err(LineLost::Read(e.to_string())),
        };
        bytes_heard += n;
        let mut acked = false;
        let mut refused = false;
        decoder.feed(&buf[..n], |message: BoardMessage| match message {
            BoardMessage::HelloAck { .. } => acked = true,
            // Samples read with the handshake (before its answer, or with it) are
            // dropped: the control thread's reads start on the line handed over.
            BoardMessage::Sample { .. } => {}
            // Any other fault is the last session's: the motor is stopped already.
            BoardMessage::Fault { code } => refused |= code == FaultCode::VersionMismatch,
        });
        if refused {
            return Err(LineLost::Refused(FaultCode::VersionMismatch));
        }
        let mut s = line.lock();
        s.decoder = decoder.stats();
        if acked {
            // Reads from the control thread must not wait: a poll of zero timeout.
            port.set_timeout(Duration::ZERO)
                .map_err(configure("set the timeout of"))?;
            s.link = Some(Link {
                reader: port,
                decoder,
                last_sample: Instant::now(),
            });
            s.lost = None;
            info!(device = %path.display(), "motor board connected");
            return Ok(true);
        }
    }
    Ok(false)
}

/// A board's fault in words a person understands.
fn fault_reason(code: FaultCode) -> String {
    match code {
        FaultCode::WatchdogExpired => {
            "the board stopped the motor: no drive command came within its time-to-live".into()
        }
        FaultCode::VersionMismatch => {
            format!("the board does not speak serial protocol version {SERIAL_PROTOCOL_VERSION}")
        }
        FaultCode::MotorDriver => {
            "the board's motor driver reported a fault (overcurrent or overtemperature)".into()
        }
    }
}

/// Reads what the line holds now into `out`, without waiting: `Ok` with the last fault
/// the board reported meanwhile, if any; `Err` says why the line is lost.
fn drain(
    link: &mut Link,
    buf: &mut [u8],
    out: &mut Vec<SensorSample>,
) -> Result<Option<FaultCode>, LineLost> {
    let first = out.len();
    let mut fault = None;
    for _ in 0..READS_PER_TICK {
        let n = match link.reader.read(buf) {
            Ok(0) => return Err(LineLost::Closed),
            Ok(n) => n,
            Err(e) if e.kind() == ErrorKind::TimedOut || e.kind() == ErrorKind::WouldBlock => break,
            Err(e) => return Err(LineLost::Read(e.to_string())),
        };
        link.decoder
            .feed(&buf[..n], |message: BoardMessage| match message {
                BoardMessage::Sample { sample, .. } => out.push(sample),
                BoardMessage::HelloAck { .. } => {}
                BoardMessage::Fault { code } => fault = Some(code),
            });
    }
    // A board that reports the impossible is not to be controlled on: drop the line
    // and start afresh, as for a lost board.
    if let Some(bad) = out[first..].iter().find_map(|s| s.check().err()) {
        out.truncate(first);
        return Err(LineLost::Implausible(bad));
    }
    if out.len() > first {
        link.last_sample = Instant::now();
    } else if link.last_sample.elapsed() > SILENCE_LIMIT {
        return Err(LineLost::Silent {
            ms: link.last_sample.elapsed().as_millis(),
        });
    }
    Ok(fault)
}

impl Backend for SerialBackend {
    fn kind(&self) -> BackendKind {
        BackendKind::Serial
    }

    fn apply(&mut self, command: &ActuatorCommand) -> Result<(), BackendError> {
        self.seq = self.seq.wrapping_add(1);
        let ttl_ms = COMMAND_TTL.as_millis() as u16;
        let message = HostMessage::Drive {
            seq: self.seq,
            ttl_ms,
            command: *command,
        };
        let mut s = self.line.lock();
        if send(&mut s, &message) {
            Ok(())
        } else {
            Err(disconnected(&s))
        }
    }

    fn read(&mut self, _now: Duration, out: &mut Vec<SensorSample>) -> Result<(), BackendError> {
        let mut s = self.line.lock();
        if let Some(link) = s.link.as_mut() {
            let drained = drain(link, &mut self.buf[..], out);
            s.decoder = link.decoder.stats();
            match drained {
                // The board stopped the motor by itself: the controller stops too and
                // says why; the line stays up.
                Ok(Some(code)) => return Err(BackendError::Fault(fault_reason(code))),
                Ok(None) => {}
                Err(reason) => {
                    s.lose(reason);
                    self.line.changed.notify_all();
                }
            }
        }
        if s.connected() {
            Ok(())
        } else {
            Err(disconnected(&s))
        }
    }

    fn health(&self) -> Health {
        let s = self.line.lock();
        Health {
            connected: s.connected(),
            fault: s.lost.as_ref().map(LineLost::to_string),
            frames_received: s.decoder.frames,
            frames_sent: s.frames_sent,
            crc_errors: s.decoder.crc_errors,
            resyncs: s.decoder.resyncs,
        }
    }
}

fn disconnected(s: &Shared) -> BackendError {
    BackendError::Disconnected(s.lost.clone().unwrap_or(LineLost::NotConnected))
}
