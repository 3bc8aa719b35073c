//! The protocol core of the DOBOT driver. It owns no port and reads no
//! clock: the caller feeds it bytes ([`Core::handle_input`]), link changes
//! ([`Core::handle_link`]) and the time ([`Core::handle_timeout`]), submits
//! operations, and drains [`Core::poll_transmit`], [`Core::poll_timeout`]
//! and [`Core::poll_event`] after each call.
//!
//! One request is in flight at a time: the protocol has no tags, so a reply
//! is matched to its request by ID and ctrl, and a frame that matches
//! nothing (a late reply, a stray frame) is reported and dropped.
//!
//! Reads and immediate sets are idempotent and are retried. A queued write
//! is sent once: if its reply is lost it may already be in the arm's queue,
//! so the core waits until the commands before it are done and reads the
//! queue index (did it pass the last index we know?) and the pose.
use std::time::{Duration, Instant};

use firmware_protocol::params::{Pose, PtpCmd};
use firmware_protocol::{Alarms, Command, Decoder, Event, FrameBytes, Reply, Request, Skip};
use heapless::{Deque, Vec as BoundedVec};

use super::ArmTimeouts;

/// Identifies a submitted operation in the events about it.
pub type OpId = u64;

/// What the cell asks of the arm.
#[derive(Clone, Debug, PartialEq)]
pub enum Op {
    /// A getter; retried on timeout.
    Read(Command),
    /// An immediate setter (queue control, alarm clear, ...); idempotent,
    /// so retried on timeout.
    Set(Command),
    /// A queued command (motion, end effector, wait, home): sent at most
    /// once and tracked until the arm has executed it. `expected` is how
    /// long it should take; the deadline is derived from it.
    Queue {
        command: Command,
        expected: Duration,
    },
}

