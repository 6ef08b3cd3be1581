//! The serial backend against the emulated motor board, over a real pseudo-terminal.

use proto::{AckResult, CommandKind, Direction, EventKind, Mode};
use robot_agent::backend::{Backend, SerialBackend, SimBackend};
use robot_agent::control::{Controller, ControllerConfig};
use sim_backend::board::{self, BoardControl, BoardEvent, Faults, Port};
use sim_backend::{SimConfig, Simulator};
use std::path::PathBuf;
use std::sync::mpsc::Receiver;
use std::sync::Arc;
use std::time::{Duration, Instant};
use vibrobot_tests::agent::Station;
use vibrobot_tests::free_port;

struct Board {
    path: PathBuf,
    control: Arc<BoardControl>,
    events: Receiver<BoardEvent>,
    thread: Option<std::thread::JoinHandle<Result<(), board::BoardError>>>,
}

impl Board {
    fn start(name: &str, faults: Faults) -> Board {
        let path = std::env::temp_dir().join(format!("vibrobot-{name}-{}.pty", std::process::id()));
        let (control, events) = BoardControl::new();
        let control = Arc::new(control);
        let (c, p) = (control.clone(), path.clone());
        let thread =
            std::thread::spawn(move || board::run(&Port::Pty(p), SimConfig::default(), faults, &c));
        let board = Board {
            path,
            control,
            events,
            thread: Some(thread),
        };
        board.wait_for("ready", Duration::from_secs(5));
        board
    }

    /// Waits for the board to report `kind`; returns when it happened.
    fn wait_for(&self, kind: &str, timeout: Duration) -> Instant {
        let deadline = Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.events.recv_timeout(left) {
                Ok(event) if event.kind == kind => return event.at,
                Ok(_) => {}
                Err(_) => panic!("board never reported {kind}"),
            }
        }
    }
}

impl Board {
    /// A controller on this board told to drive at `speed`, and when it was told.
    fn driving(&self, speed: f64) -> (Controller, Instant) {
        let mut controller = self.connected_controller();
        let start = Instant::now();
        controller.command(&drive(speed)).unwrap();
        (controller, start)
    }

    /// A controller on a serial backend to this board, past the handshake.
    fn connected_controller(&self) -> Controller {
        let backend = SerialBackend::open(&self.path, 921_600);
        assert!(
            backend.wait_connected(Duration::from_secs(5)),
            "no handshake"
        );
        controller(Box::new(backend))
    }
}

impl Drop for Board {
    fn drop(&mut self) {
        self.control.stop();
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
        let _ = std::fs::remove_file(&self.path);
    }
}

fn controller(backend: Box<dyn Backend>) -> Controller {
    let config = SimConfig::default();
    Controller::new(
        backend,
        ControllerConfig::for_robot(&config.robot, &config.motor, &config.sensors),
    )
}

/// Ticks `controller` in real time for `seconds`; returns its events.
fn run_real_time(controller: &mut Controller, start: Instant, seconds: f64) -> Vec<proto::Event> {
    let mut events = Vec::new();
    let until = Instant::now() + Duration::from_secs_f64(seconds);
    while Instant::now() < until {
        std::thread::sleep(Duration::from_millis(10));
        controller.tick(start.elapsed());
        events.extend(controller.drain_events());
    }
    events
}

fn drive(speed: f64) -> CommandKind {
    CommandKind::Drive {
        direction: Direction::Forward,
        speed,
    }
}

