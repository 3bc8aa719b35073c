//! `pickcell dobot`: the built binary, as a technician runs it.
use std::process::{Command, Output};

fn dobot(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_pickcell"))
        .arg("dobot")
        .args(args)
        .output()
        .expect("run pickcell")
}

fn stdout(out: &Output) -> String {
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn encode(args: &[&str]) -> String {
    let out = dobot(&[&["encode"], args].concat());
    assert!(out.status.success(), "encode {args:?}: {out:?}");
    stdout(&out).trim_end().to_owned()
}

#[test]
fn encode_issue_example() {
    assert_eq!(
        encode(&["ptp", "movj-xyz", "200", "0", "50", "0"]),
        "AA AA 13 54 03 01 00 00 48 43 00 00 00 00 00 00 48 42 00 00 00 00 93"
    );
}

#[test]
fn encode_reference_commands() {
    let cases: &[(&[&str], &str)] = &[
        (&["get-pose"], "AA AA 02 0A 00 F6"),
        (&["suction", "on"], "AA AA 04 3E 03 01 01 BD"),
        (&["suction", "off"], "AA AA 04 3E 03 01 00 BE"),
        (&["queue", "start"], "AA AA 02 F0 01 0F"),
        (&["queue", "clear"], "AA AA 02 F5 01 0A"),
        (&["queue", "index"], "AA AA 02 F6 00 0A"),
        (&["alarms", "get"], "AA AA 02 14 00 EC"),
        (&["alarms", "clear"], "AA AA 02 14 01 EB"),
        (
            &["ptp", "params", "common", "100", "100"],
            "AA AA 0A 53 03 00 00 C8 42 00 00 C8 42 96",
        ),
        (
            &["ptp", "params", "jump", "10", "200"],
            "AA AA 0A 52 03 00 00 20 41 00 00 48 43 BF",
        ),
        (
            &["ptp", "movl-xyz", "200", "0", "50", "0"],
            "AA AA 13 54 03 02 00 00 48 43 00 00 00 00 00 00 48 42 00 00 00 00 92",
        ),
        (&["sn"], "AA AA 02 00 00 00"),
    ];
    for (args, expected) in cases {
        assert_eq!(&encode(args), expected, "{args:?}");
    }
}

#[test]
fn encode_other_commands_decode_back() {
    let cases: &[&[&str]] = &[
        &["home"],
        &["home", "--reserved", "0"],
        &["wait", "500"],
        &["queue", "stop"],
        &["queue", "force-stop"],
        &["queue", "left-space"],
        &["queue", "start-download", "1", "2"],
        &["queue", "start-download", "1", "2", "--u8"],
        &["gripper", "on"],
        &["gripper", "get"],
        &["home-params", "200", "0", "-10", "0"],
        &["end-effector", "59.7", "0", "0"],
        &[
            "ptp", "params", "joint", "1", "2", "3", "4", "5", "6", "7", "8",
        ],
        &["ptp", "params", "coordinate"],
        &["ptp", "movj-angle-inc", "-5", "0", "0", "0"],
        &["name", "cell-1"],
        &["version"],
        &["--immediate", "suction", "on"],
    ];
    for args in cases {
        let hex = encode(args);
        let out = dobot(&["decode", &hex]);
        assert!(out.status.success(), "{args:?} -> {hex}: {out:?}");
        assert!(stdout(&out).contains("as a request:"), "{args:?}");
    }
    assert_eq!(
        encode(&["--immediate", "suction", "on"]),
        "AA AA 04 3E 01 01 01 BF"
    );
}

#[test]
fn all_ten_ptp_modes() {
    let modes = [
        "jump-xyz",
        "movj-xyz",
        "movl-xyz",
        "jump-angle",
        "movj-angle",
        "movl-angle",
        "movj-angle-inc",
        "movl-xyz-inc",
        "movj-xyz-inc",
        "jump-movl-xyz",
    ];
    for (i, mode) in modes.iter().enumerate() {
        let hex = encode(&["ptp", mode, "1", "2", "3", "4"]);
        assert_eq!(&hex[15..17], format!("{i:02X}"), "{mode}");
    }
}

#[test]
fn decode_prints_typed_frames() {
    let out = dobot(&[
        "decode",
        "AA AA 13 54 03 01 00 00 48 43 00 00 00 00 00 00 48 42 00 00 00 00 93",
        "AAAA0A54030500000000000000A4",
    ]);
    assert!(out.status.success(), "{out:?}");
    let text = stdout(&out);
    assert!(
        text.contains("SetPTPCmd MOVJ_XYZ x=200 y=0 z=50 r=0 (queued)"),
        "{text}"
    );
    assert!(text.contains("queued as index 5"), "{text}");
    assert!(text.contains("offset 23:"), "{text}");
}

#[test]
fn decode_explains_bad_checksum() {
    let out = dobot(&["decode", "AA AA 02 0A 00 F7"]);
    assert!(!out.status.success());
    let text = stdout(&out);
    assert!(text.contains("bad checksum"), "{text}");
    assert!(text.contains("expected 0xF6, found 0xF7"), "{text}");
}

#[test]
fn decode_explains_truncated_bad_length_and_garbage() {
    let out = dobot(&["decode", "AA AA 13 54 03 01"]);
    assert!(!out.status.success());
    assert!(stdout(&out).contains("truncated frame at offset 0: 6 of 23 bytes"));

    let out = dobot(&["decode", "AA AA FF 00"]);
    assert!(!out.status.success());
    assert!(stdout(&out).contains("bad length byte 0xFF"));

    let out = dobot(&["decode", "41 42 AA AA 02 0A 00 F6"]);
    assert!(!out.status.success());
    let text = stdout(&out);
    assert!(text.contains("2 garbage byte(s) at offset 0"), "{text}");
    assert!(text.contains("GetPose"), "{text}");
}

#[test]
fn decode_rejects_bad_hex_and_bad_params() {
    let out = dobot(&["decode", "AG"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("not a hex digit"));
    // A well-formed frame whose params fit no command (HOME with 2 bytes).
    let out = dobot(&["decode", "AA AA 04 1F 03 00 00 DE"]);
    assert!(!out.status.success());
    assert!(stdout(&out).contains("0 or 4"), "{}", stdout(&out));
}

#[test]
fn encode_rejects_wrong_value_counts() {
    let out = dobot(&["encode", "home-params", "1", "2"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("takes no values (to read) or 4"));
    let out = dobot(&["encode", "--queued", "get-pose"]);
    assert!(!out.status.success());
}

#[test]
fn demo_checks_every_reference_frame() {
    let out = dobot(&["demo"]);
    assert!(out.status.success(), "{out:?}");
    let text = stdout(&out);
    assert!(!text.contains("FAIL"), "{text}");
    assert!(text.contains("All 15 reference frames"), "{text}");
}

#[test]
fn every_subcommand_has_help() {
    for args in [
        &["--help"][..],
        &["encode", "--help"],
        &["encode", "ptp", "--help"],
        &["encode", "ptp", "params", "--help"],
        &["encode", "queue", "--help"],
        &["decode", "--help"],
        &["demo", "--help"],
    ] {
        let out = dobot(args);
        assert!(out.status.success(), "{args:?}");
        assert!(stdout(&out).contains("Usage"), "{args:?}");
    }
}

/// A technician pipes a report into `head`, which goes away early: the tool
/// dies of SIGPIPE, as other Unix tools do, without a panic and backtrace.
#[test]
fn a_report_whose_reader_is_gone_ends_quietly() {
    use std::os::unix::process::ExitStatusExt;
    let (reader, writer) = std::io::pipe().expect("pipe");
    drop(reader);
    let out = Command::new(env!("CARGO_BIN_EXE_pickcell"))
        .args(["dobot", "encode", "get-pose"])
        .stdout(writer)
        .output()
        .expect("run pickcell");
    assert_eq!(out.status.signal(), Some(libc::SIGPIPE), "{out:?}");
    assert!(
        out.stderr.is_empty(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}