#[derive(Clone, Debug, PartialEq)]
pub enum ArmEvent {
    /// A `Read` or `Set` was answered.
    Reply {
        op: OpId,
        reply: Reply,
    },
    /// A `Queue` op is in the arm's queue as `index`.
    Queued {
        op: OpId,
        index: u64,
    },
    /// A `Queue` op was executed: the arm's current index reached it.
    Done {
        op: OpId,
        index: u64,
    },
    /// A `Queue` op's reply was lost; the queue index says whether the arm
    /// executed it, and this is the pose afterwards.
    Reconciled {
        op: OpId,
        executed: bool,
        pose: Pose,
    },
    /// Not accepted: the core is in Fault, or its queues are full.
    Rejected {
        op: OpId,
        why: Rejection,
    },
    /// Dropped by a safe stop; it will not run (any more).
    Aborted {
        op: OpId,
    },
    /// The alarm poll found active alarms (this also faults).
    Alarms(Alarms),
    /// The core entered (or, while in Fault, met another) fault.
    Fault(Fault),
    /// The arm acknowledged force-stop and clear of its queue.
    SafeStopped,
    LinkLost,
    LinkRestored,
    /// Bytes the decoder dropped, for the log.
    Skipped(Skip),
    /// A frame that answers nothing in flight, or does not parse.
    Ignored {
        frame: FrameBytes,
    },
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Rejection {
    Faulted,
    Busy,
}

#[derive(Clone, Debug, PartialEq)]
pub enum Fault {
    /// A read or immediate set got no reply after every attempt.
    NoReply {
        command: &'static str,
    },
    /// A queued command was not done by its deadline.
    MotionDeadline {
        op: OpId,
    },
    Alarm(Alarms),
    /// After a lost reply the queue index says the move ran but the pose
    /// is not at its target.
    Unreconciled {
        op: OpId,
    },
    /// The cell asked for a safe stop.
    Requested,
}

/// How close (mm) the pose must be to an absolute move's target for the
/// move to count as done after a lost reply.
const RECONCILE_TOLERANCE_MM: f32 = 1.0;

/// Capacities of the bounded queues: user operations waiting to be sent,
/// queued commands being tracked, events not yet drained.
const MAX_PENDING: usize = 16;
const MAX_TRACKED: usize = 8;
const MAX_EVENTS: usize = 64;

/// Input is decoded in slices of this many bytes (see `handle_input`).
const FEED_CHUNK: usize = 64;
/// The shortest frame: header, len, ID, ctrl, checksum.
const MIN_FRAME: usize = 6;

#[derive(Clone, Debug, PartialEq)]
enum Purpose {
    User {
        op: OpId,
        expected: Option<Duration>,
    },
    PollIndex,
    PollAlarms,
    ReconcilePose,
    SafeStop,
}

#[derive(Clone, Debug)]
struct Job {
    request: Request,
    purpose: Purpose,
}

#[derive(Debug)]
struct InFlight {
    job: Job,
    deadline: Instant,
    attempt: u32,
}

#[derive(Clone, Copy, Debug)]
struct Tracked {
    op: OpId,
    index: u64,
    deadline: Instant,
}

/// A queued write whose reply was lost.
#[derive(Debug)]
struct Reconcile {
    op: OpId,
    request: Request,
    /// The highest queue index known before it was sent.
    base: u64,
    /// Until when it may still show up in the index.
    deadline: Instant,
    /// The deadline passed: the next index read decides.
    final_poll: bool,
    /// Decided, waiting for the pose.
    executed: Option<bool>,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum State {
    Normal,
    Faulted,
}

pub struct Core {
    timeouts: ArmTimeouts,
    decoder: Decoder,
    state: State,
    link_up: bool,
    /// Polls start with the first submitted operation.
    active: bool,
    user: Deque<Job, MAX_PENDING>,
    /// Polls and safe-stop frames; they go before user operations.
    internal: Deque<Job, 4>,
    in_flight: Option<InFlight>,
    transmit: Option<FrameBytes>,
    events: Deque<ArmEvent, MAX_EVENTS>,
    dropped_events: u64,
    tracked: BoundedVec<Tracked, MAX_TRACKED>,
    reconcile: Option<Reconcile>,
    /// Highest queue index the arm has reported (returned or current).
    last_index: Option<u64>,
    /// Deadline of the last queued command; later ones start after it.
    queue_deadline: Option<Instant>,
    next_index_poll: Option<Instant>,
    next_alarm_poll: Option<Instant>,
}

impl Core {
    pub fn new(timeouts: ArmTimeouts) -> Core {
        Core {
            timeouts,
            decoder: Decoder::new(),
            state: State::Normal,
            link_up: true,
            active: false,
            user: Deque::new(),
            internal: Deque::new(),
            in_flight: None,
            transmit: None,
            events: Deque::new(),
            dropped_events: 0,
            tracked: BoundedVec::new(),
            reconcile: None,
            last_index: None,
            queue_deadline: None,
            next_index_poll: None,
            next_alarm_poll: None,
        }
    }

    pub fn is_faulted(&self) -> bool {
        self.state == State::Faulted
    }

    /// Events lost because the caller did not drain them (should stay 0).
    pub fn dropped_events(&self) -> u64 {
        self.dropped_events
    }

    /// Queues an operation. Its outcome arrives as events naming `op`.
    pub fn submit(&mut self, now: Instant, op: OpId, what: Op) {
        // In Fault only what cannot move the arm is accepted: reads, and
        // clearing alarms before the acknowledgement.
        let harmless = matches!(what, Op::Read(_) | Op::Set(Command::ClearAlarms));
        if self.state == State::Faulted && !harmless {
            self.event(ArmEvent::Rejected {
                op,
                why: Rejection::Faulted,
            });
            return;
        }
        let (request, expected) = match what {
            Op::Read(command) => (Request::immediate(command), None),
            Op::Set(command) => (Request::immediate(command), None),
            Op::Queue { command, expected } => (Request::queued(command), Some(expected)),
        };
        let job = Job {
            request,
            purpose: Purpose::User { op, expected },
        };
        if self.user.push_back(job).is_err() {
            self.event(ArmEvent::Rejected {
                op,
                why: Rejection::Busy,
            });
            return;
        }
        if !self.active {
            self.active = true;
            self.next_alarm_poll = Some(now + self.timeouts.alarm_poll);
        }
        self.pump(now);
    }

