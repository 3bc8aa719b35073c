//! Fault injection: what goes wrong on the serial link or in the arm, from
//! a TOML file or `--fault` specs. Times are simulated seconds since start.
//!
//! ```toml
//! seed = 7                      # for the probabilistic faults
//!
//! [[fault]]
//! kind = "drop_reply"           # or "corrupt_reply", "delay_reply"
//! nth = 3                       # the 3rd reply; or probability = 0.1
//! bytes = 4                     # drop only the last 4 bytes (default: all)
//!
//! [[fault]]
//! kind = "delay_reply"
//! probability = 0.2
//! delay_s = 0.5
//!
//! [[fault]]
//! kind = "silence"              # stop answering
//! at_s = 5.0
//! for_s = 2.0                   # leave out for good
//!
//! [[fault]]
//! kind = "power_cycle"          # hang up the pty, come back at the same path
//! at_s = 8.0
//! off_s = 1.0
//!
//! [[fault]]
//! kind = "alarm"
//! at_s = 3.0
//! code = 0x50
//!
//! [[fault]]
//! kind = "lose_workpiece"       # the first time one is held at or after at_s
//! at_s = 0.0
//!
//! [[fault]]
//! kind = "stall_joint"
//! at_s = 1.0
//! joint = 2                     # 1..4
//! ```

use std::path::Path;

use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};
use serde::Deserialize;

#[derive(Debug, thiserror::Error)]
pub enum FaultsError {
    #[error("cannot read fault file {path}: {source}")]
    Read {
        path: String,
        source: std::io::Error,
    },
    #[error("fault file {path}: {source}")]
    Parse {
        path: String,
        source: Box<toml::de::Error>,
    },
    #[error("fault spec `{spec}`: {source}")]
    Spec {
        spec: String,
        source: Box<toml::de::Error>,
    },
    #[error("{origin}: fault {kind}: {problem}")]
    Invalid {
        origin: String,
        kind: String,
        problem: String,
    },
}

/// When a reply fault strikes: on the `nth` reply (1-based), or on each
/// reply with `probability`. Exactly one of the two is given.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Trigger {
    pub nth: Option<u64>,
    pub probability: Option<f64>,
}

#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Fault {
    DropReply {
        nth: Option<u64>,
        probability: Option<f64>,
        bytes: Option<usize>,
    },
    CorruptReply {
        nth: Option<u64>,
        probability: Option<f64>,
    },
    DelayReply {
        nth: Option<u64>,
        probability: Option<f64>,
        delay_s: f64,
    },
    Silence {
        at_s: f64,
        for_s: Option<f64>,
    },
    PowerCycle {
        at_s: f64,
        off_s: f64,
    },
    Alarm {
        at_s: f64,
        code: u8,
    },
    LoseWorkpiece {
        at_s: f64,
    },
    StallJoint {
        at_s: f64,
        joint: u8,
    },
}

impl Fault {
    fn trigger(&self) -> Option<Trigger> {
        match *self {
            Fault::DropReply {
                nth, probability, ..
            }
            | Fault::CorruptReply { nth, probability }
            | Fault::DelayReply {
                nth, probability, ..
            } => Some(Trigger { nth, probability }),
            _ => None,
        }
    }

    fn name(&self) -> &'static str {
        match self {
            Fault::DropReply { .. } => "drop_reply",
            Fault::CorruptReply { .. } => "corrupt_reply",
            Fault::DelayReply { .. } => "delay_reply",
            Fault::Silence { .. } => "silence",
            Fault::PowerCycle { .. } => "power_cycle",
            Fault::Alarm { .. } => "alarm",
            Fault::LoseWorkpiece { .. } => "lose_workpiece",
            Fault::StallJoint { .. } => "stall_joint",
        }
    }

    fn at_s(&self) -> Option<f64> {
        match *self {
            Fault::Silence { at_s, .. }
            | Fault::PowerCycle { at_s, .. }
            | Fault::Alarm { at_s, .. }
            | Fault::LoseWorkpiece { at_s }
            | Fault::StallJoint { at_s, .. } => Some(at_s),
            _ => None,
        }
    }

    fn check(&self, origin: &str) -> Result<(), FaultsError> {
        let problem = match *self {
            _ if self.trigger().is_some_and(|t| !t.is_valid()) => {
                Some("give either nth (at least 1) or probability (within 0..=1)")
            }
            Fault::DelayReply { delay_s, .. } if !non_negative(delay_s) => {
                Some("delay_s must be >= 0")
            }
            Fault::PowerCycle { off_s, .. } if !non_negative(off_s) => Some("off_s must be >= 0"),
            Fault::Silence { for_s: Some(f), .. } if !non_negative(f) => Some("for_s must be >= 0"),
            Fault::StallJoint { joint, .. } if !(1..=4).contains(&joint) => {
                Some("joint must be 1..4")
            }
            _ if self.at_s().is_some_and(|t| !non_negative(t)) => Some("at_s must be >= 0"),
            _ => None,
        };
        match problem {
            Some(problem) => Err(FaultsError::Invalid {
                origin: origin.to_owned(),
                kind: self.name().to_owned(),
                problem: problem.to_owned(),
            }),
            None => Ok(()),
        }
    }
}

