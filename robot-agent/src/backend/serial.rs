//! The serial motor board as a backend (docs/serial-protocol.md).
//!
//! An I/O thread owns the connection: it opens the device, says `Hello`, waits for
//! `HelloAck`, then decodes samples until the line fails or falls silent, and reopens
//! it with backoff. The control thread only queues commands and drains samples, so a
//! lost board never blocks the control loop; the controller sees the loss as a fault.

use super::{Backend, BackendError, BackendKind, Health};
use proto::frame::{encode_frame, DecoderStats, FrameDecoder, MAX_FRAME};
use proto::serial::{BoardMessage, HostMessage, SERIAL_PROTOCOL_VERSION};
use proto::{ActuatorCommand, SensorSample};
use std::collections::VecDeque;
use std::io::{ErrorKind, Read, Write};
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};
use tracing::{info, warn};

/// A drive command lives this long on the board unless renewed.
pub const COMMAND_TTL: Duration = Duration::from_millis(100);
/// No sample for this long means the board is lost.
pub const SILENCE_LIMIT: Duration = Duration::from_millis(150);
const HANDSHAKE_TIMEOUT: Duration = Duration::from_millis(500);
const BACKOFF_MIN: Duration = Duration::from_millis(100);
const BACKOFF_MAX: Duration = Duration::from_secs(2);
/// Samples kept while the controller is not reading (10 s at 500 Hz).
const QUEUE_LIMIT: usize = 5000;

#[derive(Default)]
struct Shared {
    samples: VecDeque<SensorSample>,
    writer: Option<Box<dyn serialport::SerialPort>>,
    connected: bool,
    /// Why the board is not connected, for the fault event.
    lost: Option<String>,
    decoder: DecoderStats,
    frames_sent: u64,
    last_fault: Option<proto::serial::FaultCode>,
}

fn lock(shared: &Mutex<Shared>) -> MutexGuard<'_, Shared> {
    shared
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner())
}