#[test]
fn over_the_serial_link_the_robot_drives_like_the_in_process_simulator() {
    // Reference: the same controller on the in-process simulator, virtual clock.
    let mut reference = controller(Box::new(SimBackend::new(
        Simulator::new(SimConfig::default()).unwrap(),
    )));
    reference.command(&drive(0.8)).unwrap();
    let tick = Duration::from_millis(10);
    let mut now = Duration::ZERO;
    let mut odometry_at = |c: &mut Controller, until: f64| {
        while now.as_secs_f64() < until {
            now += tick;
            c.tick(now);
        }
        c.state(0).odometry_m
    };
    let start_odo = odometry_at(&mut reference, 8.0);
    let expected = (odometry_at(&mut reference, 12.0) - start_odo) / 4.0;

    let board = Board::start("drive", Faults::default());
    let (mut serial, start) = board.driving(0.8);
    run_real_time(&mut serial, start, 8.0);
    let odo0 = serial.state(0).odometry_m;
    run_real_time(&mut serial, start, 4.0);
    let speed = (serial.state(0).odometry_m - odo0) / 4.0;
    eprintln!("serial {speed:.4} m/s, in process {expected:.4} m/s");
    assert!(
        (speed - expected).abs() < 0.1 * expected,
        "serial {speed:.4} vs in-process {expected:.4} m/s"
    );
    let state = serial.state(0);
    assert_eq!(state.backend, proto::BackendKind::Serial);
    assert!(state.link_frames > 5000, "{}", state.link_frames);
    assert_eq!(state.link_crc_errors, 0);
}

#[test]
fn an_unplugged_board_faults_within_300_ms_and_comes_back() {
    let board = Board::start("unplug", Faults::default());
    let (mut c, start) = board.driving(0.6);
    run_real_time(&mut c, start, 1.0);
    assert_ne!(c.mode(), Mode::Fault);
    board.control.unplug();
    let unplugged = board.wait_for("disconnected", Duration::from_secs(2));
    let mut faulted = None;
    while unplugged.elapsed() < Duration::from_secs(1) && faulted.is_none() {
        std::thread::sleep(Duration::from_millis(5));
        c.tick(start.elapsed());
        if c.drain_events().iter().any(|e| e.kind == EventKind::Fault) {
            faulted = Some(unplugged.elapsed());
        }
    }
    let faulted = faulted.expect("no fault event");
    eprintln!("fault event {} ms after the unplug", faulted.as_millis());
    assert!(
        faulted <= Duration::from_millis(300),
        "{} ms",
        faulted.as_millis()
    );
    assert_eq!(c.mode(), Mode::Fault);
    assert_eq!(c.drive_hz(), 0.0);
    // The board returns after a second; the backend reconnects by itself, stopped.
    let events = run_real_time(&mut c, start, 4.0);
    assert!(
        events.iter().any(|e| e.kind == EventKind::BackendRestored),
        "{events:?}"
    );
    assert_eq!(c.mode(), Mode::Idle);
    c.command(&drive(0.6)).unwrap();
    run_real_time(&mut c, start, 1.0);
    assert!(c.drive_hz() > 3.0, "drives again after reconnecting");
}

/// A board that stops sending (a stall: the line stays open, nothing arrives) is a
/// fault once no sample came for the silence limit, and the robot drives again after.
#[test]
fn a_board_that_falls_silent_faults_within_300_ms_and_comes_back() {
    let faults = Faults {
        stall_rate: 1.0,
        seed: 3,
        ..Faults::default()
    };
    let board = Board::start("stall", faults);
    let (mut c, start) = board.driving(0.6);
    let deadline = Instant::now() + Duration::from_secs(20);
    let (mut stalled_at, mut silent_at) = (None, None);
    while Instant::now() < deadline && silent_at.is_none() {
        std::thread::sleep(Duration::from_millis(10));
        c.tick(start.elapsed());
        while let Ok(event) = board.events.try_recv() {
            if event.kind == "stalled" {
                stalled_at.get_or_insert(event.at);
            }
        }
        let events = c.drain_events();
        if let Some(fault) = events.iter().find(|e| e.kind == EventKind::Fault) {
            assert!(fault.message.contains("no sample for"), "{}", fault.message);
            silent_at = Some(Instant::now());
        }
    }
    let stalled_at = stalled_at.expect("the board never stalled");
    let silent_at = silent_at.expect("no fault for a silent board");
    let after = silent_at.saturating_duration_since(stalled_at);
    eprintln!("fault {} ms after the stall", after.as_millis());
    assert!(
        after <= Duration::from_millis(300),
        "{} ms",
        after.as_millis()
    );
    let events = run_real_time(&mut c, start, 2.0);
    assert!(
        events.iter().any(|e| e.kind == EventKind::BackendRestored),
        "{events:?}"
    );
}

