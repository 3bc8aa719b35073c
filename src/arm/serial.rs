//! The blocking I/O around the protocol core: one thread owns the serial
//! port and the [`Core`], and talks to the rest of the controller through
//! channels. It opens the port the way the arm needs (115200 8N1, no flow
//! control, exclusive, DTR and RTS low, input flushed, a read timeout), and
//! when the port fails it tells the core, closes it and reopens it.
use std::collections::VecDeque;
use std::io::{ErrorKind, Read, Write};
use std::path::{Path, PathBuf};
use std::sync::mpsc::{self, RecvTimeoutError, TryRecvError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use serialport::{ClearBuffer, DataBits, FlowControl, Parity, SerialPort, StopBits, TTYPort};

use super::core::{ArmEvent, Core, Op, OpId};
use super::ArmTimeouts;

/// The line rate of every Magician.
const BAUD: u32 = 115_200;
/// Longest the thread blocks in a read, so that it serves new operations
/// promptly.
const TICK: Duration = Duration::from_millis(5);

#[derive(Debug, thiserror::Error)]
pub enum ArmError {
    #[error("cannot open the arm's serial port {path}: {source}")]
    Open {
        path: PathBuf,
        source: serialport::Error,
    },
    #[error("cannot start the arm's I/O thread: {0}")]
    Spawn(std::io::Error),
    #[error("the arm's I/O thread has stopped")]
    Stopped,
    #[error("operation {op}: no outcome within {timeout:?}")]
    Timeout { op: OpId, timeout: Duration },
}

enum Msg {
    // Boxed: an Op (a device name) is large next to the other messages.
    Submit(OpId, Box<Op>),
    SafeStop,
    Acknowledge,
}

/// The arm, driven from its own I/O thread. Dropping it stops the thread
/// (the arm's queue is left as it is; call [`Arm::safe_stop`] first to stop
/// it).
pub struct Arm {
    tx: Option<mpsc::Sender<Msg>>,
    events: mpsc::Receiver<ArmEvent>,
    /// Events that arrived while [`Arm::call`] waited for another one.
    backlog: VecDeque<ArmEvent>,
    next_op: OpId,
    thread: Option<JoinHandle<()>>,
}

impl Arm {
    /// Opens the port at `path` and starts the I/O thread. A port that
    /// cannot be opened now is an error; one lost later is reopened.
    pub fn open(path: &Path, timeouts: ArmTimeouts) -> Result<Arm, ArmError> {
        let port = open_port(path)?;
        let (tx, rx) = mpsc::channel();
        let (events_tx, events) = mpsc::channel();
        let io = Io {
            path: path.to_owned(),
            port: Some(port),
            core: Core::new(timeouts),
            reconnect: timeouts.reconnect,
            next_reconnect: Instant::now(),
            rx,
            events: events_tx,
        };
        let thread = std::thread::Builder::new()
            .name("arm-io".into())
            .spawn(move || io.run())
            .map_err(ArmError::Spawn)?;
        Ok(Arm {
            tx: Some(tx),
            events,
            backlog: VecDeque::new(),
            next_op: 1,
            thread: Some(thread),
        })
    }

    fn send(&self, msg: Msg) -> Result<(), ArmError> {
        let tx = self.tx.as_ref().ok_or(ArmError::Stopped)?;
        tx.send(msg).map_err(|_| ArmError::Stopped)
    }

    /// Submits an operation; its outcome comes as events naming the id.
    pub fn submit(&mut self, op: Op) -> Result<OpId, ArmError> {
        let id = self.next_op;
        self.next_op += 1;
        self.send(Msg::Submit(id, Box::new(op)))?;
        Ok(id)
    }

    /// Force-stops and clears the arm's queue and enters Fault; a held
    /// workpiece stays held.
    pub fn safe_stop(&self) -> Result<(), ArmError> {
        self.send(Msg::SafeStop)
    }

    /// The technician's acknowledgement of a fault.
    pub fn acknowledge(&self) -> Result<(), ArmError> {
        self.send(Msg::Acknowledge)
    }

    /// The next event, waiting up to `timeout`; `None` if none came.
    pub fn next_event(&mut self, timeout: Duration) -> Result<Option<ArmEvent>, ArmError> {
        if let Some(event) = self.backlog.pop_front() {
            return Ok(Some(event));
        }
        match self.events.recv_timeout(timeout) {
            Ok(event) => Ok(Some(event)),
            Err(RecvTimeoutError::Timeout) => Ok(None),
            Err(RecvTimeoutError::Disconnected) => Err(ArmError::Stopped),
        }
    }

    /// Submits `op` and waits up to `timeout` for its outcome: the reply,
    /// the queued command done (or reconciled), or its rejection or abort.
    /// Other events stay queued for [`Arm::next_event`].
    pub fn call(&mut self, op: Op, timeout: Duration) -> Result<ArmEvent, ArmError> {
        let id = self.submit(op)?;
        let until = Instant::now() + timeout;
        loop {
            let left = until.saturating_duration_since(Instant::now());
            let event = match self.events.recv_timeout(left) {
                Ok(event) => event,
                Err(RecvTimeoutError::Timeout) => {
                    return Err(ArmError::Timeout { op: id, timeout })
                }
                Err(RecvTimeoutError::Disconnected) => return Err(ArmError::Stopped),
            };
            if outcome_of(&event) == Some(id) {
                return Ok(event);
            }
            self.backlog.push_back(event);
        }
    }
}

impl Drop for Arm {
    fn drop(&mut self) {
        // Closing the channel ends the thread's loop.
        self.tx = None;
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}

/// The operation whose final outcome `event` is.
fn outcome_of(event: &ArmEvent) -> Option<OpId> {
    match event {
        ArmEvent::Reply { op, .. }
        | ArmEvent::Done { op, .. }
        | ArmEvent::Reconciled { op, .. }
        | ArmEvent::Rejected { op, .. }
        | ArmEvent::Aborted { op } => Some(*op),
        _ => None,
    }
}

/// Opens the arm's port: 115200 8N1 without flow control, exclusive, with
/// a read timeout (serialport's default of 0 would make every read fail at
/// once), DTR and RTS low (asserting them may reset the MCU into its
/// bootloader), and stale input flushed.
fn open_port(path: &Path) -> Result<TTYPort, ArmError> {
    let open_error = |source| ArmError::Open {
        path: path.to_owned(),
        source,
    };
    let mut port = serialport::new(path.to_string_lossy(), BAUD)
        .data_bits(DataBits::Eight)
        .parity(Parity::None)
        .stop_bits(StopBits::One)
        .flow_control(FlowControl::None)
        .timeout(TICK)
        .dtr_on_open(false)
        .exclusive(true)
        .open_native()
        .map_err(open_error)?;
    // A pseudo-terminal (the twin) has no modem lines; that is fine.
    if let Err(e) = port
        .write_data_terminal_ready(false)
        .and_then(|()| port.write_request_to_send(false))
    {
        tracing::debug!(path = %path.display(), "cannot lower DTR/RTS: {e}");
    }
    port.clear(ClearBuffer::All).map_err(open_error)?;
    Ok(port)
}

/// The I/O thread's state.
struct Io {
    path: PathBuf,
    port: Option<TTYPort>,
    core: Core,
    reconnect: Duration,
    next_reconnect: Instant,
    rx: mpsc::Receiver<Msg>,
    events: mpsc::Sender<ArmEvent>,
}

impl Io {
    fn run(mut self) {
        let mut buf = [0u8; 256];
        loop {
            let now = Instant::now();
            loop {
                match self.rx.try_recv() {
                    Ok(Msg::Submit(id, op)) => self.core.submit(now, id, *op),
                    Ok(Msg::SafeStop) => self.core.safe_stop(now),
                    Ok(Msg::Acknowledge) => self.core.acknowledge(now),
                    Err(TryRecvError::Empty) => break,
                    Err(TryRecvError::Disconnected) => return,
                }
            }
            if self.core.poll_timeout().is_some_and(|t| now >= t) {
                self.core.handle_timeout(now);
            }
            self.transmit(now);
            while let Some(event) = self.core.poll_event() {
                if self.events.send(event).is_err() {
                    return;
                }
            }
            self.receive(&mut buf);
        }
    }

    fn transmit(&mut self, now: Instant) {
        while let Some(frame) = self.core.poll_transmit() {
            let Some(port) = self.port.as_mut() else {
                return;
            };
            if let Err(e) = port.write_all(&frame).and_then(|()| port.flush()) {
                self.lost(now, &e);
                return;
            }
        }
    }

    /// Reads what the port has (waiting at most until the core's next
    /// timeout or a tick), or tries to reopen a lost port.
    fn receive(&mut self, buf: &mut [u8]) {
        let now = Instant::now();
        let wait = self
            .core
            .poll_timeout()
            .map_or(TICK, |t| t.saturating_duration_since(now))
            .clamp(Duration::from_millis(1), TICK);
        let Some(port) = self.port.as_mut() else {
            std::thread::sleep(wait);
            self.reopen();
            return;
        };
        let read = port
            .set_timeout(wait)
            .map_err(std::io::Error::from)
            .and_then(|()| port.read(buf));
        match read {
            Ok(0) => self.lost(now, &std::io::Error::from(ErrorKind::UnexpectedEof)),
            Ok(n) => self.core.handle_input(Instant::now(), &buf[..n]),
            Err(e) if matches!(e.kind(), ErrorKind::TimedOut | ErrorKind::Interrupted) => {}
            Err(e) => self.lost(now, &e),
        }
    }

    fn lost(&mut self, now: Instant, error: &std::io::Error) {
        tracing::warn!(path = %self.path.display(), "arm link lost: {error}");
        self.port = None;
        self.core.handle_link(now, false);
        self.next_reconnect = now + self.reconnect;
    }

    fn reopen(&mut self) {
        let now = Instant::now();
        if now < self.next_reconnect {
            return;
        }
        match open_port(&self.path) {
            Ok(port) => {
                tracing::info!(path = %self.path.display(), "arm link restored");
                self.port = Some(port);
                self.core.handle_link(now, true);
            }
            Err(e) => {
                tracing::debug!("{e}");
                self.next_reconnect = now + self.reconnect;
            }
        }
    }
}