    /// Safe stop on the cell's request: see [`Fault`].
    pub fn safe_stop(&mut self, now: Instant) {
        self.fault(now, Fault::Requested);
    }

    /// The technician acknowledged the fault: operations are accepted
    /// again. The arm's queue was cleared, so indices are read afresh.
    pub fn acknowledge(&mut self, now: Instant) {
        if self.state == State::Faulted {
            self.state = State::Normal;
            self.next_alarm_poll = Some(now);
            self.pump(now);
        }
    }

    /// Bytes from the port.
    pub fn handle_input(&mut self, now: Instant, bytes: &[u8]) {
        // In slices small enough that their frames fit a bounded batch:
        // handling a frame needs `self`, the decoder borrows it.
        for chunk in bytes.chunks(FEED_CHUNK) {
            let mut frames: BoundedVec<FrameBytes, { FEED_CHUNK / MIN_FRAME + 1 }> =
                BoundedVec::new();
            for event in self.decoder.feed(chunk) {
                match event {
                    Event::Frame { frame, .. } => {
                        // Cannot fail: a chunk completes at most one frame
                        // per MIN_FRAME bytes, plus the one it started in.
                        let _ = frames.push(frame.into_inner());
                    }
                    Event::Skipped(skip) => push_event(
                        &mut self.events,
                        &mut self.dropped_events,
                        ArmEvent::Skipped(skip),
                    ),
                }
            }
            for frame in frames {
                self.on_frame(now, frame);
            }
        }
        self.pump(now);
    }

    /// The port was lost (`up = false`) or reopened (`up = true`).
    pub fn handle_link(&mut self, now: Instant, up: bool) {
        if up == self.link_up {
            return;
        }
        self.link_up = up;
        if up {
            self.decoder = Decoder::new();
            self.event(ArmEvent::LinkRestored);
            self.pump(now);
            return;
        }
        self.event(ArmEvent::LinkLost);
        self.transmit = None;
        if let Some(in_flight) = self.in_flight.take() {
            // The frame may or may not have left: treat it as unanswered.
            self.no_reply(now, in_flight);
        }
    }

    /// Call when `poll_timeout()` has passed (calling early is harmless).
    pub fn handle_timeout(&mut self, now: Instant) {
        if let Some(in_flight) = self.in_flight.take_if(|f| now >= f.deadline) {
            self.no_reply(now, in_flight);
        }
        if let Some(late) = self.tracked.iter().find(|t| now >= t.deadline) {
            let op = late.op;
            self.fault(now, Fault::MotionDeadline { op });
        }
        if let Some(r) = self
            .reconcile
            .as_mut()
            .filter(|r| r.executed.is_none() && !r.final_poll && now >= r.deadline)
        {
            // Everything before it should be done: one more index read
            // (over a live link) decides.
            r.final_poll = true;
            self.next_index_poll = Some(now);
        }
        self.schedule_polls(now);
        self.pump(now);
    }

    /// The next frame to write to the port.
    pub fn poll_transmit(&mut self) -> Option<FrameBytes> {
        self.transmit.take()
    }

    /// When `handle_timeout` must be called next.
    pub fn poll_timeout(&self) -> Option<Instant> {
        let polling = self.link_up && self.in_flight.is_none();
        [
            self.in_flight.as_ref().map(|f| f.deadline),
            self.tracked.iter().map(|t| t.deadline).min(),
            self.reconcile
                .as_ref()
                .filter(|r| r.executed.is_none() && !r.final_poll)
                .map(|r| r.deadline),
            self.next_index_poll.filter(|_| polling),
            self.next_alarm_poll.filter(|_| polling),
        ]
        .into_iter()
        .flatten()
        .min()
    }

    pub fn poll_event(&mut self) -> Option<ArmEvent> {
        self.events.pop_front()
    }