/// An agent that lets go of its board (a clean exit, a restart) tells it to stop first,
/// rather than leaving the motor to run out its command's time-to-live.
#[test]
fn a_backend_let_go_stops_the_motor_at_once_not_by_the_boards_watchdog() {
    let board = Board::start("let-go", Faults::default());
    let (mut c, start) = board.driving(0.6);
    run_real_time(&mut c, start, 1.0);
    board.wait_for("motor_running", Duration::from_secs(1));
    drop(c);
    let deadline = Instant::now() + Duration::from_secs(3);
    let stopped = loop {
        let left = deadline.saturating_duration_since(Instant::now());
        match board.events.recv_timeout(left) {
            Ok(event) if event.kind == "motor_stopped" || event.kind == "watchdog" => break event,
            Ok(_) => {}
            Err(_) => panic!("the board's motor never stopped"),
        }
    };
    assert_eq!(
        (stopped.kind, stopped.detail.as_str()),
        ("motor_stopped", "stop command"),
        "{stopped:?}"
    );
}

#[test]
fn a_device_that_is_not_there_never_connects_and_says_why() {
    let path = std::env::temp_dir().join(format!("vibrobot-absent-{}.pty", std::process::id()));
    let backend = SerialBackend::open(&path, 921_600);
    assert!(!backend.wait_connected(Duration::from_millis(200)));
    let deadline = Instant::now() + Duration::from_secs(5);
    let health = loop {
        let health = backend.health();
        if health.fault.is_some() || Instant::now() > deadline {
            break health;
        }
        std::thread::sleep(Duration::from_millis(10));
    };
    assert!(!health.connected);
    let fault = health.fault.expect("a reason");
    assert!(fault.contains(&path.display().to_string()), "{fault}");
}

/// Letting go of a backend whose board is absent returns at once, wherever its
/// reconnection's backoff is (the agent's Ctrl-C waited out up to 2 s of it). After
/// 3.5 s of failed opens it is in its longest pause (2 s, from 3.1 s).
#[test]
fn a_backend_whose_board_is_absent_is_let_go_at_once_not_after_its_backoff() {
    let path = std::env::temp_dir().join(format!("vibrobot-gone-{}.pty", std::process::id()));
    let backend = SerialBackend::open(&path, 921_600);
    std::thread::sleep(Duration::from_millis(3500));
    assert!(!backend.health().connected);
    let letting_go = Instant::now();
    drop(backend);
    let took = letting_go.elapsed();
    assert!(
        took < Duration::from_millis(750),
        "letting go took {took:?}, the rest of a reconnection's backoff"
    );
}

/// A device on `--device` that is not the board (say a GPS speaking NMEA, or a port
/// with nothing behind it), under a controller for 1.5 s, long enough for the host to
/// try twice: what its fault events say of it, and how many Hellos the device heard.
/// It never answers.
fn not_a_board(chatter: Vec<u8>) -> (Vec<String>, usize) {
    use proto::frame::FrameDecoder;
    use proto::serial::HostMessage;
    use serialport::SerialPort;
    use std::io::{Read, Write};
    let (mut device, host_end) = serialport::TTYPort::pair().expect("a pseudo-terminal");
    let path = host_end.name().expect("the pty's name");
    let backend = SerialBackend::open(std::path::Path::new(&path), 921_600);
    let stop = Arc::new(std::sync::atomic::AtomicBool::new(false));
    let device_stop = stop.clone();
    let device = std::thread::spawn(move || {
        device
            .set_timeout(Duration::from_millis(20))
            .expect("a read timeout");
        let mut decoder = FrameDecoder::default();
        let mut hellos = 0;
        while !device_stop.load(std::sync::atomic::Ordering::SeqCst) {
            let mut buf = [0u8; 256];
            if let Ok(n) = device.read(&mut buf) {
                decoder.feed(&buf[..n], |message: HostMessage| {
                    hellos += usize::from(matches!(message, HostMessage::Hello { .. }));
                });
            }
            if !chatter.is_empty() {
                device.write_all(&chatter).expect("written");
            }
        }
        hellos
    });
    let mut robot = controller(Box::new(backend));
    let events = run_real_time(&mut robot, Instant::now(), 1.5);
    assert_eq!(robot.state(0).mode, Mode::Fault);
    drop(robot);
    stop.store(true, std::sync::atomic::Ordering::SeqCst);
    let hellos = device.join().expect("the device thread");
    let unanswered: Vec<String> = events
        .into_iter()
        .filter(|e| e.kind == EventKind::Fault && e.message.contains("did not answer Hello"))
        .map(|e| e.message)
        .collect();
    for message in &unanswered {
        assert!(message.contains(&path), "{message}");
    }
    (unanswered, hellos)
}

