//! The shipped systemd units pass `systemd-analyze verify` without a word,
//! and stay hardened.

use std::path::{Path, PathBuf};
use std::process::Command;

const UNITS: [&str; 2] = ["pickcell.service", "pickcell-camera.service"];

fn systemd_analyze_present() -> bool {
    let present = Command::new("systemd-analyze")
        .arg("--version")
        .output()
        .is_ok_and(|out| out.status.success());
    if !present {
        eprintln!("skipped: systemd-analyze is not installed");
    }
    present
}

fn units_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("systemd")
}

/// The units as installed, except that ExecStart= names the binary this
/// test was built with: `verify` checks that the command exists.
fn units_with_built_binary() -> (PathBuf, Vec<PathBuf>) {
    let dir = std::env::temp_dir().join(format!("pickcell-units-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let paths = UNITS
        .iter()
        .map(|unit| {
            let text = std::fs::read_to_string(units_dir().join(unit)).unwrap();
            assert!(
                text.contains("ExecStart=/usr/local/bin/pickcell "),
                "{unit}"
            );
            let text = text.replace("/usr/local/bin/pickcell", env!("CARGO_BIN_EXE_pickcell"));
            let path = dir.join(unit);
            std::fs::write(&path, text).unwrap();
            path
        })
        .collect();
    (dir, paths)
}

#[test]
fn systemd_analyze_verify_is_clean() {
    if !systemd_analyze_present() {
        return;
    }
    let (dir, paths) = units_with_built_binary();
    let out = Command::new("systemd-analyze")
        .arg("verify")
        .args(&paths)
        .output()
        .unwrap();
    std::fs::remove_dir_all(dir).unwrap();
    let said = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        out.status.success(),
        "systemd-analyze verify failed:\n{said}"
    );
    assert_eq!(said, "", "systemd-analyze verify is not clean");
}

#[test]
fn the_units_stay_hardened() {
    if !systemd_analyze_present() {
        return;
    }
    for unit in UNITS {
        let out = Command::new("systemd-analyze")
            .args(["security", "--offline=yes"])
            .arg(units_dir().join(unit))
            .output()
            .unwrap();
        let text = String::from_utf8_lossy(&out.stdout);
        let marker = format!("Overall exposure level for {unit}: ");
        let score: f64 = text
            .lines()
            .find_map(|line| line.split_once(&marker))
            .and_then(|(_, rest)| rest.split_whitespace().next())
            .and_then(|score| score.parse().ok())
            .unwrap_or_else(|| panic!("no exposure level in:\n{text}"));
        // 0.6 when written; anything above 1.0 means a setting was lost.
        assert!(score <= 1.0, "{unit}: exposure {score}");
    }
}
