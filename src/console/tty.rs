//! The console served on a serial TTY by a thread of its own: it reads
//! bytes, edits lines ([`LineEditor`]), runs the technician's [`Session`],
//! hands what the session asks of the cell to the controller as
//! [`Request`]s and writes every reply back to the TTY.
//!
//! Each request gets exactly one reply (its lines) from the controller,
//! which the thread waits for before it prompts again, so what the
//! technician reads is in the order it happened. The TTY may come and go
//! (a USB serial adapter unplugged, a terminal hung up): the thread reopens
//! it until the controller drops its [`Link`], which ends the thread.

use std::os::fd::OwnedFd;
use std::path::{Path, PathBuf};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, Sender, TryRecvError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use rustix::event::{PollFd, PollFlags, Timespec};
use rustix::fs::{Mode, OFlags};
use rustix::io::Errno;
use rustix::termios::{ControlModes, OptionalActions};

use super::line::{Fed, LineEditor};
use super::session::{Action, Session};
use crate::cell::Command;

/// How long one wait for input lasts before the thread looks at the
/// controller's side again.
const TICK: Duration = Duration::from_millis(20);
/// How long the thread waits for the controller's reply to a request.
const REPLY_WAIT: Duration = Duration::from_secs(5);
/// Wait before reopening a TTY that could not be opened or hung up.
const REOPEN: Duration = Duration::from_secs(2);
/// How long a write may wait for a TTY that does not take bytes.
const WRITE_WAIT: Duration = Duration::from_millis(200);

const PROMPT: &[u8] = b"pickcell> ";
const BANNER: &[u8] = b"\r\npickcell maintenance console; \"help\" lists the commands\r\n";

/// What the console asks of the controller.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Request {
    /// Hand this command to the cell; reply with the state it led to.
    Command(Command),
    /// The cell's state, counts and fault.
    Status,
    /// The last `count` production log records.
    Log { count: u16 },
    /// The effective configuration (the PIN hash left out).
    Config,
}

impl Request {
    fn of(action: &Action) -> Request {
        match *action {
            Action::Pause => Request::Command(Command::Pause),
            Action::Resume => Request::Command(Command::Resume),
            Action::AcknowledgeFault => Request::Command(Command::Ack),
            Action::Home => Request::Command(Command::Home),
            Action::SafeStop => Request::Command(Command::Stop),
            Action::ShowStatus => Request::Status,
            Action::ShowLog { count } => Request::Log { count },
            Action::ShowConfig => Request::Config,
        }
    }
}

/// The controller's end of the console: poll [`Link::request`] and answer
/// each request with one [`Link::reply`]. Dropping it ends the thread.
pub struct Link {
    requests: Receiver<Request>,
    replies: Sender<Vec<String>>,
}

impl Link {
    /// The next request, if one is waiting.
    pub fn request(&self) -> Option<Request> {
        self.requests.try_recv().ok()
    }

    /// Answers the request last taken.
    pub fn reply(&self, lines: Vec<String>) {
        // A console thread that is gone needs no answer.
        let _ = self.replies.send(lines);
    }
}

/// Starts the console on `tty` at `baud`, checking PINs against
/// `pin_hash`. Opening the TTY is the thread's job, so a console that is
/// not plugged in yet does not keep the cell from running.
pub fn spawn(tty: PathBuf, baud: u32, pin_hash: String) -> std::io::Result<(Link, JoinHandle<()>)> {
    let (requests_tx, requests) = mpsc::channel();
    let (replies, replies_rx) = mpsc::channel();
    let server = Server {
        tty,
        baud,
        session: Session::new(pin_hash),
        editor: LineEditor::default(),
        requests: requests_tx,
        replies: replies_rx,
    };
    let thread = std::thread::Builder::new()
        .name("console".into())
        .spawn(move || server.run())?;
    Ok((Link { requests, replies }, thread))
}

/// Opens `path` as the console: raw 8N1 at `baud`, no modem control, so
/// the console echoes and edits lines itself.
fn open_tty(path: &Path, baud: u32) -> rustix::io::Result<OwnedFd> {
    let fd = rustix::fs::open(
        path,
        OFlags::RDWR | OFlags::NOCTTY | OFlags::NONBLOCK | OFlags::CLOEXEC,
        Mode::empty(),
    )?;
    let mut termios = rustix::termios::tcgetattr(&fd)?;
    termios.make_raw();
    termios.control_modes |= ControlModes::CLOCAL | ControlModes::CREAD;
    termios.set_speed(baud)?;
    rustix::termios::tcsetattr(&fd, OptionalActions::Now, &termios)?;
    Ok(fd)
}

/// Why serving one open TTY ended.
enum End {
    /// The TTY hung up or failed: reopen it.
    Hangup,
    /// The controller dropped its link: stop.
    ControllerGone,
}

