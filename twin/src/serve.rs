//! The pty server: the simulated arm on a pseudo-terminal, so that any
//! program that opens the link path as a serial port talks to "the arm".
//!
//! It answers each well-formed request with one complete reply frame and
//! says nothing else: bad checksums, unknown IDs and bytes between frames
//! (such as the "\nM10\n" firmware probe) get no reply. Simulated time runs
//! at `speed` times real time; the replies do not change with it.

use std::ffi::CString;
use std::os::fd::OwnedFd;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use firmware_protocol::{AlarmCode, Decoder, Event, Request};
use nalgebra::Isometry3;
use rustix::fs::{Mode, OFlags};
use rustix::pty::OpenptFlags;
use rustix::termios::OptionalActions;

use crate::arm::tool::ToolKind;
use crate::arm::{Arm, ArmConfig};
use crate::events::{hex, world_state, EventLog, EventLogError, LinkEvent};
use crate::faults::{Due, Faults, ReplyAction};
use crate::world::World;

/// How long one turn of the loop waits for input before it moves the
/// simulation on.
const POLL: Duration = Duration::from_millis(1);

#[derive(Debug, thiserror::Error)]
pub enum ServeError {
    #[error("cannot create a pseudo-terminal: {0}")]
    Pty(std::io::Error),
    #[error("cannot link {link} to the pty: {source}")]
    Link {
        link: PathBuf,
        source: std::io::Error,
    },
    #[error("{link} exists and is not a symlink; not replacing it")]
    NotASymlink { link: PathBuf },
    #[error("pty I/O: {0}")]
    Io(std::io::Error),
    #[error(transparent)]
    Log(#[from] EventLogError),
}

pub struct ServeOptions {
    /// Where the pty's slave is symlinked, e.g. /tmp/pickcell-dobot.
    pub link: PathBuf,
    /// Simulated seconds per real second.
    pub speed: f64,
    pub arm: ArmConfig,
    pub faults: Faults,
    pub events: EventLog,
}

/// Where the tool is, for the renderer's arm occluder.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ToolState {
    pub kind: ToolKind,
    /// Tool point and rotation in the world frame (z above the stage).
    pub frame: Isometry3<f64>,
    /// Sucking or gripping.
    pub active: bool,
    pub holding: Option<u32>,
}

/// A pseudo-terminal in raw mode with its slave symlinked at `link`.
struct Pty {
    master: OwnedFd,
    /// Held open so that the master does not hang up between clients. It
    /// also keeps the slave's tty alive past a client's last close, and
    /// with it a client's TIOCEXCL: see [`Clients`].
    slave: OwnedFd,
    clients: Clients,
    slave_path: CString,
    link: PathBuf,
}

/// Tells when the last client of the slave has closed it.
///
/// A serial client such as serialport sets TIOCEXCL at open and clears it
/// on close; killed, it never clears it. On a real serial adapter the tty
/// is freed at its last close, exclusivity with it, so a restarted client
/// opens the port again. The pty's tty lives as long as the twin holds the
/// slave, so the twin does what that last close would: when the last
/// client has closed, it clears exclusivity (TIOCNXCL) on its own slave fd.
///
/// inotify reports every close of the slave, a killed process's included
/// (the kernel closes its files). It cannot count clients: two identical
/// events queued before the twin reads them are merged into one. So a
/// close is only the cue; whether another process still has the slave open
/// is read from /proc.
struct Clients {
    inotify: OwnedFd,
    slave: PathBuf,
}

impl Clients {
    fn watch(slave: &CString) -> rustix::io::Result<Clients> {
        use rustix::fs::inotify::{self, CreateFlags, WatchFlags};
        let inotify = inotify::init(CreateFlags::NONBLOCK | CreateFlags::CLOEXEC)?;
        inotify::add_watch(&inotify, slave.as_c_str(), WatchFlags::CLOSE)?;
        Ok(Clients {
            inotify,
            slave: PathBuf::from(slave.to_string_lossy().into_owned()),
        })
    }

    /// True when the slave was closed since the last call and no other
    /// process has it open now.
    fn last_closed(&mut self) -> Result<bool, ServeError> {
        use rustix::fs::inotify::Reader;
        let mut buf = [std::mem::MaybeUninit::<u8>::uninit(); 1024];
        let mut events = Reader::new(&self.inotify, &mut buf);
        let mut closed = false;
        loop {
            match events.next() {
                // Only close events are asked for (or a queue overflow,
                // which may have hidden one).
                Ok(_) => closed = true,
                Err(rustix::io::Errno::AGAIN | rustix::io::Errno::INTR) => break,
                Err(e) => return Err(ServeError::Io(e.into())),
            }
        }
        Ok(closed && !held_elsewhere(&self.slave))
    }
}

