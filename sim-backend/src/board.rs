//! A serial motor board emulated on the simulator, in real time, speaking the serial
//! protocol (docs/serial-protocol.md) on a pseudo-terminal or a serial device, with the
//! board's time-to-live watchdog and fault injection. `vibrosim board` runs it; tests run
//! it in process. This is the one part of the crate that does I/O (Unix only).
//!
//! What the board does is reported through the receiver [`BoardControl::new`] returns
//! (and printed by `vibrosim board` as JSON lines).

use crate::sensors::NoiseSource;
use crate::sim::{SimConfig, Simulator};
use proto::frame::{encode_frame, FrameDecoder, MAX_FRAME};
use proto::serial::{BoardMessage, FaultCode, HostMessage, SERIAL_PROTOCOL_VERSION};
use std::fs::File;
use std::io::{ErrorKind, Read, Write};
use std::os::fd::{AsRawFd, OwnedFd};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc, Mutex};
use std::time::{Duration, Instant};

/// Why the board cannot start or go on.
#[derive(Debug, thiserror::Error)]
pub enum BoardError {
    #[error("cannot {action} {}: {source}", path.display())]
    Io {
        action: &'static str,
        path: PathBuf,
        source: std::io::Error,
    },
    /// A terminal call the board makes on its device failed.
    #[error("cannot {what}: {source}")]
    Terminal {
        what: &'static str,
        source: nix::Error,
    },
    #[error("{} exists and is not a pseudo-terminal link; give --pty a new path", .0.display())]
    NotAPtyLink(PathBuf),
    #[error(transparent)]
    Robot(#[from] robot_model::params::ParamError),
}

fn terminal(what: &'static str) -> impl Fn(nix::Error) -> BoardError {
    move |source| BoardError::Terminal { what, source }
}

fn io_at<'a>(
    action: &'static str,
    path: &'a Path,
) -> impl FnOnce(std::io::Error) -> BoardError + 'a {
    move |source| BoardError::Io {
        action,
        path: path.to_owned(),
        source,
    }
}

/// The board's sample period (500 Hz).
const PERIOD: Duration = Duration::from_millis(2);
/// How long a disconnect injected by `--disconnect-rate` lasts.
const UNPLUGGED_FOR: Duration = Duration::from_secs(1);
/// How long a stall injected by `--stall-rate` lasts.
const STALLED_FOR: Duration = Duration::from_millis(300);

/// Fault injection, as probabilities (per frame for drop/corrupt, per second for
/// stall/disconnect).
#[derive(Debug, Clone, Copy, Default)]
pub struct Faults {
    pub drop_rate: f64,
    pub corrupt_rate: f64,
    pub stall_rate: f64,
    pub disconnect_rate: f64,
    /// Motor-driver trips (overcurrent) per second while the motor runs: the board
    /// stops the motor and says `Fault{MotorDriver}`; the next `Drive` may run it again.
    pub driver_fault_rate: f64,
    pub seed: u64,
}

/// Where the board talks.
#[derive(Debug, Clone)]
pub enum Port {
    /// Create a pseudo-terminal and link its device to this path.
    Pty(PathBuf),
    /// Open an existing serial device.
    Device(PathBuf),
}

/// One open connection: the file the board reads and writes, plus what must stay
/// open with it.
struct Link {
    file: File,
    _slave: Option<OwnedFd>,
    /// A pseudo-terminal's link and the device it names: taken away with the device
    /// (at the end, and while unplugged, as a USB device's node goes), for the system
    /// gives the device's number to the next terminal opened, which a link left behind
    /// would lead an agent to.
    pty_link: Option<(PathBuf, PathBuf)>,
}

impl Drop for Link {
    fn drop(&mut self) {
        if let Some((link, device)) = &self.pty_link {
            // Only while it is still ours: another board may have taken the path over.
            if std::fs::read_link(link).is_ok_and(|target| &target == device) {
                let _ = std::fs::remove_file(link);
            }
        }
    }
}

/// Something the board did, with a detail for people.
#[derive(Debug, Clone, PartialEq)]
pub struct BoardEvent {
    pub at: Instant,
    /// `ready`, `hello`, `motor_running`, `motor_stopped`, `watchdog`, `disconnected`,
    /// `reconnected`, `stalled`.
    pub kind: &'static str,
    pub detail: String,
}

/// Steers a running board from another thread.
#[derive(Debug)]
pub struct BoardControl {
    stop: Arc<AtomicBool>,
    unplug: AtomicBool,
    /// Send samples whose stroke and idler readings are NaN (CRC-valid frames).
    send_nan: AtomicBool,
    events: Mutex<Option<mpsc::Sender<BoardEvent>>>,
}

impl BoardControl {
    /// A control and the receiver of the board's events.
    pub fn new() -> (BoardControl, mpsc::Receiver<BoardEvent>) {
        let (tx, rx) = mpsc::channel();
        (
            BoardControl {
                stop: Arc::new(AtomicBool::new(false)),
                unplug: AtomicBool::new(false),
                send_nan: AtomicBool::new(false),
                events: Mutex::new(Some(tx)),
            },
            rx,
        )
    }