#[test]
fn a_device_that_is_not_the_board_is_told_from_one_that_is_silent() {
    // Once each, however many attempts: a message that changed with every attempt
    // would raise a fault event (and page someone) each time.
    let once = |(faults, hellos): (Vec<String>, usize)| {
        assert!(
            hellos >= 2,
            "the host said Hello {hellos} times: it must try again"
        );
        assert_eq!(faults.len(), 1, "{faults:?}");
        faults[0].clone()
    };
    let nmea = b"$GPGGA,123519,4807.038,N,01131.000,E,1,08,0.9*47\r\n".to_vec();
    let fault = once(not_a_board(nmea));
    assert!(
        fault.contains("none of them a board's frame") && fault.contains("921600 baud"),
        "{fault}"
    );
    let fault = once(not_a_board(Vec::new()));
    assert!(fault.contains("nothing came back"), "{fault}");
    // A board that streams samples but never answers Hello (firmware of another
    // protocol): frames, but no answer.
    let mut frame = [0u8; proto::frame::MAX_FRAME];
    let sample = proto::serial::BoardMessage::Sample {
        seq: 1,
        command_seq: 0,
        sample: proto::SensorSample::default(),
    };
    let sample = proto::frame::encode_frame(&sample, &mut frame).expect("a frame");
    let fault = once(not_a_board(sample.to_vec()));
    assert!(
        fault.contains("sends frames but no answer") && fault.contains("protocol version"),
        "{fault}"
    );
}

/// A board that stopped the motor by itself (here its watchdog: the host went quiet for
/// longer than a command lives) says so with a `Fault` frame; the robot must not drive
/// on as if nothing had happened. Before, the frame was dropped and the next drive
/// command restarted the motor unannounced.
#[test]
fn a_fault_the_board_reports_stops_the_robot_with_the_boards_reason() {
    let board = Board::start("board-fault", Faults::default());
    let (mut c, start) = board.driving(0.6);
    let events = run_real_time(&mut c, start, 1.0);
    assert!(
        !events.iter().any(|e| e.kind == EventKind::Fault),
        "{events:?}"
    );
    // The host stalls for three times a command's 100 ms life: the board stops the motor.
    std::thread::sleep(Duration::from_millis(300));
    board.wait_for("watchdog", Duration::from_secs(1));
    let events = run_real_time(&mut c, start, 0.5);
    let fault = events
        .iter()
        .find(|e| e.kind == EventKind::Fault)
        .unwrap_or_else(|| panic!("no fault event: {events:?}"));
    assert!(fault.message.contains("time-to-live"), "{}", fault.message);
    // Stopped, and it stays stopped until the operator drives again.
    assert_eq!(c.drive_hz(), 0.0);
    assert_eq!(c.state(0).speed_setpoint, 0.0);
    run_real_time(&mut c, start, 0.5);
    assert_eq!(c.drive_hz(), 0.0, "a board fault never resumes by itself");
    c.command(&drive(0.6)).unwrap();
    run_real_time(&mut c, start, 1.0);
    assert!(c.drive_hz() > 3.0, "drives again when told to");
}