/// Whether a process other than this one has `path` open, from the
/// /proc/PID/fd links this process may read. Those it may not read belong
/// to other users, who cannot open the twin's pty (its mode is 0620),
/// root aside.
fn held_elsewhere(path: &Path) -> bool {
    let me = std::process::id().to_string();
    let Ok(procs) = std::fs::read_dir("/proc") else {
        return false;
    };
    procs.flatten().any(|proc| {
        let name = proc.file_name();
        let is_pid = name
            .to_str()
            .is_some_and(|n| n.bytes().all(|b| b.is_ascii_digit()));
        if !is_pid || name.to_str() == Some(&me) {
            return false;
        }
        let Ok(fds) = std::fs::read_dir(proc.path().join("fd")) else {
            return false;
        };
        fds.flatten()
            .any(|fd| std::fs::read_link(fd.path()).is_ok_and(|target| target == path))
    })
}

impl Pty {
    fn open(link: &Path) -> Result<Pty, ServeError> {
        let pty = |e: rustix::io::Errno| ServeError::Pty(e.into());
        let master =
            rustix::pty::openpt(OpenptFlags::RDWR | OpenptFlags::NOCTTY | OpenptFlags::CLOEXEC)
                .map_err(pty)?;
        rustix::pty::grantpt(&master).map_err(pty)?;
        rustix::pty::unlockpt(&master).map_err(pty)?;
        let slave_path = rustix::pty::ptsname(&master, Vec::new()).map_err(pty)?;
        let slave = rustix::fs::open(
            slave_path.as_c_str(),
            OFlags::RDWR | OFlags::NOCTTY | OFlags::CLOEXEC,
            Mode::empty(),
        )
        .map_err(pty)?;
        // Raw: no echo, no line editing, no CR/LF translation; 8N1.
        let mut termios = rustix::termios::tcgetattr(&slave).map_err(pty)?;
        termios.make_raw();
        rustix::termios::tcsetattr(&slave, OptionalActions::Now, &termios).map_err(pty)?;
        let clients = Clients::watch(&slave_path).map_err(pty)?;
        let flags = rustix::fs::fcntl_getfl(&master).map_err(pty)?;
        rustix::fs::fcntl_setfl(&master, flags | OFlags::NONBLOCK).map_err(pty)?;
        match std::fs::symlink_metadata(link) {
            Ok(meta) if meta.file_type().is_symlink() => {
                std::fs::remove_file(link).map_err(|source| ServeError::Link {
                    link: link.to_owned(),
                    source,
                })?
            }
            Ok(_) => {
                return Err(ServeError::NotASymlink {
                    link: link.to_owned(),
                })
            }
            Err(_) => {}
        }
        let target = PathBuf::from(slave_path.to_string_lossy().into_owned());
        std::os::unix::fs::symlink(&target, link).map_err(|source| ServeError::Link {
            link: link.to_owned(),
            source,
        })?;
        Ok(Pty {
            master,
            slave,
            clients,
            slave_path,
            link: link.to_owned(),
        })
    }

    /// Clears a departed client's exclusivity once the last client has
    /// closed, as the last close of a real serial port does.
    fn release_exclusive(&mut self) -> Result<(), ServeError> {
        if self.clients.last_closed()? {
            rustix::termios::ioctl_tiocnxcl(&self.slave).map_err(|e| ServeError::Io(e.into()))?;
        }
        Ok(())
    }

    /// Waits up to `timeout` for input and reads what there is.
    fn read(&self, buf: &mut [u8], timeout: Duration) -> Result<usize, ServeError> {
        use rustix::event::{PollFd, PollFlags, Timespec};
        let mut fds = [PollFd::new(&self.master, PollFlags::IN)];
        let ts = Timespec {
            tv_sec: 0,
            tv_nsec: timeout.as_nanos() as _,
        };
        match rustix::event::poll(&mut fds, Some(&ts)) {
            Ok(0) | Err(rustix::io::Errno::INTR) => return Ok(0),
            Ok(_) => {}
            Err(e) => return Err(ServeError::Io(e.into())),
        }
        match rustix::io::read(&self.master, buf) {
            Ok(n) => Ok(n),
            Err(rustix::io::Errno::AGAIN | rustix::io::Errno::INTR | rustix::io::Errno::IO) => {
                Ok(0)
            }
            Err(e) => Err(ServeError::Io(e.into())),
        }
    }