/// Also false for NaN.
fn non_negative(x: f64) -> bool {
    x >= 0.0
}

impl Trigger {
    fn is_valid(&self) -> bool {
        match (self.nth, self.probability) {
            (Some(nth), None) => nth >= 1,
            (None, Some(p)) => (0.0..=1.0).contains(&p),
            _ => false,
        }
    }
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct FaultFile {
    #[serde(default)]
    seed: u64,
    #[serde(default)]
    fault: Vec<Fault>,
}

/// What to do with one reply.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ReplyAction {
    Send,
    /// Send all but the last `n` bytes (all of them: nothing).
    Drop {
        bytes: usize,
    },
    /// Flip the checksum, so that a client sees a bad frame.
    Corrupt,
    Delay {
        s: f64,
    },
}

/// A timed fault that has come due.
#[derive(Clone, Debug, PartialEq)]
pub enum Due {
    Silence { until: f64 },
    PowerCycle { off_s: f64 },
    Alarm { code: u8 },
    LoseWorkpiece,
    StallJoint { joint: usize },
}

/// The faults still to come.
pub struct Faults {
    reply: Vec<Fault>,
    timed: Vec<Fault>,
    replies: u64,
    rng: StdRng,
}

impl Default for Faults {
    fn default() -> Self {
        Faults::new(Vec::new(), 0)
    }
}

impl Faults {
    fn new(faults: Vec<Fault>, seed: u64) -> Faults {
        let (timed, reply) = faults.into_iter().partition(|f| f.at_s().is_some());
        Faults {
            reply,
            timed,
            replies: 0,
            rng: StdRng::seed_from_u64(seed),
        }
    }

