//! sd_notify(3) messages to the service manager. Outside systemd (no
//! NOTIFY_SOCKET) each call does nothing, so the same binary runs on a
//! terminal unchanged.

use std::io;

use sd_notify::NotifyState;

/// READY=1: the service is up. For `pickcell run` that means the arm and
/// the frames have been verified, not merely that the process started.
pub fn ready(status: &str) -> io::Result<()> {
    sd_notify::notify(&[NotifyState::Ready, NotifyState::Status(status)])
}

/// STATUS=: one line for `systemctl status`.
pub fn status(status: &str) -> io::Result<()> {
    sd_notify::notify(&[NotifyState::Status(status)])
}

/// STOPPING=1: a stop has begun (the safe stop runs after this).
pub fn stopping(status: &str) -> io::Result<()> {
    sd_notify::notify(&[NotifyState::Stopping, NotifyState::Status(status)])
}
