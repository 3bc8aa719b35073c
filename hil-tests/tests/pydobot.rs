//! A DOBOT client written by someone else, pydobot 1.3.2 from PyPI, homes,
//! reads the pose, moves and switches the suction cup on the twin.
//!
//! The interpreter is $PYTHON (default python3). If it already has the
//! packages of hil-tests/pydobot/requirements.txt it is used as is (CI
//! installs them); otherwise a venv is made under the target dir and the
//! requirements are installed into it.

use std::path::{Path, PathBuf};
use std::process::Command;

use hil_tests::{named, Twin};

fn requirements_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("pydobot")
}

fn runs(python: &Path, args: &[&str]) -> bool {
    Command::new(python)
        .args(args)
        .output()
        .is_ok_and(|o| o.status.success())
}

/// An interpreter with pydobot, or None (with the reason) if pip is missing.
fn python_with_pydobot() -> Result<PathBuf, String> {
    let python = PathBuf::from(std::env::var_os("PYTHON").unwrap_or_else(|| "python3".into()));
    if runs(&python, &["-I", "-c", "from pydobot import Dobot"]) {
        return Ok(python);
    }
    let target = std::env::current_exe()
        .ok()
        .and_then(|e| Some(e.parent()?.parent()?.parent()?.to_owned()));
    let venv = target
        .unwrap_or_else(std::env::temp_dir)
        .join("hil-pydobot-venv");
    let venv_python = venv.join("bin").join("python");
    if runs(&venv_python, &["-I", "-c", "from pydobot import Dobot"]) {
        return Ok(venv_python);
    }
    if !runs(&python, &["-m", "venv", "--help"]) || !runs(&python, &["-m", "pip", "--version"]) {
        return Err(format!("{} has no venv/pip module", python.display()));
    }
    let made = Command::new(&python)
        .arg("-m")
        .arg("venv")
        .arg(&venv)
        .status()
        .expect("run python -m venv");
    assert!(made.success(), "python -m venv {} failed", venv.display());
    let requirements = requirements_dir().join("requirements.txt");
    let installed = Command::new(&venv_python)
        .args(["-m", "pip", "install", "--quiet", "-r"])
        .arg(&requirements)
        .status()
        .expect("run pip");
    assert!(
        installed.success(),
        "pip install -r {} failed",
        requirements.display()
    );
    Ok(venv_python)
}

#[test]
fn pydobot_homes_reads_the_pose_moves_and_sucks() {
    let python = match python_with_pydobot() {
        Ok(python) => python,
        Err(reason) => {
            eprintln!("\n!!!!!!!! SKIPPED pydobot_homes_reads_the_pose_moves_and_sucks: {reason} !!!!!!!!");
            eprintln!("!!!!!!!! install pip, or: $PYTHON -m pip install -r hil-tests/pydobot/requirements.txt\n");
            return;
        }
    };
    let twin = Twin::start(&["--speed", "10", "--tool", "suction-cup"]);
    // -I: our folder is called pydobot too; keep it off sys.path.
    let out = Command::new(&python)
        .arg("-I")
        .arg(requirements_dir().join("check.py"))
        .arg(&twin.link)
        .output()
        .expect("run check.py");
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(out.status.success(), "check.py failed:\n{text}");
    assert!(text.contains("pydobot check passed"), "{text}");
    let events = twin.stop();
    // Its init's queued setters, the homing, the move and the cup.
    let frames_in = named(&events, "frame_in");
    assert!(
        frames_in
            .iter()
            .any(|e| e["bytes"] == "AA AA 04 3E 03 01 01 BD"),
        "suction on reached the twin"
    );
    assert_eq!(
        named(&events, "frame_out").len(),
        frames_in.len(),
        "one reply per request"
    );
}