    /// Ends `run`.
    pub fn stop(&self) {
        self.stop.store(true, Ordering::SeqCst);
    }

    /// The flag [`BoardControl::stop`] sets, for a signal handler to set instead
    /// (`signal_hook::flag::register`): `run` then ends as if stopped, its link taken away.
    pub fn stop_flag(&self) -> Arc<AtomicBool> {
        self.stop.clone()
    }

    /// Unplugs the board for a second (as `--disconnect-rate` does at random).
    pub fn unplug(&self) {
        self.unplug.store(true, Ordering::SeqCst);
    }

    /// From now on (`true`) or no longer, every sample reads NaN for the stroke and the
    /// idler velocity, in well-formed frames: a broken sensor, not a noisy line.
    pub fn send_nan(&self, on: bool) {
        self.send_nan.store(on, Ordering::SeqCst);
    }

    fn report(&self, kind: &'static str, detail: impl Into<String>) {
        let events = self.events.lock().unwrap_or_else(|p| p.into_inner());
        if let Some(tx) = events.as_ref() {
            let _ = tx.send(BoardEvent {
                at: Instant::now(),
                kind,
                detail: detail.into(),
            });
        }
    }
}

fn set_nonblocking(fd: &impl AsRawFd) -> Result<(), BoardError> {
    use nix::fcntl::{fcntl, FcntlArg, OFlag};
    let blocking = terminal("make the device non-blocking");
    let flags = fcntl(fd.as_raw_fd(), FcntlArg::F_GETFL).map_err(&blocking)?;
    let flags = OFlag::from_bits_truncate(flags) | OFlag::O_NONBLOCK;
    fcntl(fd.as_raw_fd(), FcntlArg::F_SETFL(flags)).map_err(&blocking)?;
    Ok(())
}

fn open(port: &Port) -> Result<Link, BoardError> {
    match port {
        Port::Device(path) => {
            let file = std::fs::OpenOptions::new()
                .read(true)
                .write(true)
                .open(path)
                .map_err(io_at("open", path))?;
            make_raw(&file)?;
            set_nonblocking(&file)?;
            Ok(Link {
                file,
                _slave: None,
                pty_link: None,
            })
        }
        Port::Pty(link_path) => {
            let pty =
                nix::pty::openpty(None, None).map_err(terminal("create a pseudo-terminal"))?;
            make_raw(&pty.slave)?;
            let device =
                nix::unistd::ttyname(&pty.slave).map_err(terminal("name the pseudo-terminal"))?;
            relink(&device, link_path)?;
            let link = Link {
                file: File::from(pty.master),
                _slave: Some(pty.slave),
                pty_link: Some((link_path.clone(), device)),
            };
            set_nonblocking(&link.file)?;
            Ok(link)
        }
    }
}

/// Raw mode: bytes pass unchanged, no echo, no line discipline.
fn make_raw(fd: &impl std::os::fd::AsFd) -> Result<(), BoardError> {
    use nix::sys::termios::{cfmakeraw, tcgetattr, tcsetattr, SetArg};
    let mut termios = tcgetattr(fd).map_err(terminal("read terminal settings"))?;
    cfmakeraw(&mut termios);
    tcsetattr(fd, SetArg::TCSANOW, &termios).map_err(terminal("set raw mode"))
}

/// Whether the board may put its pseudo-terminal's link at `link`: nothing is there, or a
/// link to a pseudo-terminal (one a board made before). Anything else is the user's and
/// is never deleted.
pub fn check_pty_link(link: &Path) -> Result<(), BoardError> {
    let Ok(meta) = link.symlink_metadata() else {
        return Ok(());
    };
    let ours = meta.file_type().is_symlink()
        && std::fs::read_link(link).is_ok_and(|target| target.starts_with("/dev/pts"));
    if ours {
        Ok(())
    } else {
        Err(BoardError::NotAPtyLink(link.to_owned()))
    }
}

fn relink(device: &Path, link: &Path) -> Result<(), BoardError> {
    check_pty_link(link)?;
    if link.symlink_metadata().is_ok() {
        std::fs::remove_file(link).map_err(io_at("replace", link))?;
    }
    std::os::unix::fs::symlink(device, link).map_err(io_at("link", link))
}