/// A board whose motor driver trips (overcurrent) stops the motor and says
/// `Fault{MotorDriver}`: the robot stops with that reason and stays stopped until told
/// to drive again. (The board emulator could not trip before: this fault was untested.)
#[test]
fn a_motor_driver_trip_stops_the_robot_saying_so_until_the_next_command() {
    let faults = Faults {
        driver_fault_rate: 2.0,
        seed: 3,
        ..Faults::default()
    };
    let board = Board::start("board-driver", faults);
    let (mut c, start) = board.driving(0.6);
    let mut events = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(8);
    while !events
        .iter()
        .any(|e: &proto::Event| e.kind == EventKind::Fault)
    {
        assert!(
            Instant::now() < deadline,
            "the driver never tripped: {events:?}"
        );
        events.extend(run_real_time(&mut c, start, 0.1));
    }
    board.wait_for("driver_fault", Duration::from_secs(1));
    let fault = events.iter().find(|e| e.kind == EventKind::Fault).unwrap();
    assert!(fault.message.contains("motor driver"), "{}", fault.message);
    run_real_time(&mut c, start, 0.5);
    assert_eq!(c.drive_hz(), 0.0, "a driver trip never resumes by itself");
    assert_eq!(c.state(0).speed_setpoint, 0.0);
    // Told again, it spins up (until the driver trips again).
    c.command(&drive(0.6)).unwrap();
    let mut highest: f64 = 0.0;
    for _ in 0..30 {
        run_real_time(&mut c, start, 0.01);
        highest = highest.max(c.drive_hz());
    }
    assert!(highest > 0.5, "did not drive again: {highest} Hz");
}