    pub fn from_file(path: &Path) -> Result<Faults, FaultsError> {
        let origin = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| FaultsError::Read {
            path: origin.clone(),
            source,
        })?;
        let file: FaultFile = toml::from_str(&text).map_err(|source| FaultsError::Parse {
            path: origin.clone(),
            source: Box::new(source),
        })?;
        for fault in &file.fault {
            fault.check(&origin)?;
        }
        Ok(Faults::new(file.fault, file.seed))
    }

    /// One fault as the fields of a TOML inline table, e.g.
    /// `kind = "drop_reply", nth = 3`.
    pub fn parse_spec(spec: &str) -> Result<Fault, FaultsError> {
        #[derive(Deserialize)]
        struct One {
            fault: Fault,
        }
        let one: One = toml::from_str(&format!("fault = {{ {spec} }}")).map_err(|source| {
            FaultsError::Spec {
                spec: spec.to_owned(),
                source: Box::new(source),
            }
        })?;
        one.fault.check(&format!("fault spec `{spec}`"))?;
        Ok(one.fault)
    }

    pub fn add(&mut self, fault: Fault) {
        if fault.at_s().is_some() {
            self.timed.push(fault);
        } else {
            self.reply.push(fault);
        }
    }

    /// Decides the fate of the next reply; returns what was injected, for
    /// the log.
    pub fn on_reply(&mut self) -> (ReplyAction, Option<String>) {
        self.replies += 1;
        for fault in &self.reply {
            let action = match *fault {
                Fault::DropReply { bytes, .. } => ReplyAction::Drop {
                    bytes: bytes.unwrap_or(usize::MAX),
                },
                Fault::CorruptReply { .. } => ReplyAction::Corrupt,
                Fault::DelayReply { delay_s, .. } => ReplyAction::Delay { s: delay_s },
                _ => continue,
            };
            let strikes = match fault.trigger() {
                Some(Trigger { nth: Some(nth), .. }) => nth == self.replies,
                Some(Trigger {
                    probability: Some(p),
                    ..
                }) => self.rng.random_bool(p),
                _ => false,
            };
            if strikes {
                return (
                    action,
                    Some(format!("{} on reply {}", fault.name(), self.replies)),
                );
            }
        }
        (ReplyAction::Send, None)
    }

    /// The timed faults due at simulated time `now`. `holding` tells
    /// whether the arm holds a workpiece (a lost workpiece waits for one).
    pub fn due(&mut self, now: f64, holding: bool) -> Vec<(Due, String)> {
        let mut due = Vec::new();
        self.timed.retain(|fault| {
            let Some(at) = fault.at_s() else {
                return false;
            };
            if at > now {
                return true;
            }
            let d = match *fault {
                Fault::Silence { for_s, .. } => Due::Silence {
                    until: for_s.map_or(f64::INFINITY, |f| at + f),
                },
                Fault::PowerCycle { off_s, .. } => Due::PowerCycle { off_s },
                Fault::Alarm { code, .. } => Due::Alarm { code },
                Fault::LoseWorkpiece { .. } if !holding => return true,
                Fault::LoseWorkpiece { .. } => Due::LoseWorkpiece,
                Fault::StallJoint { joint, .. } => Due::StallJoint {
                    joint: usize::from(joint - 1),
                },
                _ => return false,
            };
            due.push((d, format!("{fault:?}")));
            false
        });
        due
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nth_reply_fault_strikes_once() {
        let mut f = Faults::default();
        f.add(Faults::parse_spec(r#"kind = "drop_reply", nth = 2"#).unwrap());
        let actions: Vec<ReplyAction> = (0..4).map(|_| f.on_reply().0).collect();
        assert_eq!(
            actions,
            [
                ReplyAction::Send,
                ReplyAction::Drop { bytes: usize::MAX },
                ReplyAction::Send,
                ReplyAction::Send
            ]
        );
    }

    #[test]
    fn probability_one_always_strikes_and_zero_never() {
        let mut f = Faults::default();
        f.add(Faults::parse_spec(r#"kind = "corrupt_reply", probability = 0.0"#).unwrap());
        assert!((0..100).all(|_| f.on_reply().0 == ReplyAction::Send));
        f.add(
            Faults::parse_spec(r#"kind = "delay_reply", probability = 1.0, delay_s = 0.5"#)
                .unwrap(),
        );
        assert!((0..100).all(|_| f.on_reply().0 == ReplyAction::Delay { s: 0.5 }));
    }

    #[test]
    fn timed_faults_come_due_once_and_a_lost_workpiece_waits_for_one() {
        let mut f = Faults::default();
        f.add(Faults::parse_spec(r#"kind = "alarm", at_s = 1.0, code = 0x50"#).unwrap());
        f.add(Faults::parse_spec(r#"kind = "lose_workpiece", at_s = 0.5"#).unwrap());
        f.add(Faults::parse_spec(r#"kind = "silence", at_s = 2.0, for_s = 1.5"#).unwrap());
        assert!(f.due(0.9, false).is_empty());
        let due: Vec<Due> = f.due(1.0, false).into_iter().map(|(d, _)| d).collect();
        assert_eq!(due, [Due::Alarm { code: 0x50 }]);
        let due: Vec<Due> = f.due(2.5, true).into_iter().map(|(d, _)| d).collect();
        assert_eq!(due, [Due::LoseWorkpiece, Due::Silence { until: 3.5 }]);
        assert!(f.due(100.0, true).is_empty());
    }

    #[test]
    fn bad_specs_name_the_problem() {
        let err = Faults::parse_spec(r#"kind = "stall_joint", at_s = 1.0, joint = 7"#).unwrap_err();
        assert!(err.to_string().contains("joint must be 1..4"), "{err}");
        let err = Faults::parse_spec(r#"kind = "drop_reply""#).unwrap_err();
        assert!(err.to_string().contains("either nth"), "{err}");
        let err = Faults::parse_spec(r#"kind = "explode""#).unwrap_err();
        assert!(err.to_string().contains("explode"), "{err}");
    }

    #[test]
    fn a_fault_file_loads() {
        let path =
            std::env::temp_dir().join(format!("pickcell-faults-{}.toml", std::process::id()));
        std::fs::write(
            &path,
            "seed = 3\n[[fault]]\nkind = \"power_cycle\"\nat_s = 2.0\noff_s = 0.5\n[[fault]]\nkind = \"drop_reply\"\nprobability = 0.5\nbytes = 2\n",
        )
        .unwrap();
        let mut f = Faults::from_file(&path).unwrap();
        std::fs::remove_file(&path).unwrap();
        assert_eq!(f.due(2.0, false)[0].0, Due::PowerCycle { off_s: 0.5 });
    }
}