    fn write(&self, mut bytes: &[u8]) -> Result<(), ServeError> {
        while !bytes.is_empty() {
            match rustix::io::write(&self.master, bytes) {
                Ok(n) => bytes = &bytes[n..],
                // Nobody reads and the pty buffer is full: a real line
                // would lose the bytes too.
                Err(rustix::io::Errno::AGAIN) => return Ok(()),
                Err(rustix::io::Errno::INTR) => {}
                Err(e) => return Err(ServeError::Io(e.into())),
            }
        }
        Ok(())
    }
}

impl Drop for Pty {
    fn drop(&mut self) {
        // Remove the link only if it is still ours.
        if std::fs::read_link(&self.link)
            .is_ok_and(|t| t.as_os_str().as_encoded_bytes() == self.slave_path.as_bytes())
        {
            let _ = std::fs::remove_file(&self.link);
        }
    }
}

pub struct Server {
    link: PathBuf,
    speed: f64,
    pty: Option<Pty>,
    arm: Arm,
    world: Arc<Mutex<World>>,
    tool: Arc<Mutex<ToolState>>,
    faults: Faults,
    log: EventLog,
    decoder: Decoder,
    on_world_change: Box<dyn Fn() + Send>,
    started: Instant,
    /// Simulated time until which requests get no answer.
    silent_until: f64,
    /// Simulated time at which a power-cycled pty comes back.
    back_at: f64,
    /// Replies held back by a delay fault: (simulated due time, bytes).
    delayed: Vec<(f64, Vec<u8>)>,
}

impl Server {
    /// Creates the pty and the link; the arm is ready when this returns.
    pub fn open(options: ServeOptions, world: Arc<Mutex<World>>) -> Result<Server, ServeError> {
        let pty = Pty::open(&options.link)?;
        let arm = Arm::new(options.arm);
        let tool = {
            let w = lock(&world);
            ToolState {
                kind: arm.tool_kind(),
                frame: arm.tool_frame(&w),
                active: false,
                holding: None,
            }
        };
        let mut server = Server {
            link: options.link,
            speed: options.speed,
            pty: Some(pty),
            arm,
            world,
            tool: Arc::new(Mutex::new(tool)),
            faults: options.faults,
            log: options.events,
            decoder: Decoder::new(),
            on_world_change: Box::new(|| {}),
            started: Instant::now(),
            silent_until: f64::NEG_INFINITY,
            back_at: 0.0,
            delayed: Vec::new(),
        };
        let listening = LinkEvent::Listening {
            path: server.link.display().to_string(),
            speed: server.speed,
        };
        server.log.write(0.0, &listening)?;
        Ok(server)
    }

    pub fn link(&self) -> &Path {
        &self.link
    }

    /// Called (without any lock held) after every pick, release or push.
    pub fn on_world_change(&mut self, f: Box<dyn Fn() + Send>) {
        self.on_world_change = f;
    }

    /// The tool pose, kept current while the server runs.
    pub fn tool_state(&self) -> Arc<Mutex<ToolState>> {
        Arc::clone(&self.tool)
    }

    fn sim_now(&self) -> f64 {
        self.started.elapsed().as_secs_f64() * self.speed
    }

    /// Serves until `stop()` is true, then logs the world state.
    pub fn run(&mut self, stop: impl Fn() -> bool) -> Result<(), ServeError> {
        let mut buf = [0u8; 512];
        while !stop() {
            let now = self.sim_now();
            self.advance(now)?;
            self.inject_due(now)?;
            if self.pty.is_none() && now >= self.back_at {
                self.pty = Some(Pty::open(&self.link)?);
                let fault = LinkEvent::Fault {
                    fault: "power_cycle".into(),
                    detail: "pty back".into(),
                };
                self.log.write(now, &fault)?;
            }
            let n = match &mut self.pty {
                Some(pty) => {
                    pty.release_exclusive()?;
                    pty.read(&mut buf, POLL)?
                }
                None => {
                    std::thread::sleep(POLL);
                    0
                }
            };
            if n > 0 {
                let now = self.sim_now();
                self.on_bytes(&buf[..n], now)?;
            }
            self.send_delayed(self.sim_now())?;
        }
        let now = self.sim_now();
        self.advance(now)?;
        let state = world_state(&lock(&self.world));
        self.log.write(now, &state)?;
        self.log.write(now, &LinkEvent::Stopped)?;
        Ok(())
    }