/// Runs the board until `control.stop()` (or the process ends).
pub fn run(
    port: &Port,
    config: SimConfig,
    faults: Faults,
    control: &BoardControl,
) -> Result<(), BoardError> {
    let mut sim = Simulator::new(config)?;
    let mut noise = NoiseSource::new(faults.seed);
    let mut chance = |p: f64| {
        let draw = (noise.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
        p > 0.0 && draw < p
    };
    let mut link = Some(open(port)?);
    control.report("ready", format!("{port:?}"));
    let mut decoder = FrameDecoder::default();
    let mut frame = [0u8; MAX_FRAME];
    let mut input = [0u8; 512];
    let mut sample_seq: u32 = 0;
    let mut command_seq: u32 = 0;
    let mut command_expires: Option<Instant> = None;
    let mut unplugged_until: Option<Instant> = None;
    let mut stalled_until: Option<Instant> = None;
    let mut next = Instant::now();
    while !control.stop.load(Ordering::SeqCst) {
        next += PERIOD;
        if let Some(wait) = next.checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        }
        let now = Instant::now();
        let per_tick = PERIOD.as_secs_f64();

        // Unplugging: the device goes away for a while, then comes back (for a pty:
        // a new one, relinked at the same path).
        if let Some(until) = unplugged_until {
            if now >= until {
                unplugged_until = None;
                link = Some(open(port)?);
                decoder = FrameDecoder::default();
                control.report("reconnected", "");
            }
        } else if control.unplug.swap(false, Ordering::SeqCst)
            || chance(faults.disconnect_rate * per_tick)
        {
            link = None;
            unplugged_until = Some(now + UNPLUGGED_FOR);
            control.report("disconnected", "");
        }
        if stalled_until.is_none() && chance(faults.stall_rate * per_tick) {
            stalled_until = Some(now + STALLED_FOR);
            control.report("stalled", "");
        }
        if stalled_until.is_some_and(|until| now >= until) {
            stalled_until = None;
        }

        let mut replies: Vec<BoardMessage> = Vec::new();
        if let Some(l) = link.as_mut() {
            loop {
                match l.file.read(&mut input) {
                    Ok(0) => break,
                    Ok(n) => decoder.feed(&input[..n], |message: HostMessage| match message {
                        HostMessage::Hello { protocol_version } => {
                            if protocol_version == SERIAL_PROTOCOL_VERSION {
                                replies.push(BoardMessage::HelloAck {
                                    protocol_version: SERIAL_PROTOCOL_VERSION,
                                    sample_rate_hz: 500,
                                });
                                control.report("hello", "");
                            } else {
                                replies.push(BoardMessage::Fault {
                                    code: FaultCode::VersionMismatch,
                                });
                            }
                        }
                        HostMessage::Drive {
                            seq,
                            ttl_ms,
                            command,
                        } => {
                            command_seq = seq;
                            let was_running = sim.rotor_setpoint_hz() > 0.0;
                            sim.apply(&command);
                            command_expires = Some(now + Duration::from_millis(u64::from(ttl_ms)));
                            if !was_running && sim.rotor_setpoint_hz() > 0.0 {
                                control.report(
                                    "motor_running",
                                    format!("{:.2} Hz", sim.rotor_setpoint_hz()),
                                );
                            }
                        }
                        HostMessage::Stop { seq } => {
                            command_seq = seq;
                            sim.set_rotor_speed_hz(0.0);
                            command_expires = None;
                            control.report("motor_stopped", "stop command");
                        }
                    }),
                    // Nobody on the other side yet, or nothing to read.
                    Err(e)
                        if e.kind() == ErrorKind::WouldBlock
                            || e.kind() == ErrorKind::Interrupted =>
                    {
                        break
                    }
                    Err(_) => break,
                }
            }
        }

        // The watchdog: a command lives only for its time-to-live.
        if command_expires.is_some_and(|expires| now >= expires) {
            command_expires = None;
            if sim.rotor_setpoint_hz() > 0.0 {
                sim.set_rotor_speed_hz(0.0);
                replies.push(BoardMessage::Fault {
                    code: FaultCode::WatchdogExpired,
                });
                control.report(
                    "watchdog",
                    "no valid command within its time-to-live: motor stopped",
                );
            }
        }

        if sim.rotor_setpoint_hz() > 0.0 && chance(faults.driver_fault_rate * per_tick) {
            sim.set_rotor_speed_hz(0.0);
            command_expires = None;
            replies.push(BoardMessage::Fault {
                code: FaultCode::MotorDriver,
            });
            control.report("driver_fault", "the motor driver tripped: motor stopped");
        }

        sim.advance(per_tick);
        let mut sample = sim.sample();
        if control.send_nan.load(Ordering::SeqCst) {
            sample.stroke_m = f32::NAN;
            sample.idler_velocity_m_s = f32::NAN;
        }
        replies.push(BoardMessage::Sample {
            seq: sample_seq,
            command_seq,
            sample,
        });
        sample_seq = sample_seq.wrapping_add(1);

        let Some(l) = link.as_mut() else { continue };
        if stalled_until.is_some() {
            continue;
        }
        for reply in &replies {
            if chance(faults.drop_rate) {
                continue;
            }
            let Ok(bytes) = encode_frame(reply, &mut frame) else {
                continue;
            };
            let mut bytes = bytes.to_vec();
            if chance(faults.corrupt_rate) {
                let bit = (noise_index(sample_seq, bytes.len() * 8)) as usize;
                bytes[bit / 8] ^= 1 << (bit % 8);
            }
            // A full buffer (nobody reading) drops the frame rather than stalling.
            let _ = l.file.write(&bytes);
        }
    }
    control.report("motor_stopped", "board shut down");
    Ok(())
}

/// A cheap varying bit index for corruption.
fn noise_index(seed: u32, bits: usize) -> u32 {
    (seed.wrapping_mul(2_654_435_761) >> 7) % bits.max(1) as u32
}
