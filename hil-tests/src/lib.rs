//! End-to-end tests live in `tests/`; this library holds their shared
//! helpers: start `pickcell twin` as a child process, talk to it over its
//! pty like any serial client, and read its event log.

use std::io::{BufRead, BufReader, Read, Write};
use std::os::fd::AsFd;
use std::os::unix::fs::OpenOptionsExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use firmware_protocol::{Command as Cmd, Decoder, Event, OwnedFrame, Reply, Request};
use serde_json::Value;

/// The `pickcell` binary of this build: next to the test executable's
/// `deps/` folder, so any profile or target dir works. `PICKCELL_BIN`
/// overrides it.
pub fn pickcell_bin() -> PathBuf {
    if let Some(path) = std::env::var_os("PICKCELL_BIN") {
        return PathBuf::from(path);
    }
    let exe = std::env::current_exe().expect("test executable path");
    let dir = exe
        .parent()
        .and_then(Path::parent)
        .expect("target/<profile>/deps");
    let bin = dir.join("pickcell");
    assert!(
        bin.exists(),
        "{} not found: hil-tests run the real binary. Build it first with \
         `cargo build --workspace` (or run `cargo test --workspace`), or set PICKCELL_BIN.",
        bin.display()
    );
    bin
}

/// A scratch folder removed on drop.
pub struct Scratch(PathBuf);

impl Scratch {
    pub fn new(name: &str) -> Scratch {
        static NEXT: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);
        let n = NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let dir =
            std::env::temp_dir().join(format!("pickcell-hil-{name}-{}-{n}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("scratch dir");
        Scratch(dir)
    }

    pub fn path(&self) -> &Path {
        &self.0
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// A running `pickcell twin`, stopped with SIGTERM on drop.
pub struct Twin {
    child: Child,
    pub link: PathBuf,
    pub events: PathBuf,
    pub scratch: Scratch,
}

impl Twin {
    /// Starts the twin with `args` (besides --serial-link and --events) and
    /// waits until it prints its link path.
    pub fn start(args: &[&str]) -> Twin {
        Twin::start_with_scene(None, args)
    }

    /// As [`Twin::start`], with a scene file written from `scene`.
    pub fn start_with_scene(scene: Option<&str>, args: &[&str]) -> Twin {
        let scratch = Scratch::new("twin");
        let link = scratch.path().join("dobot");
        let events = scratch.path().join("events.jsonl");
        let mut command = Command::new(pickcell_bin());
        command
            .arg("twin")
            .arg("--serial-link")
            .arg(&link)
            .arg("--events")
            .arg(&events)
            .args(args);
        if let Some(text) = scene {
            let path = scratch.path().join("scene.toml");
            std::fs::write(&path, text).expect("write scene");
            command.arg("--scene").arg(path);
        }
        let mut child = command
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("spawn pickcell twin");
        let mut line = String::new();
        BufReader::new(child.stdout.take().expect("stdout"))
            .read_line(&mut line)
            .expect("read twin stdout");
        assert_eq!(
            line.trim(),
            link.display().to_string(),
            "the twin prints its link path"
        );
        Twin {
            child,
            link,
            events,
            scratch,
        }
    }

    pub fn open(&self) -> Port {
        Port::open(&self.link)
    }

    /// Stops the twin and returns its event log.
    pub fn stop(mut self) -> Vec<Value> {
        self.terminate();
        read_events(&self.events)
    }

    /// The event log so far.
    pub fn events_so_far(&self) -> Vec<Value> {
        read_events(&self.events)
    }

    fn terminate(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            let pid = rustix::process::Pid::from_child(&self.child);
            let _ = rustix::process::kill_process(pid, rustix::process::Signal::TERM);
            let deadline = Instant::now() + Duration::from_secs(10);
            while Instant::now() < deadline {
                if let Ok(Some(status)) = self.child.try_wait() {
                    assert!(status.success(), "pickcell twin exited with {status}");
                    return;
                }
                std::thread::sleep(Duration::from_millis(10));
            }
            let _ = self.child.kill();
            panic!("pickcell twin did not stop on SIGTERM");
        }
    }
}

impl Drop for Twin {
    fn drop(&mut self) {
        if !std::thread::panicking() {
            self.terminate();
        } else {
            let _ = self.child.kill();
        }
        let _ = self.child.wait();
    }
}

pub fn read_events(path: &Path) -> Vec<Value> {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    text.lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("bad event line {l:?}: {e}")))
        .collect()
}

/// Events named `name`.
pub fn named<'a>(events: &'a [Value], name: &str) -> Vec<&'a Value> {
    events.iter().filter(|e| e["event"] == name).collect()
}

/// A serial client on the pty, as a driver would be: raw 8N1, its own
/// framing with the protocol crate's decoder.
pub struct Port {
    file: std::fs::File,
    decoder: Decoder,
    /// Frames decoded but not yet asked for.
    frames: std::collections::VecDeque<OwnedFrame>,
}

impl Port {
    pub fn open(path: &Path) -> Port {
        Port::try_open(path).unwrap_or_else(|e| panic!("open {}: {e}", path.display()))
    }

