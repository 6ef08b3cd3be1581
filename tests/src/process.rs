//! Child processes the tests start: waiting for them to listen, running an installer to
//! its end, and never leaving one.

use std::time::{Duration, Instant};

/// `N` distinct free loopback ports: all held at once, so the kernel cannot hand out one
/// twice.
#[allow(clippy::unwrap_used)]
pub fn free_ports<const N: usize>() -> [u16; N] {
    let listeners = [(); N].map(|()| std::net::TcpListener::bind("127.0.0.1:0").unwrap());
    listeners.map(|l| l.local_addr().unwrap().port())
}

/// Waits (20 s at most) until `child` listens on loopback `port`; if it exits first,
/// returns what it said on stderr.
#[allow(clippy::unwrap_used)]
pub fn wait_for_child_port(child: &mut std::process::Child, port: u16) -> Result<(), String> {
    let deadline = Instant::now() + Duration::from_secs(20);
    while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
        if let Some(status) = child.try_wait().unwrap() {
            let mut stderr = String::new();
            if let Some(mut pipe) = child.stderr.take() {
                std::io::Read::read_to_string(&mut pipe, &mut stderr).unwrap();
            }
            return Err(format!("exited ({status}) before listening: {stderr}"));
        }
        assert!(Instant::now() < deadline, "never listened on {port}");
        std::thread::sleep(Duration::from_millis(50));
    }
    Ok(())
}

/// Kills the child when the test ends, however it ends.
#[derive(Debug)]
pub struct Reaped(pub std::process::Child);

impl Reaped {
    /// Sends the program SIGTERM, as systemd's stop does.
    #[allow(clippy::unwrap_used)]
    pub fn terminate(&self) {
        let status = std::process::Command::new("kill")
            .args(["-TERM", &self.0.id().to_string()])
            .status()
            .unwrap();
        assert!(status.success(), "kill -TERM {}: {status}", self.0.id());
    }

    /// SIGTERM, and the program exits 0.
    #[allow(clippy::unwrap_used)]
    pub fn stops_cleanly(mut self) {
        self.terminate();
        let exit = self.0.wait().unwrap();
        assert!(exit.success(), "{exit}");
    }
}

impl Drop for Reaped {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Runs `command` to its end, as `Command::output` does, but kills it after `limit`: a
/// program that should have refused its input and instead started must fail the test,
/// not hang it.
pub fn output_within(command: &mut std::process::Command, limit: Duration) -> std::process::Output {
    output_and_peak_kib(command, limit).0
}

/// Runs `command` to its end within `limit`, killing it then (and failing the test), and
/// gives what it wrote and the peak of its own resident set (KiB): its `VmHWM`, read
/// every 2 ms while it runs. (`getrusage` of the children is the peak of every child
/// the test program reaped, the other tests' stations and robots too.)
#[allow(clippy::unwrap_used)]
pub fn output_and_peak_kib(
    command: &mut std::process::Command,
    limit: Duration,
) -> (std::process::Output, u64) {
    use std::io::Read;
    use std::process::Stdio;
    let mut child = command
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Drained as it runs: a full pipe would hold the child up.
    let drain = |mut pipe: Box<dyn Read + Send>| {
        std::thread::spawn(move || {
            let mut bytes = Vec::new();
            let _ = pipe.read_to_end(&mut bytes);
            bytes
        })
    };
    let stdout = drain(Box::new(child.stdout.take().unwrap()));
    let stderr = drain(Box::new(child.stderr.take().unwrap()));
    let status_file = format!("/proc/{}/status", child.id());
    let deadline = Instant::now() + limit;
    let mut peak = 0;
    let status = loop {
        if let Ok(text) = std::fs::read_to_string(&status_file) {
            let hwm = text
                .lines()
                .find_map(|l| l.strip_prefix("VmHWM:"))
                .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok());
            peak = peak.max(hwm.unwrap_or(0));
        }
        if let Some(status) = child.try_wait().unwrap() {
            break status;
        }
        if Instant::now() >= deadline {
            let _ = child.kill();
            let _ = child.wait();
            let stderr = stderr.join().unwrap();
            panic!(
                "still running after {limit:?} ({command:?}): {}",
                String::from_utf8_lossy(&stderr)
            );
        }
        std::thread::sleep(Duration::from_millis(2));
    };
    let output = std::process::Output {
        status,
        stdout: stdout.join().unwrap(),
        stderr: stderr.join().unwrap(),
    };
    (output, peak)
}

/// The lines a child writes to stderr, as they come (its stderr must be piped).
#[allow(clippy::unwrap_used)]
pub fn stderr_lines(child: &mut std::process::Child) -> std::sync::mpsc::Receiver<String> {
    use std::io::BufRead;
    let stderr = std::io::BufReader::new(child.stderr.take().unwrap());
    let (lines_tx, lines) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for line in stderr.lines().map_while(Result::ok) {
            if lines_tx.send(line).is_err() {
                break;
            }
        }
    });
    lines
}

/// The first line from `lines` that holds `text`, within `limit`; or, as the error,
/// every line that came before.
pub fn line_with(
    lines: &std::sync::mpsc::Receiver<String>,
    text: &str,
    limit: Duration,
) -> Result<String, String> {
    let deadline = Instant::now() + limit;
    let mut seen = Vec::new();
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        match lines.recv_timeout(left) {
            Ok(line) if line.contains(text) => return Ok(line),
            Ok(line) => seen.push(line),
            Err(_) => {
                return Err(format!(
                    "no {text:?} within {limit:?}; saw:\n{}",
                    seen.join("\n")
                ))
            }
        }
    }
}

/// Runs `command` to its end, panicking with `what` and everything it printed unless it
/// succeeds (an installer that cannot reach its registry must fail the test, not skip it).
pub fn run_checked(command: &mut std::process::Command, what: &str) {
    let output = command
        .output()
        .unwrap_or_else(|e| panic!("{what}: cannot start {command:?}: {e}"));
    assert!(
        output.status.success(),
        "{what} failed ({}):\n{}\n{}",
        output.status,
        String::from_utf8_lossy(&output.stdout),
        String::from_utf8_lossy(&output.stderr)
    );
}