struct Server {
    tty: PathBuf,
    baud: u32,
    session: Session,
    editor: LineEditor,
    requests: Sender<Request>,
    replies: Receiver<Vec<String>>,
}

impl Server {
    fn run(mut self) {
        let mut reported = false;
        loop {
            match open_tty(&self.tty, self.baud) {
                Ok(fd) => {
                    tracing::info!(tty = %self.tty.display(), "console open");
                    reported = false;
                    self.editor = LineEditor::default();
                    if let End::ControllerGone = self.serve(&fd) {
                        return;
                    }
                    tracing::warn!(tty = %self.tty.display(), "console hung up; reopening");
                }
                Err(e) if !reported => {
                    tracing::error!(tty = %self.tty.display(), "cannot open the console: {e}; retrying");
                    reported = true;
                }
                Err(_) => {}
            }
            let until = Instant::now() + REOPEN;
            while Instant::now() < until {
                if self.controller_gone() {
                    return;
                }
                std::thread::sleep(TICK);
            }
        }
    }

    /// Whether the controller has dropped its link. A reply that comes
    /// after its request timed out is dropped here.
    fn controller_gone(&self) -> bool {
        loop {
            match self.replies.try_recv() {
                Ok(_) => {}
                Err(TryRecvError::Empty) => return false,
                Err(TryRecvError::Disconnected) => return true,
            }
        }
    }

    fn serve(&mut self, fd: &OwnedFd) -> End {
        write(fd, BANNER);
        write(fd, PROMPT);
        let mut buf = [0u8; 256];
        loop {
            if self.controller_gone() {
                return End::ControllerGone;
            }
            let mut fds = [PollFd::new(fd, PollFlags::IN)];
            let timeout = Timespec {
                tv_sec: 0,
                tv_nsec: TICK.as_nanos() as _,
            };
            match rustix::event::poll(&mut fds, Some(&timeout)) {
                Ok(0) | Err(Errno::INTR) => continue,
                Ok(_) => {}
                Err(_) => return End::Hangup,
            }
            let n = match rustix::io::read(fd, &mut buf) {
                Ok(0) => return End::Hangup,
                Ok(n) => n,
                Err(Errno::AGAIN | Errno::INTR) => continue,
                // EIO: the other end of a pty closed, or the line hung up.
                Err(_) => return End::Hangup,
            };
            for &byte in &buf[..n] {
                match self.editor.feed(byte) {
                    Fed::Echo(bytes) => write(fd, bytes),
                    Fed::EchoByte(b) => write(fd, &[b]),
                    Fed::Abandoned => {
                        write(fd, b"^C\r\n");
                        write(fd, PROMPT);
                    }
                    Fed::Line(line) => {
                        write(fd, b"\r\n");
                        if !self.answer(fd, &line) {
                            return End::ControllerGone;
                        }
                        write(fd, PROMPT);
                    }
                }
            }
        }
    }

    /// Runs one line through the session and the controller and writes
    /// every reply line; false if the controller has gone.
    fn answer(&mut self, fd: &OwnedFd, line: &str) -> bool {
        let response = self.session.handle_line(line, Instant::now());
        for text in &response.lines {
            write_line(fd, text);
        }
        for action in &response.actions {
            let request = Request::of(action);
            tracing::info!(?request, "console");
            if self.requests.send(request).is_err() {
                return false;
            }
            match self.replies.recv_timeout(REPLY_WAIT) {
                Ok(lines) => lines.iter().for_each(|text| write_line(fd, text)),
                Err(RecvTimeoutError::Timeout) => write_line(
                    fd,
                    &format!(
                        "error: the controller did not answer within {} s",
                        REPLY_WAIT.as_secs()
                    ),
                ),
                Err(RecvTimeoutError::Disconnected) => return false,
            }
        }
        true
    }
}

fn write_line(fd: &OwnedFd, text: &str) {
    write(fd, text.as_bytes());
    write(fd, b"\r\n");
}

/// Writes `bytes`, waiting a little for a TTY that is slow to take them;
/// what a TTY nobody reads does not take is lost, as on a real line.
fn write(fd: &OwnedFd, mut bytes: &[u8]) {
    while !bytes.is_empty() {
        match rustix::io::write(fd, bytes) {
            Ok(n) => bytes = &bytes[n..],
            Err(Errno::INTR) => {}
            Err(Errno::AGAIN) => {
                let mut fds = [PollFd::new(fd, PollFlags::OUT)];
                let timeout = Timespec {
                    tv_sec: 0,
                    tv_nsec: WRITE_WAIT.as_nanos() as _,
                };
                if !matches!(rustix::event::poll(&mut fds, Some(&timeout)), Ok(n) if n > 0) {
                    return;
                }
            }
            Err(_) => return,
        }
    }
}
