//! The maintenance console end to end: `pickcell twin` serves the arm and
//! the cameras, `pickcell run --hold --console PTY` controls the cell, and
//! the test is the technician at the other end of a pty pair: it asks the
//! status, is refused a resume before logging in, logs in (the PIN echoed
//! as stars), resumes, pauses (at the next safe point), resumes again, and
//! gets a bad command answered with an error that names it.
use std::io::{BufRead, BufReader};
use std::os::fd::OwnedFd;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use rustix::event::{PollFd, PollFlags, Timespec};
use rustix::pty::OpenptFlags;

const PICKCELL: &str = env!("CARGO_BIN_EXE_pickcell");
/// Start-up of a debug build (model load, first homing) can be slow on a
/// loaded machine.
const START: Duration = Duration::from_secs(120);
const ANSWER: Duration = Duration::from_secs(20);

/// A child process killed (SIGKILL) if the test ends without stopping it.
struct Process(Option<Child>);

impl Process {
    /// SIGTERM, then the exit status.
    fn stop(&mut self) -> std::process::ExitStatus {
        let mut child = self.0.take().expect("a running process");
        let pid = rustix::process::Pid::from_child(&child);
        let _ = rustix::process::kill_process(pid, rustix::process::Signal::TERM);
        let deadline = Instant::now() + Duration::from_secs(60);
        while Instant::now() < deadline {
            if let Some(status) = child.try_wait().expect("wait") {
                return status;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let _ = child.kill();
        let _ = child.wait();
        panic!("pid {pid:?} did not stop on SIGTERM within 60 s");
    }
}

impl Drop for Process {
    fn drop(&mut self) {
        if let Some(mut child) = self.0.take() {
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}

/// The technician's end of the console's pty.
struct Terminal {
    master: OwnedFd,
    /// Everything read so far, and how much of it `expect` has consumed.
    seen: String,
    consumed: usize,
    log: PathBuf,
}

impl Terminal {
    /// A pty pair in raw mode; returns the terminal and the console's path.
    fn open(log: PathBuf) -> (Terminal, PathBuf) {
        let master =
            rustix::pty::openpt(OpenptFlags::RDWR | OpenptFlags::NOCTTY | OpenptFlags::CLOEXEC)
                .expect("openpt");
        rustix::pty::grantpt(&master).expect("grantpt");
        rustix::pty::unlockpt(&master).expect("unlockpt");
        let slave = rustix::pty::ptsname(&master, Vec::new()).expect("ptsname");
        let path = PathBuf::from(slave.to_string_lossy().into_owned());
        let terminal = Terminal {
            master,
            seen: String::new(),
            consumed: 0,
            log,
        };
        (terminal, path)
    }

    fn send(&mut self, line: &str) {
        let bytes = format!("{line}\r");
        rustix::io::write(&self.master, bytes.as_bytes()).expect("write to the console");
    }

    /// Reads until `needle` appears after what was consumed; returns the
    /// text up to and including it, and consumes it.
    fn expect(&mut self, needle: &str, timeout: Duration) -> String {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(at) = self.seen[self.consumed..].find(needle) {
                let end = self.consumed + at + needle.len();
                let text = self.seen[self.consumed..end].to_owned();
                self.consumed = end;
                return text;
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                panic!(
                    "no {needle:?} on the console within {timeout:?}; after {:?} it said {:?}\n\
                     pickcell run's log:\n{}",
                    &self.seen[..self.consumed],
                    &self.seen[self.consumed..],
                    tail(&self.log)
                );
            }
            let mut fds = [PollFd::new(&self.master, PollFlags::IN)];
            let wait = left.min(Duration::from_millis(100));
            let ts = Timespec {
                tv_sec: 0,
                tv_nsec: wait.as_nanos() as _,
            };
            if matches!(rustix::event::poll(&mut fds, Some(&ts)), Ok(n) if n > 0) {
                let mut buf = [0u8; 1024];
                // EIO until the console has opened its end.
                if let Ok(n) = rustix::io::read(&self.master, &mut buf) {
                    self.seen.push_str(&String::from_utf8_lossy(&buf[..n]));
                } else {
                    std::thread::sleep(wait);
                }
            }
        }
    }

    /// Sends `status` until its state line starts with `state`.
    fn wait_for_state(&mut self, state: &str, timeout: Duration) -> String {
        let deadline = Instant::now() + timeout;
        loop {
            self.send("status");
            let mut text = self.expect("production log:", ANSWER);
            text.push_str(&self.expect("\r\n", ANSWER));
            if text.contains(&format!("state: {state}")) {
                return text;
            }
            assert!(
                Instant::now() < deadline,
                "the cell did not reach {state} within {timeout:?}; last status: {text:?}"
            );
            std::thread::sleep(Duration::from_millis(300));
        }
    }
}

fn tail(path: &Path) -> String {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let lines: Vec<&str> = text.lines().collect();
    lines[lines.len().saturating_sub(40)..].join("\n")
}

/// The controller's configuration for the twin's cell (as
/// hil-tests/systemd/run-in-pid1.sh writes it): the twin's tray, the
/// suction cup, the twin's calibration, budgets a debug build meets.
fn write_config(dir: &Path, link: &Path, service: &str) -> PathBuf {
    let model = Path::new(env!("CARGO_MANIFEST_DIR")).join("models/segment.onnx");
    let text = format!(
        r#"[arm]
serial = "{link}"
end_effector = "suction"

[calibration]
file = "{dir}/calib.toml"

[service]
state_dir = "{dir}/state"

[ipc]
service = "{service}"

[segment]
model = "{model}"

[place]
x_mm = 200.0
y_mm = -120.0
z_mm = -30.0

[budgets]
stereo_ms = 5000
segment_ms = 5000
cycle_ms = 12000
"#,
        link = link.display(),
        dir = dir.display(),
        model = model.display(),
    );
    let path = dir.join("pickcell.toml");
    std::fs::write(&path, text).expect("write the config");
    path
}

#[test]
fn a_technician_logs_in_asks_status_pauses_and_resumes() {
    let dir = std::env::temp_dir().join(format!("pickcell-console-e2e-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("scratch dir");
    let link = dir.join("dobot");
    let service = format!("pickcell-test/console-{}", std::process::id());
    let scene = Path::new(env!("CARGO_MANIFEST_DIR")).join("config/scenes/ref-10mm.toml");

    let mut twin = Command::new(PICKCELL)
        .arg("twin")
        .arg("--serial-link")
        .arg(&link)
        .arg("--scene")
        .arg(&scene)
        .args([
            "--speed",
            "10",
            "--tool",
            "suction-cup",
            "--frames",
            &service,
        ])
        .arg("--calib-out")
        .arg(dir.join("calib.toml"))
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("spawn pickcell twin");
    let mut line = String::new();
    BufReader::new(twin.stdout.take().expect("twin stdout"))
        .read_line(&mut line)
        .expect("the twin prints its link");
    assert_eq!(line.trim(), link.display().to_string());
    let mut twin = Process(Some(twin));

    let log = dir.join("run.log");
    let (mut term, console) = Terminal::open(log.clone());
    let config = write_config(&dir, &link, &service);
    let output = std::fs::File::create(&log).expect("run log");
    let mut run = Process(Some(
        Command::new(PICKCELL)
            .arg("run")
            .arg("--config")
            .arg(&config)
            .arg("--hold")
            .arg("--console")
            .arg(&console)
            .stdout(output.try_clone().expect("log fd"))
            .stderr(output)
            .spawn()
            .expect("spawn pickcell run"),
    ));

    term.expect("pickcell> ", START);
    // Homed and held (--hold): Paused until the technician resumes.
    let status = term.wait_for_state("Paused", START);
    assert!(status.contains("this run: 0 picked"), "{status}");

    term.send("resume");
    term.expect("error: log in first: login PIN", ANSWER);
    term.send("login 2468");
    let echoed = term.expect("ok: logged in", ANSWER);
    assert!(
        echoed.contains("login ****"),
        "the PIN is echoed as stars: {echoed:?}"
    );
    assert!(
        !echoed.contains("2468"),
        "the PIN is never echoed: {echoed:?}"
    );

    term.send("resume");
    term.expect("ok: resuming\r\n", ANSWER);
    let state = term.expect("\r\n", ANSWER);
    assert_eq!(state.trim_end(), "state: Capture", "picking");

    // A pause during a pick waits for its safe point (parked).
    term.send("pause");
    term.expect("ok: pausing at the next safe point\r\n", ANSWER);
    let state = term.expect("\r\n", ANSWER);
    assert!(
        state.starts_with("state: Paused") || state.contains("(pausing at the next safe point)"),
        "{state:?}"
    );
    term.wait_for_state("Paused", START);

    term.send("resume");
    term.expect("ok: resuming\r\n", ANSWER);
    let state = term.expect("\r\n", ANSWER);
    assert!(
        ["state: Capture", "state: Verify"].contains(&state.trim_end()),
        "picking again: {state:?}"
    );

    term.send("hmoe");
    term.expect(
        "error: column 1: \"hmoe\": unknown command (try \"help\")",
        ANSWER,
    );

    let status = run.stop();
    assert!(
        status.success(),
        "pickcell run exited with {status}\n{}",
        tail(&log)
    );
    twin.stop();
    let _ = std::fs::remove_dir_all(&dir);
}