    fn on_bytes(&mut self, bytes: &[u8], now: f64) -> Result<(), ServeError> {
        let events: Vec<Event> = self.decoder.feed(bytes).collect();
        for event in events {
            match event {
                Event::Skipped(skip) => {
                    self.log.write(
                        now,
                        &LinkEvent::Skipped {
                            len: skip.len,
                            reason: skip.to_string(),
                        },
                    )?;
                }
                Event::Frame { frame, .. } => {
                    let bytes = hex(frame.as_bytes());
                    if now < self.silent_until {
                        self.log.write(
                            now,
                            &LinkEvent::Ignored {
                                bytes,
                                reason: "silenced by a fault".into(),
                            },
                        )?;
                        continue;
                    }
                    match Request::parse(&frame) {
                        Ok(request) => {
                            self.log.write(now, &LinkEvent::FrameIn { bytes })?;
                            self.answer(&request, now)?;
                        }
                        Err(err) => self.log.write(
                            now,
                            &LinkEvent::Ignored {
                                bytes,
                                reason: err.to_string(),
                            },
                        )?,
                    }
                }
            }
        }
        Ok(())
    }

    fn answer(&mut self, request: &Request, now: f64) -> Result<(), ServeError> {
        let reply = {
            let mut world = lock(&self.world);
            self.arm.advance(now, &mut world);
            self.arm.handle(request, &mut world)
        };
        self.after_arm()?;
        // Every reply the arm can give fits a frame.
        let Ok(frame) = reply.encode() else {
            return Ok(());
        };
        let mut bytes = frame.to_vec();
        let (action, injected) = self.faults.on_reply();
        if let Some(detail) = injected {
            self.log.write(
                now,
                &LinkEvent::Fault {
                    fault: "reply".into(),
                    detail,
                },
            )?;
        }
        match action {
            ReplyAction::Send => {}
            ReplyAction::Drop { bytes: n } => bytes.truncate(bytes.len().saturating_sub(n)),
            ReplyAction::Corrupt => {
                if let Some(last) = bytes.last_mut() {
                    *last ^= 0xFF;
                }
            }
            ReplyAction::Delay { s } => {
                self.delayed.push((now + s, bytes));
                return Ok(());
            }
        }
        self.send(&bytes, now)
    }

    fn send(&mut self, bytes: &[u8], now: f64) -> Result<(), ServeError> {
        if bytes.is_empty() {
            return Ok(());
        }
        if let Some(pty) = &self.pty {
            pty.write(bytes)?;
            self.log
                .write(now, &LinkEvent::FrameOut { bytes: hex(bytes) })?;
        }
        Ok(())
    }

    fn send_delayed(&mut self, now: f64) -> Result<(), ServeError> {
        let (due, later): (Vec<_>, Vec<_>) = std::mem::take(&mut self.delayed)
            .into_iter()
            .partition(|(t, _)| *t <= now);
        self.delayed = later;
        for (_, bytes) in due {
            self.send(&bytes, now)?;
        }
        Ok(())
    }

    fn advance(&mut self, now: f64) -> Result<(), ServeError> {
        self.arm.advance(now, &mut lock(&self.world));
        self.after_arm()
    }

    /// Logs what the arm did, publishes the tool pose and tells the world's
    /// watchers if anything moved.
    fn after_arm(&mut self) -> Result<(), ServeError> {
        for (t, event) in self.arm.drain_events() {
            self.log.write(t, &event)?;
        }
        let changed = {
            let world = lock(&self.world);
            *lock(&self.tool) = ToolState {
                kind: self.arm.tool_kind(),
                frame: self.arm.tool_frame(&world),
                active: self.arm.tool_active(),
                holding: self.arm.held(),
            };
            self.arm.take_world_changed()
        };
        if changed {
            (self.on_world_change)();
        }
        Ok(())
    }

    fn inject_due(&mut self, now: f64) -> Result<(), ServeError> {
        for (due, detail) in self.faults.due(now, self.arm.held().is_some()) {
            let name = match due {
                Due::Silence { until } => {
                    self.silent_until = until;
                    "silence"
                }
                Due::PowerCycle { off_s } => {
                    self.pty = None;
                    self.decoder = Decoder::new();
                    self.delayed.clear();
                    self.silent_until = f64::NEG_INFINITY;
                    self.arm.power_cycle(&mut lock(&self.world));
                    self.back_at = now + off_s;
                    "power_cycle"
                }
                Due::Alarm { code } => {
                    self.arm.raise_alarm(AlarmCode(code));
                    "alarm"
                }
                Due::LoseWorkpiece => {
                    self.arm.lose_held(&mut lock(&self.world));
                    "lose_workpiece"
                }
                Due::StallJoint { joint } => {
                    self.arm.stall_joint(joint);
                    "stall_joint"
                }
            };
            self.log.write(
                now,
                &LinkEvent::Fault {
                    fault: name.into(),
                    detail,
                },
            )?;
            self.after_arm()?;
        }
        Ok(())
    }
}

/// A poisoned lock only means another thread panicked while rendering;
/// the world itself is still consistent for the arm.
fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
}
