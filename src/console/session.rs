//! One technician's session on the console, without I/O: the caller feeds
//! each line with the time it arrived and gets the reply lines and the
//! actions asked of the cell. The caller writes the replies to the TTY,
//! hands the actions to the cell, and answers the `Show*` actions with the
//! cell's own lines.
//!
//! Commands that can lead to motion or clear a fault (resume, home, ack)
//! need a login. Pause and stop do not: they only make the cell safer, and
//! refusing a stop to someone without the PIN is never the safe choice.

use std::time::{Duration, Instant};

use super::auth;
use super::parser::{self, Command, COMMANDS};

/// A logged-in session that sees no line for this long is logged out.
pub const IDLE_LOGOUT: Duration = Duration::from_secs(10 * 60);
/// Wrong PINs in a row before logins are refused for [`LOCKOUT`].
pub const MAX_FAILED_LOGINS: u32 = 3;
/// How long logins are refused after too many wrong PINs.
pub const LOCKOUT: Duration = Duration::from_secs(60);

/// What the session asks of the cell.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Action {
    Pause,
    Resume,
    AcknowledgeFault,
    Home,
    SafeStop,
    ShowStatus,
    ShowLog { count: u16 },
    ShowConfig,
}

/// The session's answer to one line.
#[derive(Debug, Default, PartialEq, Eq)]
pub struct Response {
    pub lines: Vec<String>,
    pub actions: Vec<Action>,
}

impl Response {
    fn say(line: impl Into<String>) -> Response {
        Response {
            lines: vec![line.into()],
            actions: Vec::new(),
        }
    }

    fn act(line: impl Into<String>, action: Action) -> Response {
        Response {
            lines: vec![line.into()],
            actions: vec![action],
        }
    }
}

#[derive(Debug)]
pub struct Session {
    pin_hash: String,
    /// The last line of a logged-in technician; None when logged out.
    logged_in_at: Option<Instant>,
    failed_logins: u32,
    locked_until: Option<Instant>,
}

/// Whether the command `word` needs a technician logged in.
fn needs_login(word: &str) -> bool {
    matches!(word, "resume" | "home" | "ack")
}

impl Session {
    /// A logged-out session that checks PINs against `pin_hash`.
    pub fn new(pin_hash: String) -> Session {
        Session {
            pin_hash,
            logged_in_at: None,
            failed_logins: 0,
            locked_until: None,
        }
    }

    /// Whether a technician is logged in at `now`.
    pub fn logged_in(&self, now: Instant) -> bool {
        self.logged_in_at
            .is_some_and(|at| now.saturating_duration_since(at) < IDLE_LOGOUT)
    }

    /// Handles one line that arrived at `now`.
    pub fn handle_line(&mut self, line: &str, now: Instant) -> Response {
        let idle_logout = self.logged_in_at.is_some() && !self.logged_in(now);
        if idle_logout {
            self.logged_in_at = None;
        }
        let mut response = match parser::parse(line) {
            Ok(None) => Response::default(),
            Ok(Some(command)) => self.handle(command, now),
            Err(err) => Response::say(format!("error: {err}")),
        };
        if idle_logout {
            response
                .lines
                .insert(0, "note: logged out after being idle".to_owned());
        }
        if self.logged_in_at.is_some() {
            self.logged_in_at = Some(now);
        }
        response
    }

    fn handle(&mut self, command: Command, now: Instant) -> Response {
        if needs_login(command.word()) && self.logged_in_at.is_none() {
            return Response::say("error: log in first: login PIN");
        }
        match command {
            Command::Status => Response {
                lines: Vec::new(),
                actions: vec![Action::ShowStatus],
            },
            Command::Log { count } => Response {
                lines: Vec::new(),
                actions: vec![Action::ShowLog { count }],
            },
            Command::Config => Response {
                lines: Vec::new(),
                actions: vec![Action::ShowConfig],
            },
            Command::Pause => Response::act("ok: pausing at the next safe point", Action::Pause),
            Command::Stop => Response::act("ok: safe stop", Action::SafeStop),
            Command::Resume => Response::act("ok: resuming", Action::Resume),
            Command::Home => Response::act("ok: homing", Action::Home),
            Command::Ack => Response::act("ok: fault acknowledged", Action::AcknowledgeFault),
            Command::Help => Response {
                lines: COMMANDS
                    .iter()
                    .map(|(word, args, what)| {
                        let login = if needs_login(word) { " (login)" } else { "" };
                        format!("{:<12} {what}{login}", format!("{word}{args}"))
                    })
                    .collect(),
                actions: Vec::new(),
            },
            Command::Login { pin } => self.login(&pin, now),
            Command::Logout => {
                self.logged_in_at = None;
                Response::say("ok: logged out")
            }
        }
    }