    fn event(&mut self, event: ArmEvent) {
        push_event(&mut self.events, &mut self.dropped_events, event);
    }

    /// Starts the next job if nothing is in flight.
    fn pump(&mut self, now: Instant) {
        if self.in_flight.is_some() || !self.link_up {
            return;
        }
        let job = match self.internal.pop_front() {
            Some(job) => job,
            None => {
                let Some(next) = self.user.front() else {
                    return;
                };
                if next.request.queued {
                    // One unresolved queued write at a time, within the
                    // tracking capacity, and only once the last index is
                    // known (it is what a lost reply is reconciled against).
                    if self.reconcile.is_some() || self.tracked.is_full() {
                        return;
                    }
                    if self.last_index.is_none() {
                        self.send(
                            now,
                            poll(Command::GetQueueCurrentIndex, Purpose::PollIndex),
                            1,
                        );
                        return;
                    }
                }
                match self.user.pop_front() {
                    Some(job) => job,
                    None => return,
                }
            }
        };
        self.send(now, job, 1);
    }

    fn send(&mut self, now: Instant, job: Job, attempt: u32) {
        match job.request.encode() {
            Ok(frame) => {
                let wait = if job.request.command.is_write() {
                    self.timeouts.write_reply
                } else {
                    self.timeouts.reply
                };
                self.transmit = Some(frame);
                self.in_flight = Some(InFlight {
                    job,
                    deadline: now + wait,
                    attempt,
                });
            }
            // Cannot happen: every Command fits a frame (strings are capped
            // at MAX_STRING_LEN). Refuse rather than panic.
            Err(_) => {
                if let Purpose::User { op, .. } = job.purpose {
                    self.event(ArmEvent::Rejected {
                        op,
                        why: Rejection::Busy,
                    });
                }
            }
        }
    }

    fn no_reply(&mut self, now: Instant, in_flight: InFlight) {
        let InFlight { job, attempt, .. } = in_flight;
        match job.purpose {
            Purpose::User {
                op,
                expected: Some(expected),
            } => {
                // At most once: never re-send, find out instead.
                let base = self.last_index.unwrap_or(0);
                let deadline = self.queued_deadline(now, &job.request, expected);
                self.reconcile = Some(Reconcile {
                    op,
                    request: job.request,
                    base,
                    deadline,
                    final_poll: false,
                    executed: None,
                });
                self.next_index_poll = Some(now);
                self.schedule_polls(now);
            }
            // Stopping must not give up; it waits for the link if need be.
            Purpose::SafeStop => self.retry(now, job, attempt + 1),
            _ if attempt < self.timeouts.attempts => self.retry(now, job, attempt + 1),
            purpose => {
                if let Purpose::User { op, .. } = purpose {
                    self.event(ArmEvent::Aborted { op });
                }
                let command = job.request.command.name();
                self.fault(now, Fault::NoReply { command });
            }
        }
    }

    fn retry(&mut self, now: Instant, job: Job, attempt: u32) {
        if self.link_up {
            self.send(now, job, attempt);
        } else if self.internal.push_front(job.clone()).is_err() {
            // Full of polls: a safe-stop frame replaces the oldest.
            self.internal.pop_back();
            let _ = self.internal.push_front(job);
        }
    }

    /// Deadline of a queued command accepted (or lost) now: after the ones
    /// before it, its expected duration with slack.
    fn queued_deadline(&mut self, now: Instant, request: &Request, expected: Duration) -> Instant {
        let budget = if matches!(request.command, Command::Home(_)) {
            self.timeouts.home.max(expected)
        } else {
            expected.mul_f64(self.timeouts.motion_factor) + self.timeouts.motion_margin
        };
        let start = self.queue_deadline.map_or(now, |d| d.max(now));
        let deadline = start + budget;
        self.queue_deadline = Some(deadline);
        deadline
    }

