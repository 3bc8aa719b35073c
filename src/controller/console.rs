//! The controller's answers to the maintenance console: the cell's state
//! after a command, the status, the production log and the configuration.

use std::fmt::Write;
use std::path::Path;

use crate::cell::{Cell, State, ToolKind};
use crate::config::Config;
use crate::service::production_log::Totals;

/// The cell's state, with its fault or a pause that is still pending.
pub(super) fn state_line(cell: &Cell) -> String {
    let mut line = format!("state: {:?}", cell.state());
    match cell.fault() {
        Some(cause) if cell.state() == State::Fault => {
            let _ = write!(line, " ({cause:?}; ack after login to clear)");
        }
        _ => {}
    }
    if cell.pause_pending() {
        line.push_str(" (pausing at the next safe point)");
    }
    line
}

/// `status`: state, this run's counts, what is held, the log's totals.
pub(super) fn status(cell: &Cell, totals: Totals, in_view: u16) -> Vec<String> {
    let c = cell.counts();
    let holding = match cell.holding() {
        None => "nothing",
        Some(ToolKind::Suction) => "a workpiece (suction cup on)",
        Some(ToolKind::Gripper) => "a workpiece (gripper closed)",
    };
    vec![
        state_line(cell),
        format!(
            "this run: {} picked, {} failed grasps, {} skipped, {} faults, {} overruns",
            c.picks,
            c.failed_grasps,
            cell.skipped().len(),
            c.faults,
            c.overruns
        ),
        format!("in view: {in_view} workpieces; holding {holding}"),
        format!(
            "production log: {} picked, {} failed grasps, {} skipped, {} faults",
            totals.picks, totals.failed_grasps, totals.skipped, totals.faults
        ),
    ]
}

/// `log N`: the last `count` records of the production log at `path`,
/// each as `SEQ UNIX_MS RECORD` (the checksum left off).
pub(super) fn log(path: &Path, count: u16) -> Vec<String> {
    let text = match std::fs::read_to_string(path) {
        Ok(text) => text,
        Err(e) => return vec![format!("error: cannot read {}: {e}", path.display())],
    };
    let lines: Vec<&str> = text.lines().collect();
    if lines.is_empty() {
        return vec!["no production records yet".to_owned()];
    }
    let from = lines.len().saturating_sub(usize::from(count));
    lines[from..]
        .iter()
        .map(|line| {
            line.rsplit_once(' ')
                .map_or(*line, |(body, _crc)| body)
                .to_owned()
        })
        .collect()
}

/// `config`: the effective configuration, without the PIN hash.
pub(super) fn config(config: &Config) -> Vec<String> {
    let mut shown = config.clone();
    shown.console.pin_hash = "(not shown)".to_owned();
    shown.to_toml().lines().map(str::to_owned).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cell::{CellConfig, Command, Event, Millis};

    #[test]
    fn the_state_line_names_a_pending_pause_and_a_fault() {
        let mut cell = Cell::new(CellConfig::default(), Millis(0));
        assert_eq!(state_line(&cell), "state: Boot");
        fn home_done(cell: &mut Cell, t: u64) {
            let id = std::iter::from_fn(|| cell.poll_action())
                .find_map(|a| match a {
                    crate::cell::Action::Home { id } => Some(id),
                    _ => None,
                })
                .expect("a Home action");
            cell.handle(Millis(t), Event::CommandDone { id });
        }
        // The boot homing runs on into picking: a pause waits for it.
        cell.handle(Millis(1), Event::ArmReady { holding: None });
        cell.handle(Millis(4), Event::Console(Command::Pause));
        assert_eq!(
            state_line(&cell),
            "state: Homing (pausing at the next safe point)"
        );
        home_done(&mut cell, 5);
        assert_eq!(state_line(&cell), "state: Paused");
        cell.handle(Millis(6), Event::Console(Command::Stop));
        assert_eq!(
            state_line(&cell),
            "state: Fault (OperatorStop; ack after login to clear)"
        );
    }

    #[test]
    fn the_log_shows_the_last_records_without_their_checksums() {
        let dir = std::env::temp_dir().join(format!("pickcell-console-log-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("production.log");
        std::fs::write(
            &path,
            "1 10 {\"kind\":\"pick\"} 0badc0de\n2 20 {\"kind\":\"fault\"} 12345678\n",
        )
        .unwrap();
        assert_eq!(log(&path, 1), ["2 20 {\"kind\":\"fault\"}"]);
        assert_eq!(log(&path, 10).len(), 2);
        std::fs::write(&path, "").unwrap();
        assert_eq!(log(&path, 10), ["no production records yet"]);
        std::fs::remove_dir_all(&dir).unwrap();
        assert!(log(&path, 1)[0].starts_with("error: cannot read "));
    }

    #[test]
    fn the_config_hides_the_pin_hash() {
        let lines = config(&Config::default());
        assert!(lines.iter().any(|l| l == "pin_hash = \"(not shown)\""));
        assert!(!lines.iter().any(|l| l.contains("argon2")));
    }
}
