//! The console's command language: one command per line, words separated
//! by blanks, command names in any case.
//!
//! ```text
//! status | pause | resume | ack | home | stop | log [N] | config | help
//! login PIN | logout
//! ```

use std::fmt;

/// Records `log` shows when no count is given.
pub const DEFAULT_LOG_COUNT: u16 = 10;
/// The most records one `log` shows.
pub const MAX_LOG_COUNT: u16 = 1000;

#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Command {
    Status,
    Pause,
    Resume,
    Ack,
    Home,
    Stop,
    Log { count: u16 },
    Config,
    Help,
    Login { pin: String },
    Logout,
}

impl Command {
    /// The command's word, as in [`COMMANDS`].
    pub fn word(&self) -> &'static str {
        match self {
            Command::Status => "status",
            Command::Pause => "pause",
            Command::Resume => "resume",
            Command::Ack => "ack",
            Command::Home => "home",
            Command::Stop => "stop",
            Command::Log { .. } => "log",
            Command::Config => "config",
            Command::Help => "help",
            Command::Login { .. } => "login",
            Command::Logout => "logout",
        }
    }
}

/// Every command word with its arguments and what it does, for `help`.
pub const COMMANDS: [(&str, &str, &str); 11] = [
    ("status", "", "cell state, counts and faults"),
    ("pause", "", "stop at the next safe point"),
    ("resume", "", "continue after pause"),
    ("ack", "", "acknowledge the fault after safe stop"),
    ("home", "", "home the arm"),
    ("stop", "", "safe stop now"),
    ("log", " [N]", "the last N production records (default 10)"),
    ("config", "", "the effective configuration"),
    ("help", "", "this list"),
    ("login", " PIN", "log in as technician"),
    ("logout", "", "log out"),
];

/// A line that is not a command, with the 1-based column of the bad word.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("column {column}: {}{problem}", word.as_ref().map(|w| format!("\"{w}\": ")).unwrap_or_default())]
pub struct ParseError {
    pub column: usize,
    /// The offending word; None when a word is missing.
    pub word: Option<String>,
    pub problem: Problem,
}

#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Problem {
    UnknownCommand,
    Missing(&'static str),
    Unexpected,
    BadCount,
}

impl fmt::Display for Problem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Problem::UnknownCommand => f.write_str("unknown command (try \"help\")"),
            Problem::Missing(what) => write!(f, "missing {what}"),
            Problem::Unexpected => f.write_str("unexpected word"),
            Problem::BadCount => write!(f, "not a record count from 1 to {MAX_LOG_COUNT}"),
        }
    }
}

/// Parses one line; a blank line is `Ok(None)`.
pub fn parse(line: &str) -> Result<Option<Command>, ParseError> {
    let mut words = words(line);
    let Some((column, verb)) = words.next() else {
        return Ok(None);
    };
    let error = |column, word: Option<&str>, problem| ParseError {
        column,
        word: word.map(str::to_owned),
        problem,
    };
    let end = line.chars().count() + 1;
    let command = match verb.to_ascii_lowercase().as_str() {
        "status" => Command::Status,
        "pause" => Command::Pause,
        "resume" => Command::Resume,
        "ack" => Command::Ack,
        "home" => Command::Home,
        "stop" => Command::Stop,
        "config" => Command::Config,
        "help" => Command::Help,
        "logout" => Command::Logout,
        "log" => match words.next() {
            None => Command::Log {
                count: DEFAULT_LOG_COUNT,
            },
            Some((column, word)) => match word.parse::<u16>() {
                Ok(count) if (1..=MAX_LOG_COUNT).contains(&count) => Command::Log { count },
                _ => return Err(error(column, Some(word), Problem::BadCount)),
            },
        },
        "login" => match words.next() {
            None => return Err(error(end, None, Problem::Missing("PIN"))),
            Some((_, pin)) => Command::Login {
                pin: pin.to_owned(),
            },
        },
        _ => return Err(error(column, Some(verb), Problem::UnknownCommand)),
    };
    if let Some((column, word)) = words.next() {
        // Never echo what follows a PIN: it may be the PIN mistyped.
        let word = (!matches!(command, Command::Login { .. })).then_some(word);
        return Err(error(column, word, Problem::Unexpected));
    }
    Ok(Some(command))
}

/// The blank-separated words of `line` with their 1-based columns.
fn words(line: &str) -> impl Iterator<Item = (usize, &str)> {
    let mut rest = line.char_indices().peekable();
    std::iter::from_fn(move || {
        while rest.next_if(|(_, c)| c.is_whitespace()).is_some() {}
        let &(start, _) = rest.peek()?;
        let mut end = line.len();
        while let Some(&(i, c)) = rest.peek() {
            if c.is_whitespace() {
                end = i;
                break;
            }
            rest.next();
        }
        let column = line[..start].chars().count() + 1;
        Some((column, &line[start..end]))
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn err(line: &str) -> String {
        parse(line).unwrap_err().to_string()
    }

    #[test]
    fn every_command_parses() {
        let cases = [
            ("status", Command::Status),
            ("pause", Command::Pause),
            ("resume", Command::Resume),
            ("ack", Command::Ack),
            ("home", Command::Home),
            ("stop", Command::Stop),
            ("config", Command::Config),
            ("help", Command::Help),
            ("logout", Command::Logout),
            ("log", Command::Log { count: 10 }),
            ("log 25", Command::Log { count: 25 }),
            ("login 2468", Command::Login { pin: "2468".into() }),
        ];
        let count = cases.len();
        for (line, command) in cases {
            assert!(COMMANDS.iter().any(|(word, ..)| *word == command.word()));
            assert_eq!(parse(line), Ok(Some(command)), "{line}");
        }
        // `log` appears twice above.
        assert_eq!(COMMANDS.len(), count - 1);
    }

    #[test]
    fn case_and_blanks_do_not_matter() {
        assert_eq!(parse("  STATUS \r"), Ok(Some(Command::Status)));
        assert_eq!(parse("\tLog\t 3"), Ok(Some(Command::Log { count: 3 })));
    }

    #[test]
    fn a_blank_line_is_nothing() {
        assert_eq!(parse(""), Ok(None));
        assert_eq!(parse("   \t"), Ok(None));
    }

    #[test]
    fn errors_name_the_word_and_its_column() {
        assert_eq!(
            err("  stauts"),
            "column 3: \"stauts\": unknown command (try \"help\")"
        );
        assert_eq!(
            err("log many"),
            "column 5: \"many\": not a record count from 1 to 1000"
        );
        assert_eq!(
            err("log 0"),
            "column 5: \"0\": not a record count from 1 to 1000"
        );
        assert_eq!(
            err("log 1001"),
            "column 5: \"1001\": not a record count from 1 to 1000"
        );
        assert_eq!(err("home now"), "column 6: \"now\": unexpected word");
        assert_eq!(err("login"), "column 6: missing PIN");
        assert_eq!(err("stop ünd"), "column 6: \"ünd\": unexpected word");
    }

    #[test]
    fn a_word_after_the_pin_is_not_echoed() {
        assert_eq!(err("login 24 68"), "column 10: unexpected word");
    }
}