/// A board that does not speak our protocol says so (`Fault{VersionMismatch}` in answer
/// to `Hello`); the backend's fault must say that, not that the board never answered.
#[test]
fn a_board_refusing_the_protocol_version_is_named_as_such() {
    use proto::frame::{encode_frame, FrameDecoder, MAX_FRAME};
    use proto::serial::{BoardMessage, FaultCode, HostMessage};
    use serialport::SerialPort;
    use std::io::{Read, Write};
    let (mut board, host_end) = serialport::TTYPort::pair().expect("a pseudo-terminal");
    let path = host_end.name().expect("the pty's name");
    let backend = SerialBackend::open(std::path::Path::new(&path), 921_600);
    // Wait for the host's Hello, then refuse it.
    board
        .set_timeout(Duration::from_millis(100))
        .expect("a read timeout");
    let mut decoder = FrameDecoder::default();
    let mut greeted = false;
    let deadline = Instant::now() + Duration::from_secs(5);
    while !greeted && Instant::now() < deadline {
        let mut buf = [0u8; 256];
        if let Ok(n) = board.read(&mut buf) {
            decoder.feed(&buf[..n], |message: HostMessage| {
                greeted |= matches!(message, HostMessage::Hello { .. });
            });
        }
    }
    assert!(greeted, "the host never said Hello");
    let mut frame = [0u8; MAX_FRAME];
    let refusal = BoardMessage::Fault {
        code: FaultCode::VersionMismatch,
    };
    board
        .write_all(encode_frame(&refusal, &mut frame).expect("a frame"))
        .expect("written");
    let deadline = Instant::now() + Duration::from_secs(2);
    let mut fault = None;
    while Instant::now() < deadline {
        fault = backend.health().fault;
        if fault
            .as_deref()
            .is_some_and(|f| !f.starts_with("connecting"))
        {
            break;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    let fault = fault.expect("a fault");
    assert!(fault.contains("protocol version 1"), "{fault}");
    assert!(!backend.health().connected);
}

/// CRC-valid samples full of NaN are a fault, not readings: nothing of them reaches the
/// filters, and once the board reads true again the robot drives as before.
#[test]
fn a_board_sending_nan_faults_and_a_healthy_board_drives_again() {
    let board = Board::start("nan", Faults::default());
    let (mut c, start) = board.driving(0.8);
    run_real_time(&mut c, start, 4.0);
    let learnt = c.state(0).natural_freq_hz;
    assert!(learnt > 5.0, "no resonance found in 4 s: {learnt} Hz");
    let before_fault_m = c.state(0).position_m;
    board.control.send_nan(true);
    let events = run_real_time(&mut c, start, 0.5);
    let fault = events
        .iter()
        .find(|e| e.kind == EventKind::Fault)
        .expect("no fault event for NaN readings");
    assert!(fault.message.contains("impossible"), "{}", fault.message);
    assert_eq!(c.mode(), Mode::Fault);
    assert_eq!(c.drive_hz(), 0.0);
    // A fault refuses a drive, but never a stop, nor a drive at speed 0, which every
    // client sends as a stop.
    let refused = c.command(&drive(0.8)).unwrap_err();
    assert_eq!(refused.code(), proto::Refusal::Fault, "{refused}");
    c.command(&CommandKind::Stop).unwrap();
    c.command(&drive(0.0)).unwrap();
    assert_eq!(c.mode(), Mode::Fault);
    board.control.send_nan(false);
    let events = run_real_time(&mut c, start, 3.0);
    assert!(
        events.iter().any(|e| e.kind == EventKind::BackendRestored),
        "{events:?}"
    );
    let state = c.state(0);
    assert!(state.chassis_velocity_m_s.is_finite(), "{state:?}");
    assert!(state.odometry_m.is_finite(), "{state:?}");
    // Nothing learnt before the fault is trusted after it: the resonance is found again.
    // Where the robot is, it keeps (its goals and fence count from there).
    assert_eq!(state.natural_freq_hz, 0.0, "{state:?}");
    assert!(
        state.position_m >= before_fault_m && before_fault_m > 0.2,
        "at {} m after the fault, {before_fault_m} m before",
        state.position_m
    );
    c.command(&drive(0.8)).unwrap();
    let odometry = c.state(0).odometry_m;
    run_real_time(&mut c, start, 8.0);
    let state = c.state(0);
    assert!(
        state.odometry_m - odometry > 0.5,
        "after the fault the robot advanced only {} m",
        state.odometry_m - odometry
    );
    assert!(
        matches!(state.mode, Mode::Tracking | Mode::Identifying),
        "{state:?}"
    );
}

#[test]
fn a_noisy_line_is_counted_and_survived() {
    let faults = Faults {
        drop_rate: 0.05,
        corrupt_rate: 0.05,
        seed: 7,
        ..Faults::default()
    };
    let board = Board::start("noisy", faults);
    let (mut c, start) = board.driving(0.8);
    let events = run_real_time(&mut c, start, 3.0);
    assert!(
        !events.iter().any(|e| e.kind == EventKind::Fault),
        "{events:?}"
    );
    let state = c.state(0);
    assert!(state.link_crc_errors > 20, "{state:?}");
    assert!(state.link_resyncs >= state.link_crc_errors);
    assert!(
        state.drive_freq_hz > 10.0 && state.odometry_m > 0.1,
        "{state:?}"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_killed_agent_leaves_the_board_to_stop_the_motor_within_its_ttl() {
    let board = Board::start("kill", Faults::default());
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let mut agent = std::process::Command::new(vibrobot_tests::bins::path("robot-agent"))
        .args(["--id", "k1", "--backend", "serial", "--device"])
        .arg(&board.path)
        .args([
            "--namespace",
            "t-kill",
            "--listen",
            &endpoint,
            "--no-multicast-scouting",
        ])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    board.wait_for("hello", Duration::from_secs(10));
    let mut station = Station::connect_to(&endpoint, "t-kill", "gs").await;
    assert_eq!(
        station.command_when_ready("k1", drive(0.8)).await.result,
        AckResult::Accepted
    );
    board.wait_for("motor_running", Duration::from_secs(5));
    tokio::time::sleep(Duration::from_millis(500)).await;
    let killed = Instant::now();
    assert!(std::process::Command::new("kill")
        .args(["-KILL", &agent.id().to_string()])
        .status()
        .unwrap()
        .success());
    let stopped = board.wait_for("watchdog", Duration::from_secs(2));
    let after = stopped.duration_since(killed);
    eprintln!(
        "board stopped the motor {} ms after SIGKILL (TTL 100 ms)",
        after.as_millis()
    );
    assert!(
        after <= Duration::from_millis(150),
        "{} ms",
        after.as_millis()
    );
    let _ = agent.wait();
}