    fn on_frame(&mut self, now: Instant, frame: FrameBytes) {
        let parsed =
            firmware_protocol::Frame::new_checked(&frame[..]).and_then(|f| Reply::parse(&f));
        let Ok(reply) = parsed else {
            self.event(ArmEvent::Ignored { frame });
            return;
        };
        if let Some(in_flight) = self.in_flight.take_if(|f| reply.answers(&f.job.request)) {
            self.complete(now, in_flight.job, reply);
            return;
        }
        // A late reply to the lost queued write settles it at once.
        let late = self
            .reconcile
            .as_ref()
            .is_some_and(|r| r.executed.is_none() && reply.answers(&r.request));
        if let (true, Reply::Queued { index, .. }) = (late, &reply) {
            self.last_index = Some(self.last_index.map_or(*index, |i| i.max(*index)));
            if let Some(r) = self.reconcile.as_mut() {
                r.base = index.saturating_sub(1);
            }
            return;
        }
        self.event(ArmEvent::Ignored { frame });
    }

    fn complete(&mut self, now: Instant, job: Job, reply: Reply) {
        match (job.purpose, reply) {
            (
                Purpose::User {
                    op,
                    expected: Some(expected),
                },
                Reply::Queued { index, .. },
            ) => {
                self.last_index = Some(self.last_index.map_or(index, |i| i.max(index)));
                let deadline = self.queued_deadline(now, &job.request, expected);
                // pump() only sends a queued write while there is room.
                let _ = self.tracked.push(Tracked {
                    op,
                    index,
                    deadline,
                });
                self.event(ArmEvent::Queued { op, index });
                self.next_index_poll
                    .get_or_insert(now + self.timeouts.index_poll);
            }
            (Purpose::User { op, .. }, reply) => self.event(ArmEvent::Reply { op, reply }),
            (Purpose::PollIndex, Reply::QueueCurrentIndex(current)) => {
                self.on_current_index(now, current)
            }
            (Purpose::PollAlarms, Reply::Alarms(alarms)) => {
                self.next_alarm_poll = Some(now + self.timeouts.alarm_poll);
                if !alarms.is_empty() && self.state == State::Normal {
                    self.event(ArmEvent::Alarms(alarms));
                    self.fault(now, Fault::Alarm(alarms));
                }
            }
            (Purpose::ReconcilePose, Reply::Pose(pose)) => self.finish_reconcile(now, pose),
            (Purpose::SafeStop, _) if job.request.command == Command::QueueClear => {
                // The queue is empty now; some firmware restarts its
                // numbering after a clear, so forget the indices.
                self.last_index = None;
                self.queue_deadline = None;
                self.event(ArmEvent::SafeStopped);
            }
            // The force-stop ack; and answers() matched ID and ctrl, so no
            // other combination arrives.
            _ => {}
        }
    }

    fn on_current_index(&mut self, now: Instant, current: u64) {
        if self.last_index.is_none_or(|last| current > last) {
            self.last_index = Some(current);
        }
        let mut done: BoundedVec<Tracked, MAX_TRACKED> = BoundedVec::new();
        self.tracked.retain(|t| {
            if t.index <= current {
                let _ = done.push(*t);
                false
            } else {
                true
            }
        });
        for t in done {
            self.event(ArmEvent::Done {
                op: t.op,
                index: t.index,
            });
        }
        let verdict = match &self.reconcile {
            Some(r) if r.executed.is_none() && current > r.base => Some(true),
            Some(r) if r.executed.is_none() && r.final_poll => Some(false),
            _ => None,
        };
        if let Some(executed) = verdict {
            self.decide_reconcile(now, executed);
        }
        if self.tracked.is_empty() && self.reconcile.is_none() {
            self.queue_deadline = None;
        }
        self.next_index_poll = Some(now + self.timeouts.index_poll);
    }

    fn decide_reconcile(&mut self, now: Instant, executed: bool) {
        if let Some(r) = self.reconcile.as_mut() {
            r.executed = Some(executed);
        }
        let job = poll(Command::GetPose, Purpose::ReconcilePose);
        self.push_internal(job);
        self.pump(now);
    }

