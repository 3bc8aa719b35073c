//! Record and replay: a recorded run replays bit for bit, and a tampered
//! log is reported at the step where it was changed.
mod cell_support;

use std::fs;
use std::path::{Path, PathBuf};
use std::process::Command as Process;

use cell_support::{Sim, TARGET};
use pickcell::cell::{Command, Event, PickTarget, Pose, State};
use pickcell::replay::{log_files, replay_file, LogLimits, Outcome, ReplayError, RotatingLog};

fn fresh_dir(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR"))
        .join("cell_replay")
        .join(name);
    let _ = fs::remove_dir_all(&dir);
    dir
}

/// A run with picks, a failed grasp, a pause, a fault and its Ack, until
/// the bin is empty, recorded into `dir`.
fn recorded_run(dir: &Path, limits: LogLimits) -> Sim {
    let mut sim = Sim::new();
    sim.log = Some(RotatingLog::open(dir, limits, &sim.cell).unwrap());
    sim.in_bin = 3;
    sim.boot();
    sim.capture_and_perceive();
    sim.pick(TARGET);
    sim.verify(false);
    sim.pick(TARGET);
    sim.console(Command::Pause);
    sim.verify(true);
    sim.console(Command::Resume);
    let second = PickTarget {
        pose: Pose {
            x_um: 180_000,
            ..TARGET.pose
        },
        ..TARGET
    };
    sim.capture_and_perceive();
    sim.plan(second);
    sim.complete();
    sim.complete();
    sim.send(Event::Alarm { code: 5 });
    sim.advance(5_000);
    sim.console(Command::Ack);
    sim.console(Command::Resume);
    sim.complete(); // homed: the held workpiece goes to the tray
    sim.complete();
    sim.complete();
    sim.settle();
    sim.complete();
    sim.verify(true);
    sim.pick(TARGET);
    sim.verify(true);
    assert_eq!(sim.state(), State::Done);
    sim.log.as_mut().unwrap().flush().unwrap();
    sim
}

#[test]
fn a_recorded_run_replays_bit_identical_across_rotated_files() {
    let dir = fresh_dir("identical");
    let limits = LogLimits {
        max_bytes: 2_500,
        max_files: 100,
    };
    let sim = recorded_run(&dir, limits);
    let files = log_files(&dir).unwrap();
    assert!(files.len() > 3, "the run should rotate: {files:?}");
    let mut steps = 0;
    for file in &files {
        match replay_file(file).unwrap() {
            Outcome::Identical { steps: n } => steps += n,
            Outcome::Diverged(d) => panic!("{}: {d:?}", file.display()),
        }
    }
    assert_eq!(steps, sim.steps.len(), "every step is in the log");
}

#[test]
fn rotation_keeps_the_newest_files_and_each_replays_alone() {
    let dir = fresh_dir("rotation");
    let limits = LogLimits {
        max_bytes: 2_000,
        max_files: 3,
    };
    recorded_run(&dir, limits);
    let files = log_files(&dir).unwrap();
    assert_eq!(files.len(), 3);
    let name = files[0].file_name().unwrap().to_str().unwrap().to_owned();
    assert_ne!(name, "events-000000.jsonl", "the oldest files are gone");
    for file in &files {
        assert!(matches!(
            replay_file(file).unwrap(),
            Outcome::Identical { .. }
        ));
    }
    // A new run appends new files after the old ones.
    let sim = Sim::new();
    drop(RotatingLog::open(&dir, limits, &sim.cell).unwrap());
    let after = log_files(&dir).unwrap();
    assert_eq!(after.len(), 3);
    assert_eq!(after[..2], files[1..]);
}

#[test]
fn a_tampered_action_is_reported_at_its_step() {
    let dir = fresh_dir("tampered");
    let limits = LogLimits {
        max_bytes: 1 << 20,
        max_files: 1,
    };
    recorded_run(&dir, limits);
    let file = log_files(&dir).unwrap().remove(0);
    let text = fs::read_to_string(&file).unwrap();
    let mut lines: Vec<String> = text.lines().map(str::to_owned).collect();
    // Pretend the recorded controller had moved somewhere else on its
    // first approach.
    let step = lines
        .iter()
        .position(|l| l.contains("\"MoveTo\""))
        .expect("a move in the log");
    let x = format!("\"x_um\":{}", TARGET.pose.x_um);
    let (event, actions) = lines[step].split_once("\"actions\"").unwrap();
    assert!(actions.contains(&x));
    lines[step] = format!(
        "{event}\"actions\"{}",
        actions.replacen(&x, "\"x_um\":1", 1)
    );
    fs::write(&file, lines.join("\n") + "\n").unwrap();

    let Outcome::Diverged(d) = replay_file(&file).unwrap() else {
        panic!("tampering not noticed");
    };
    assert_eq!(d.line, step + 1);
    assert_eq!(d.step, step - 1, "the snapshot line is not a step");
    assert!(d.recorded.contains("\"x_um\":1,"));
    assert!(d.replayed.contains(&x));

    let out = Process::new(env!("CARGO_BIN_EXE_pickcell"))
        .arg("replay")
        .arg(&dir)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout.contains(&format!("diverged at step {}", d.step)),
        "{stdout}"
    );
}

#[test]
fn the_cli_accepts_an_identical_log() {
    let dir = fresh_dir("cli");
    let limits = LogLimits {
        max_bytes: 1 << 20,
        max_files: 1,
    };
    let sim = recorded_run(&dir, limits);
    let out = Process::new(env!("CARGO_BIN_EXE_pickcell"))
        .arg("replay")
        .arg(&dir)
        .output()
        .unwrap();
    assert!(out.status.success(), "{out:?}");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout.contains(&format!("{} steps, identical", sim.steps.len())),
        "{stdout}"
    );
}

#[test]
fn a_broken_line_is_an_error_naming_file_and_line() {
    let dir = fresh_dir("broken");
    let limits = LogLimits {
        max_bytes: 1 << 20,
        max_files: 1,
    };
    recorded_run(&dir, limits);
    let file = log_files(&dir).unwrap().remove(0);
    let text = fs::read_to_string(&file).unwrap();
    let cut = text.len() - 20; // a kill in the middle of the last line
    fs::write(&file, &text[..cut]).unwrap();
    let lines = text[..cut].lines().count();
    match replay_file(&file) {
        Err(e @ ReplayError::Parse { .. }) => {
            let message = e.to_string();
            assert!(
                message.ends_with(&format!("events-000000.jsonl:{lines}: not a log line")),
                "{message}"
            );
        }
        other => panic!("{other:?}"),
    }
    fs::write(&file, text.lines().nth(3).unwrap()).unwrap();
    assert!(matches!(
        replay_file(&file),
        Err(ReplayError::Layout { line: 1, .. })
    ));
}
