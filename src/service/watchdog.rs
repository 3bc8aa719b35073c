//! The systemd watchdog (WatchdogSec=). The control loop calls
//! [`Watchdog::healthy`] once per cycle, and only while it is healthy: a
//! loop that hangs or sits in a fault it cannot handle stops pinging, and
//! systemd restarts the service.

use std::io;
use std::time::{Duration, Instant};

use sd_notify::NotifyState;

#[derive(Debug)]
pub struct Watchdog {
    /// How often to ping: half of systemd's timeout, as sd_watchdog_enabled(3)
    /// advises. None when the service manager set no watchdog.
    period: Option<Duration>,
    last_ping: Option<Instant>,
}

impl Watchdog {
    /// The watchdog systemd configured for this process (WATCHDOG_USEC and
    /// WATCHDOG_PID), if any.
    pub fn from_env() -> Watchdog {
        Watchdog::with_timeout(sd_notify::watchdog_enabled())
    }

    /// A watchdog with the given systemd timeout (None: disabled).
    pub fn with_timeout(timeout: Option<Duration>) -> Watchdog {
        Watchdog {
            period: timeout.map(|t| t / 2),
            last_ping: None,
        }
    }

    /// How often [`Watchdog::healthy`] must be called at least, if a
    /// watchdog is set.
    pub fn period(&self) -> Option<Duration> {
        self.period
    }

    /// Reports a healthy cycle at `now`; sends WATCHDOG=1 when a ping is due.
    /// Returns whether it sent one.
    pub fn healthy(&mut self, now: Instant) -> io::Result<bool> {
        if !self.due(now) {
            return Ok(false);
        }
        sd_notify::notify(&[NotifyState::Watchdog])?;
        self.last_ping = Some(now);
        Ok(true)
    }

    fn due(&self, now: Instant) -> bool {
        match (self.period, self.last_ping) {
            (None, _) => false,
            (Some(_), None) => true,
            (Some(period), Some(last)) => now.duration_since(last) >= period,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pings_at_half_the_timeout() {
        // Without NOTIFY_SOCKET the notification itself is a no-op.
        let mut dog = Watchdog::with_timeout(Some(Duration::from_secs(10)));
        assert_eq!(dog.period(), Some(Duration::from_secs(5)));
        let t0 = Instant::now();
        assert!(dog.healthy(t0).unwrap());
        assert!(!dog.healthy(t0 + Duration::from_secs(4)).unwrap());
        assert!(dog.healthy(t0 + Duration::from_secs(5)).unwrap());
        assert!(!dog.healthy(t0 + Duration::from_secs(9)).unwrap());
        assert!(dog.healthy(t0 + Duration::from_secs(11)).unwrap());
    }

    #[test]
    fn without_a_watchdog_nothing_is_sent() {
        let mut dog = Watchdog::with_timeout(None);
        assert_eq!(dog.period(), None);
        assert!(!dog.healthy(Instant::now()).unwrap());
    }
}
