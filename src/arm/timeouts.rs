//! The driver's timing parameters.
use std::time::Duration;

/// Timeouts and poll periods of the driver. The defaults follow DobotLink
/// (the official client) where it has a value; `pickcell run` fills every
/// field from the configuration's `[arm.timeouts]`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ArmTimeouts {
    /// How long a reply may take. DobotLink waits 400 ms, the DLL 3000 ms;
    /// our replies come from the firmware's command handler, not the motion.
    pub reply: Duration,
    /// How long the reply to a write (a set, a queued command) may take.
    pub write_reply: Duration,
    /// Attempts for a read or an immediate (idempotent) set before the link
    /// counts as dead. Queued writes get exactly one.
    pub attempts: u32,
    /// A queued command's deadline is its expected duration times this
    /// factor, plus `motion_margin`, after the commands queued before it.
    pub motion_factor: f64,
    pub motion_margin: Duration,
    /// SetHOMECmd's duration is undocumented; DobotLink allows 30 s on a
    /// Magician.
    pub home: Duration,
    /// How often the queue index is read while anything is queued
    /// (DobotLink: 200 ms).
    pub index_poll: Duration,
    /// How often the alarm state is read while the driver is active.
    pub alarm_poll: Duration,
    /// Wait between attempts to reopen a lost serial port.
    pub reconnect: Duration,
}

impl Default for ArmTimeouts {
    fn default() -> ArmTimeouts {
        ArmTimeouts {
            reply: Duration::from_millis(400),
            write_reply: Duration::from_millis(400),
            attempts: 3,
            motion_factor: 2.0,
            motion_margin: Duration::from_secs(2),
            home: Duration::from_secs(30),
            index_poll: Duration::from_millis(100),
            alarm_poll: Duration::from_millis(500),
            reconnect: Duration::from_secs(1),
        }
    }
}

impl ArmTimeouts {
    /// The longest an immediate command can take before the driver gives
    /// up on it: every attempt's reply timeout, and one more for the queue
    /// index read that may go first.
    pub fn call_budget(&self) -> Duration {
        self.reply.max(self.write_reply) * (self.attempts + 1)
    }
}