/// A motor board on a serial line.
pub struct SerialBackend {
    shared: Arc<Mutex<Shared>>,
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
    seq: u32,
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
        let shared = Arc::new(Mutex::new(Shared {
            lost: Some(format!("connecting to {}", device.display())),
            ..Shared::default()
        }));
        let stop = Arc::new(AtomicBool::new(false));
        let (s, halt, path) = (shared.clone(), stop.clone(), device.to_owned());
        let thread = std::thread::Builder::new()
            .name("serial-io".into())
            .spawn(move || io_loop(&path, baud, &s, &halt))
            .ok();
        SerialBackend {
            shared,
            stop,
            thread,
            seq: 0,
        }
    }

    /// Blocks until the board has answered the handshake, or `timeout` passes.
    pub fn wait_connected(&self, timeout: Duration) -> bool {
        let deadline = Instant::now() + timeout;
        while Instant::now() < deadline {
            if lock(&self.shared).connected {
                return true;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        false
    }
}

impl Drop for SerialBackend {
    fn drop(&mut self) {
        // Tell the board to stop before going away (best effort).
        self.seq = self.seq.wrapping_add(1);
        send(&self.shared, &HostMessage::Stop { seq: self.seq });
        self.stop.store(true, Ordering::SeqCst);
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}

fn send(shared: &Mutex<Shared>, message: &HostMessage) -> bool {
    let mut frame = [0u8; MAX_FRAME];
    let Ok(bytes) = encode_frame(message, &mut frame) else {
        return false;
    };
    let mut s = lock(shared);
    let Some(writer) = s.writer.as_mut() else {
        return false;
    };
    let written = writer.write_all(bytes).is_ok();
    if written {
        s.frames_sent += 1;
    }
    written
}

fn io_loop(path: &Path, baud: u32, shared: &Arc<Mutex<Shared>>, stop: &AtomicBool) {
    let mut backoff = BACKOFF_MIN;
    while !stop.load(Ordering::SeqCst) {
        match serve_connection(path, baud, shared, stop) {
            Ok(()) => return,
            Err(reason) => {
                let mut s = lock(shared);
                if s.connected {
                    warn!(device = %path.display(), "motor board lost: {reason}");
                    backoff = BACKOFF_MIN;
                }
                s.connected = false;
                s.writer = None;
                s.lost = Some(reason);
            }
        }
        std::thread::sleep(backoff);
        backoff = (backoff * 2).min(BACKOFF_MAX);
    }
}

/// One connection, from open to failure. `Ok` only when asked to stop.
fn serve_connection(
    path: &Path,
    baud: u32,
    shared: &Mutex<Shared>,
    stop: &AtomicBool,
) -> Result<(), String> {
    let mut port = serialport::new(path.to_string_lossy(), baud)
        .timeout(Duration::from_millis(5))
        .open()
        .map_err(|e| format!("cannot open {}: {e}", path.display()))?;
    let writer = port
        .try_clone()
        .map_err(|e| format!("cannot share {}: {e}", path.display()))?;
    lock(shared).writer = Some(writer);
    let mut decoder = FrameDecoder::default();
    let mut buf = [0u8; 1024];
    let hello_sent = Instant::now();
    send(
        shared,
        &HostMessage::Hello {
            protocol_version: SERIAL_PROTOCOL_VERSION,
        },
    );
    let mut greeted = false;
    let mut last_sample = Instant::now();
    while !stop.load(Ordering::SeqCst) {
        match port.read(&mut buf) {
            Ok(0) => return Err("the device closed".into()),
            Ok(n) => {
                let mut samples = Vec::new();
                let mut acked = false;
                let mut fault = None;
                decoder.feed(&buf[..n], |message: BoardMessage| match message {
                    BoardMessage::HelloAck { .. } => acked = true,
                    // Samples before the handshake's answer are stale: ignored.
                    BoardMessage::Sample { sample, .. } if greeted || acked => samples.push(sample),
                    BoardMessage::Sample { .. } => {}
                    BoardMessage::Fault { code } => fault = Some(code),
                });
                // A board that reports the impossible is not to be controlled on: drop
                // the line and start afresh, as for a lost board.
                if let Some(bad) = samples.iter().find_map(|s| s.check().err()) {
                    return Err(format!("the board sent an {bad}"));
                }
                let mut s = lock(shared);
                s.decoder = decoder.stats();
                if acked && !greeted {
                    greeted = true;
                    s.connected = true;
                    s.lost = None;
                    last_sample = Instant::now();
                    info!(device = %path.display(), "motor board connected");
                }
                if fault.is_some() {
                    s.last_fault = fault;
                }
                if greeted && !samples.is_empty() {
                    last_sample = Instant::now();
                    s.samples.extend(samples);
                    let excess = s.samples.len().saturating_sub(QUEUE_LIMIT);
                    s.samples.drain(..excess);
                }
            }
            Err(e) if e.kind() == ErrorKind::TimedOut || e.kind() == ErrorKind::WouldBlock => {}
            Err(e) => return Err(format!("read failed: {e}")),
        }
        if !greeted && hello_sent.elapsed() > HANDSHAKE_TIMEOUT {
            return Err("the board did not answer Hello".into());
        }
        if greeted && last_sample.elapsed() > SILENCE_LIMIT {
            return Err(format!(
                "no sample for {} ms",
                last_sample.elapsed().as_millis()
            ));
        }
    }
    Ok(())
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
        if send(&self.shared, &message) {
            Ok(())
        } else {
            Err(self.lost())
        }
    }

    fn read(&mut self, _now: Duration, out: &mut Vec<SensorSample>) -> Result<(), BackendError> {
        let mut s = lock(&self.shared);
        out.extend(s.samples.drain(..));
        if s.connected {
            Ok(())
        } else {
            Err(BackendError::Disconnected(
                s.lost.clone().unwrap_or_else(|| "not connected".into()),
            ))
        }
    }

    fn health(&self) -> Health {
        let s = lock(&self.shared);
        Health {
            connected: s.connected,
            fault: s.lost.clone(),
            frames_received: s.decoder.frames,
            frames_sent: s.frames_sent,
            crc_errors: s.decoder.crc_errors,
            resyncs: s.decoder.resyncs,
        }
    }
}

impl SerialBackend {
    fn lost(&self) -> BackendError {
        BackendError::Disconnected(
            lock(&self.shared)
                .lost
                .clone()
                .unwrap_or_else(|| "not connected".into()),
        )
    }
}
