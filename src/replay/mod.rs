//! Record and replay of the cell state machine.
//!
//! A log is a directory of JSON-lines files `events-NNNNNN.jsonl`, written
//! by `RotatingLog`. Each file is self-contained: its first line is a
//! snapshot of the `Cell` (config included), every further line one step:
//! the event, the time it was handled at, and the actions the cell emitted.
//! Because the cell is a pure function of its state and inputs, `replay`
//! can re-run every step from the snapshot and compare the recomputed line
//! with the recorded one byte for byte.
pub mod record;

pub use record::{log_files, LogLimits, RecordError, RotatingLog};

use std::fs::File;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::cell::{Action, Cell, Event, Millis, MAX_ACTIONS};

/// One line of a log, as read back.
#[derive(Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
enum Line {
    Snapshot(Box<Cell>),
    Step(Step),
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Step {
    t: Millis,
    event: Event,
    /// Compared as bytes after re-serialising the replayed step, so only
    /// checked for shape here.
    #[serde(rename = "actions")]
    _actions: serde::de::IgnoredAny,
}

/// One line of a log, as written; the same shape as `Line`.
#[derive(Serialize)]
#[serde(rename_all = "snake_case")]
enum LineRef<'a> {
    Snapshot(&'a Cell),
    Step {
        t: Millis,
        event: &'a Event,
        actions: &'a [Action],
    },
}

#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    #[error("cannot read {path}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}:{line}: not a log line")]
    Parse {
        path: PathBuf,
        line: usize,
        source: serde_json::Error,
    },
    #[error("{path}:{line}: expected {expected}")]
    Layout {
        path: PathBuf,
        line: usize,
        expected: &'static str,
    },
}

/// Where a replay first differed from the recording.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Divergence {
    /// 0-based index of the step (event) in the file.
    pub step: usize,
    /// 1-based line number in the file.
    pub line: usize,
    pub recorded: String,
    pub replayed: String,
}

#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Outcome {
    Identical { steps: usize },
    Diverged(Divergence),
}

/// Re-run every step of one log file from its snapshot.
pub fn replay_file(path: &Path) -> Result<Outcome, ReplayError> {
    let io = |source| ReplayError::Io {
        path: path.to_owned(),
        source,
    };
    let parse = |line, text: &str| {
        serde_json::from_str::<Line>(text).map_err(|source| ReplayError::Parse {
            path: path.to_owned(),
            line,
            source,
        })
    };
    let layout = |line, expected| ReplayError::Layout {
        path: path.to_owned(),
        line,
        expected,
    };
    let mut lines = BufReader::new(File::open(path).map_err(io)?).lines();
    let first = lines
        .next()
        .ok_or_else(|| layout(1, "a snapshot line"))?
        .map_err(io)?;
    let Line::Snapshot(mut cell) = parse(1, &first)? else {
        return Err(layout(1, "a snapshot line"));
    };
    let mut steps = 0;
    let mut replayed = Vec::new();
    for (step, text) in lines.enumerate() {
        let line = step + 2;
        let text = text.map_err(io)?;
        let Line::Step(recorded) = parse(line, &text)? else {
            return Err(layout(line, "a step line"));
        };
        cell.handle(recorded.t, recorded.event);
        let actions: heapless::Vec<Action, MAX_ACTIONS> =
            std::iter::from_fn(|| cell.poll_action()).collect();
        replayed.clear();
        write_step(&mut replayed, recorded.t, &recorded.event, &actions);
        if replayed != text.as_bytes() {
            return Ok(Outcome::Diverged(Divergence {
                step,
                line,
                recorded: text,
                replayed: String::from_utf8_lossy(&replayed).into_owned(),
            }));
        }
        steps += 1;
    }
    Ok(Outcome::Identical { steps })
}

fn write_step(out: &mut Vec<u8>, t: Millis, event: &Event, actions: &[Action]) {
    serde_json::to_writer(out, &LineRef::Step { t, event, actions })
        .expect("cell steps always serialise");
}

fn write_snapshot(out: &mut Vec<u8>, cell: &Cell) {
    serde_json::to_writer(out, &LineRef::Snapshot(cell)).expect("cells always serialise");
}