    fn login(&mut self, pin: &str, now: Instant) -> Response {
        if let Some(until) = self.locked_until {
            if now < until {
                let left = until.duration_since(now).as_secs() + 1;
                return Response::say(format!("error: too many wrong PINs, try again in {left} s"));
            }
            self.locked_until = None;
            self.failed_logins = 0;
        }
        if auth::verify(pin, &self.pin_hash) {
            self.failed_logins = 0;
            self.logged_in_at = Some(now);
            return Response::say("ok: logged in");
        }
        self.logged_in_at = None;
        self.failed_logins += 1;
        if self.failed_logins >= MAX_FAILED_LOGINS {
            self.locked_until = Some(now + LOCKOUT);
            return Response::say(format!(
                "error: wrong PIN; logins refused for {} s",
                LOCKOUT.as_secs()
            ));
        }
        Response::say("error: wrong PIN")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::OnceLock;

    const PIN: &str = "2468";

    fn hash() -> String {
        // Argon2 is slow on purpose; hash once for all tests.
        static HASH: OnceLock<String> = OnceLock::new();
        HASH.get_or_init(|| auth::hash_pin(PIN)).clone()
    }

    fn at(t0: Instant, secs: u64) -> Instant {
        t0 + Duration::from_secs(secs)
    }

    #[test]
    fn motion_and_fault_clearing_need_a_login() {
        let t0 = Instant::now();
        let mut session = Session::new(hash());
        for line in ["resume", "home", "ack"] {
            let response = session.handle_line(line, t0);
            assert_eq!(response.lines, ["error: log in first: login PIN"], "{line}");
            assert!(response.actions.is_empty(), "{line}");
        }
        assert_eq!(
            session.handle_line("login 2468", t0).lines,
            ["ok: logged in"]
        );
        assert_eq!(session.handle_line("resume", t0).actions, [Action::Resume]);
        assert_eq!(session.handle_line("home", t0).actions, [Action::Home]);
        assert_eq!(
            session.handle_line("ack", t0).actions,
            [Action::AcknowledgeFault]
        );
        assert_eq!(session.handle_line("logout", t0).lines, ["ok: logged out"]);
        assert!(session.handle_line("resume", t0).actions.is_empty());
    }

    #[test]
    fn stopping_and_looking_need_no_login() {
        let t0 = Instant::now();
        let mut session = Session::new(hash());
        let cases = [
            ("pause", Action::Pause),
            ("stop", Action::SafeStop),
            ("status", Action::ShowStatus),
            ("log", Action::ShowLog { count: 10 }),
            ("log 3", Action::ShowLog { count: 3 }),
            ("config", Action::ShowConfig),
        ];
        for (line, action) in cases {
            assert_eq!(session.handle_line(line, t0).actions, [action], "{line}");
        }
    }

    #[test]
    fn help_lists_every_command_and_marks_the_login_ones() {
        let mut session = Session::new(hash());
        let lines = session.handle_line("help", Instant::now()).lines;
        assert_eq!(lines.len(), COMMANDS.len());
        assert!(lines.iter().any(|l| l.starts_with("log [N]")));
        let marked: Vec<_> = lines
            .iter()
            .filter(|l| l.ends_with("(login)"))
            .map(|l| l.split_whitespace().next().unwrap())
            .collect();
        assert_eq!(marked, ["resume", "ack", "home"]);
    }

    #[test]
    fn a_bad_line_is_answered_with_the_parsers_error() {
        let mut session = Session::new(hash());
        let response = session.handle_line("hmoe", Instant::now());
        assert_eq!(
            response.lines,
            ["error: column 1: \"hmoe\": unknown command (try \"help\")"]
        );
        assert!(response.actions.is_empty());
        assert_eq!(session.handle_line("", Instant::now()), Response::default());
    }

    #[test]
    fn an_idle_technician_is_logged_out() {
        let t0 = Instant::now();
        let mut session = Session::new(hash());
        session.handle_line("login 2468", t0);
        // Activity keeps the login alive.
        session.handle_line("status", at(t0, 500));
        assert!(session.logged_in(at(t0, 1000)));
        let response = session.handle_line("home", at(t0, 500 + IDLE_LOGOUT.as_secs()));
        assert_eq!(
            response.lines,
            [
                "note: logged out after being idle",
                "error: log in first: login PIN"
            ]
        );
        assert!(response.actions.is_empty());
    }

    #[test]
    fn wrong_pins_lock_logins_out_for_a_while() {
        let t0 = Instant::now();
        let mut session = Session::new(hash());
        assert_eq!(
            session.handle_line("login 1111", t0).lines,
            ["error: wrong PIN"]
        );
        assert_eq!(
            session.handle_line("login 1112", t0).lines,
            ["error: wrong PIN"]
        );
        assert_eq!(
            session.handle_line("login 1113", t0).lines,
            ["error: wrong PIN; logins refused for 60 s"]
        );
        // Even the right PIN is refused during the lockout.
        assert_eq!(
            session.handle_line("login 2468", at(t0, 30)).lines,
            ["error: too many wrong PINs, try again in 31 s"]
        );
        assert!(!session.logged_in(at(t0, 30)));
        assert_eq!(
            session.handle_line("login 2468", at(t0, 60)).lines,
            ["ok: logged in"]
        );
    }

    #[test]
    fn a_wrong_pin_logs_out() {
        let t0 = Instant::now();
        let mut session = Session::new(hash());
        session.handle_line("login 2468", t0);
        session.handle_line("login 9999", t0);
        assert!(!session.logged_in(t0));
    }
}