    /// Opens and sets raw mode; the error of the open (EBUSY on a port in
    /// exclusive mode) or of the termios calls.
    pub fn try_open(path: &Path) -> std::io::Result<Port> {
        let file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .custom_flags(rustix::fs::OFlags::NOCTTY.bits() as i32)
            .open(path)?;
        let mut termios = rustix::termios::tcgetattr(file.as_fd())?;
        termios.make_raw();
        rustix::termios::tcsetattr(
            file.as_fd(),
            rustix::termios::OptionalActions::Now,
            &termios,
        )?;
        Ok(Port {
            file,
            decoder: Decoder::new(),
            frames: Default::default(),
        })
    }

    /// Puts the tty in exclusive mode (TIOCEXCL), as serialport's
    /// `exclusive(true)` does at open: further opens fail with EBUSY,
    /// except for root (CAP_SYS_ADMIN).
    pub fn set_exclusive(&self) {
        rustix::termios::ioctl_tiocexcl(&self.file).expect("TIOCEXCL");
    }

    /// Whether the tty is in exclusive mode (TIOCGEXCL): what tells a stale
    /// exclusivity even to root, whose opens it does not refuse.
    pub fn is_exclusive(&self) -> bool {
        const TIOCGEXCL: rustix::ioctl::Opcode =
            rustix::ioctl::opcode::read::<std::ffi::c_int>(b'T', 0x40);
        // SAFETY: TIOCGEXCL is _IOR('T', 0x40, int): the kernel writes one
        // int, which is what the getter holds.
        let exclusive = unsafe {
            rustix::ioctl::ioctl(
                &self.file,
                rustix::ioctl::Getter::<TIOCGEXCL, std::ffi::c_int>::new(),
            )
        }
        .expect("TIOCGEXCL");
        exclusive != 0
    }

    pub fn write(&mut self, bytes: &[u8]) {
        self.file.write_all(bytes).expect("write to the pty");
    }

    /// Raw bytes that arrive within `timeout`.
    pub fn read_for(&mut self, timeout: Duration) -> Vec<u8> {
        let deadline = Instant::now() + timeout;
        let mut out = Vec::new();
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() || !self.wait_readable(left) {
                return out;
            }
            let mut buf = [0u8; 256];
            match self.file.read(&mut buf) {
                Ok(0) | Err(_) => return out,
                Ok(n) => out.extend_from_slice(&buf[..n]),
            }
        }
    }

    fn wait_readable(&self, timeout: Duration) -> bool {
        use rustix::event::{PollFd, PollFlags, Timespec};
        let mut fds = [PollFd::new(&self.file, PollFlags::IN)];
        let ts = Timespec {
            tv_sec: timeout.as_secs() as _,
            tv_nsec: timeout.subsec_nanos() as _,
        };
        matches!(rustix::event::poll(&mut fds, Some(&ts)), Ok(n) if n > 0)
    }

    /// The next complete frame within `timeout`.
    pub fn read_frame(&mut self, timeout: Duration) -> Option<OwnedFrame> {
        let deadline = Instant::now() + timeout;
        while self.frames.is_empty() {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() || !self.wait_readable(left) {
                return None;
            }
            let mut buf = [0u8; 256];
            let n = self.file.read(&mut buf).ok()?;
            for event in self.decoder.feed(&buf[..n]) {
                if let Event::Frame { frame, .. } = event {
                    self.frames.push_back(frame);
                }
            }
        }
        self.frames.pop_front()
    }

    /// Sends a request and returns its reply (panics on silence).
    pub fn call(&mut self, request: &Request) -> Reply {
        self.try_call(request, Duration::from_secs(2))
            .unwrap_or_else(|| panic!("no reply to {request}"))
    }

    pub fn try_call(&mut self, request: &Request, timeout: Duration) -> Option<Reply> {
        self.write(&request.encode().expect("encode"));
        let frame = self.read_frame(timeout)?;
        let reply = Reply::parse(&frame).unwrap_or_else(|e| panic!("bad reply to {request}: {e}"));
        assert!(
            reply.answers(request),
            "{reply:?} does not answer {request}"
        );
        Some(reply)
    }

    pub fn get(&mut self, command: Cmd) -> Reply {
        self.call(&Request::immediate(command))
    }

    /// Queues a command and returns its index.
    pub fn queue(&mut self, command: Cmd) -> u64 {
        match self.call(&Request::queued(command)) {
            Reply::Queued { index, .. } => index,
            other => panic!("queued command answered with {other:?}"),
        }
    }

    pub fn current_index(&mut self) -> u64 {
        match self.get(Cmd::GetQueueCurrentIndex) {
            Reply::QueueCurrentIndex(i) => i,
            other => panic!("{other:?}"),
        }
    }

    /// Polls the current index until it reaches `index` (true) or
    /// `timeout` passes (false).
    pub fn wait_for(&mut self, index: u64, timeout: Duration) -> bool {
        let deadline = Instant::now() + timeout;
        while Instant::now() < deadline {
            if self.current_index() >= index {
                return true;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        false
    }
}

/// Parses `AA AA 02 0A 00 F6` into bytes.
pub fn unhex(text: &str) -> Vec<u8> {
    text.split_whitespace()
        .map(|b| u8::from_str_radix(b, 16).expect("hex byte"))
        .collect()
}
