//! The twin's event log: JSON lines with the simulated time `t` (seconds)
//! and an `event` name. Tests read it to learn what the arm saw and did:
//! every frame in and out, every pick, release, collision and injected
//! fault, and at the end the world state.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use serde::Serialize;
use serde_json::{json, Value};

use crate::world::{Place, World};

#[derive(Debug, thiserror::Error)]
pub enum EventLogError {
    #[error("cannot create event log {path}: {source}")]
    Create {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("cannot write event log {path}: {source}")]
    Write {
        path: PathBuf,
        source: std::io::Error,
    },
}

/// Where events go; with no file they are dropped.
pub struct EventLog {
    out: Option<(PathBuf, BufWriter<File>)>,
}

impl EventLog {
    pub fn none() -> EventLog {
        EventLog { out: None }
    }

    pub fn create(path: &Path) -> Result<EventLog, EventLogError> {
        let file = File::create(path).map_err(|source| EventLogError::Create {
            path: path.to_owned(),
            source,
        })?;
        Ok(EventLog {
            out: Some((path.to_owned(), BufWriter::new(file))),
        })
    }

    /// Writes one event (any value that serialises to a JSON object with
    /// an `event` field) at simulated time `t`. Each line is flushed, so a
    /// test can read the log while the twin runs.
    pub fn write(&mut self, t: f64, event: &impl Serialize) -> Result<(), EventLogError> {
        let Some((path, out)) = &mut self.out else {
            return Ok(());
        };
        let mut line = match serde_json::to_value(event) {
            Ok(Value::Object(map)) => map,
            Ok(other) => [("value".to_owned(), other)].into_iter().collect(),
            Err(err) => [("unserialisable".to_owned(), Value::String(err.to_string()))]
                .into_iter()
                .collect(),
        };
        line.insert("t".to_owned(), json!(round_us(t)));
        let text = Value::Object(line).to_string();
        writeln!(out, "{text}")
            .and_then(|()| out.flush())
            .map_err(|source| EventLogError::Write {
                path: path.clone(),
                source,
            })
    }
}

fn round_us(t: f64) -> f64 {
    (t * 1e6).round() / 1e6
}

/// Bytes as the protocol notes write them: `AA AA 02 0A 00 F6`.
pub fn hex(bytes: &[u8]) -> String {
    bytes
        .iter()
        .map(|b| format!("{b:02X}"))
        .collect::<Vec<_>>()
        .join(" ")
}

/// The twin's own events (the arm's are [`crate::arm::ArmEvent`]).
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(tag = "event", rename_all = "snake_case")]
pub enum LinkEvent {
    /// The pty is up at `path`.
    Listening {
        path: String,
        speed: f64,
    },
    FrameIn {
        bytes: String,
    },
    /// A request frame that gets no reply, and why (bad checksum, unknown
    /// ID or ctrl, bad params, or the arm was told to be silent).
    Ignored {
        bytes: String,
        reason: String,
    },
    /// Bytes between frames (a firmware probe, line noise).
    Skipped {
        len: usize,
        reason: String,
    },
    FrameOut {
        bytes: String,
    },
    Fault {
        fault: String,
        detail: String,
    },
    Stopped,
}

/// Where every workpiece ended up, and the tray count.
pub fn world_state(world: &World) -> Value {
    let cubes: Vec<Value> = world
        .cubes
        .iter()
        .map(|c| {
            let p = c.centre();
            let place = match c.place {
                Place::Bin => "bin",
                Place::Held => "held",
                Place::Tray => "tray",
            };
            json!({ "id": c.id, "place": place, "x": p.x, "y": p.y, "z": p.z })
        })
        .collect();
    json!({ "event": "world", "cubes": cubes, "tray_count": world.tray_count() })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lines_are_json_with_time_and_event() {
        let dir = std::env::temp_dir().join(format!("pickcell-events-{}", std::process::id()));
        let mut log = EventLog::create(&dir).unwrap();
        log.write(
            1.25,
            &LinkEvent::FrameIn {
                bytes: hex(&[0xAA, 0xAA, 0x02, 0x0A, 0x00, 0xF6]),
            },
        )
        .unwrap();
        drop(log);
        let text = std::fs::read_to_string(&dir).unwrap();
        std::fs::remove_file(&dir).unwrap();
        let v: Value = serde_json::from_str(text.trim()).unwrap();
        assert_eq!(v["event"], "frame_in");
        assert_eq!(v["bytes"], "AA AA 02 0A 00 F6");
        assert_eq!(v["t"], 1.25);
    }
}