    fn finish_reconcile(&mut self, now: Instant, pose: Pose) {
        let Some(r) = self.reconcile.take() else {
            return;
        };
        let executed = r.executed.unwrap_or(false);
        self.event(ArmEvent::Reconciled {
            op: r.op,
            executed,
            pose,
        });
        if executed && !at_target(&r.request.command, &pose) {
            self.fault(now, Fault::Unreconciled { op: r.op });
        }
    }

    fn schedule_polls(&mut self, now: Instant) {
        let due = |at: Option<Instant>| at.is_some_and(|t| now >= t);
        let watching = !self.tracked.is_empty()
            || self
                .reconcile
                .as_ref()
                .is_some_and(|r| r.executed.is_none());
        if watching && due(self.next_index_poll) && !self.pending(&Purpose::PollIndex) {
            self.push_internal(poll(Command::GetQueueCurrentIndex, Purpose::PollIndex));
            self.next_index_poll = None;
        }
        let alarms_due = self.active && self.state == State::Normal && due(self.next_alarm_poll);
        if alarms_due && !self.pending(&Purpose::PollAlarms) {
            self.push_internal(poll(Command::GetAlarms, Purpose::PollAlarms));
            self.next_alarm_poll = None;
        }
    }

    fn pending(&self, purpose: &Purpose) -> bool {
        self.internal.iter().any(|j| &j.purpose == purpose)
            || self
                .in_flight
                .as_ref()
                .is_some_and(|f| &f.job.purpose == purpose)
    }

    fn push_internal(&mut self, job: Job) {
        // At most one of each poll is pending, so there is room.
        let _ = self.internal.push_back(job);
    }

    /// Enters Fault (once) and performs the safe stop: force-stop the
    /// arm's queue, clear it, and drop everything not yet done. The suction
    /// cup and gripper are left alone, so a held workpiece stays held.
    fn fault(&mut self, now: Instant, fault: Fault) {
        self.event(ArmEvent::Fault(fault));
        if self.state == State::Faulted {
            return;
        }
        self.state = State::Faulted;
        let mut aborted: BoundedVec<OpId, { MAX_PENDING + MAX_TRACKED + 2 }> = BoundedVec::new();
        for job in self.user.iter() {
            if let Purpose::User { op, .. } = job.purpose {
                let _ = aborted.push(op);
            }
        }
        self.user.clear();
        for t in self.tracked.drain(..) {
            let _ = aborted.push(t.op);
        }
        if let Some(r) = self.reconcile.take() {
            let _ = aborted.push(r.op);
        }
        if let Some(InFlight {
            job:
                Job {
                    purpose: Purpose::User { op, .. },
                    ..
                },
            ..
        }) = self.in_flight
        {
            let _ = aborted.push(op);
            self.in_flight = None;
            self.transmit = None;
        }
        for op in aborted {
            self.event(ArmEvent::Aborted { op });
        }
        self.internal.clear();
        self.next_index_poll = None;
        self.next_alarm_poll = None;
        self.push_internal(poll(Command::QueueForceStop, Purpose::SafeStop));
        self.push_internal(poll(Command::QueueClear, Purpose::SafeStop));
        self.pump(now);
    }
}

fn push_event(events: &mut Deque<ArmEvent, MAX_EVENTS>, dropped: &mut u64, event: ArmEvent) {
    if events.push_back(event).is_err() {
        *dropped += 1;
    }
}

fn poll(command: Command, purpose: Purpose) -> Job {
    Job {
        request: Request::immediate(command),
        purpose,
    }
}

/// Whether `pose` is where `command` goes. Only absolute Cartesian moves
/// have a target to compare; any other command passes.
fn at_target(command: &Command, pose: &Pose) -> bool {
    match command {
        Command::Ptp(PtpCmd { mode, x, y, z, .. })
            if !mode.is_joint() && !mode.is_incremental() =>
        {
            let d = [pose.x - x, pose.y - y, pose.z - z];
            d.iter().map(|v| v * v).sum::<f32>().sqrt() <= RECONCILE_TOLERANCE_MM
        }
        _ => true,
    }
}

#[cfg(test)]
mod tests;
