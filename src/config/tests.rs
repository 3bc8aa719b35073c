use std::path::{Path, PathBuf};

use super::*;

fn shipped_path() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("config/pickcell.toml")
}

fn error_of(text: &str) -> String {
    Config::parse(text, Path::new("config/cell.toml"))
        .unwrap_err()
        .to_string()
}

#[test]
fn the_shipped_file_loads_and_spells_out_the_defaults() {
    let config = Config::load(&shipped_path()).unwrap();
    let mut expected = Config::default();
    expected.resolve_paths(shipped_path().parent().unwrap());
    assert_eq!(config, expected);
    assert_eq!(
        config.calibration.file,
        Path::new(env!("CARGO_MANIFEST_DIR")).join("config/calib.toml")
    );
}

#[test]
fn an_empty_file_takes_every_default() {
    let config = Config::parse("", Path::new("cell.toml")).unwrap();
    assert_eq!(config.arm.serial, Path::new("/dev/dobot"));
    assert_eq!(config.cameras.width, 1280);
    assert_eq!(config.workpiece.edge_mm, 10.0);
    assert_eq!(config.ipc.service, "pickcell/stereo");
}

#[test]
fn relative_paths_resolve_against_the_files_directory() {
    let text = "[calibration]\nfile = \"cell7/calib.toml\"\n[service]\nstate_dir = \"state\"\n";
    let config = Config::parse(text, Path::new("/etc/pickcell/pickcell.toml")).unwrap();
    assert_eq!(
        config.calibration.file,
        Path::new("/etc/pickcell/cell7/calib.toml")
    );
    assert_eq!(config.service.state_dir, Path::new("/etc/pickcell/state"));
    assert_eq!(config.arm.serial, Path::new("/dev/dobot"));
}

#[test]
fn an_unknown_key_names_its_line_and_path() {
    let text =
        "[arm]\nserial = \"/dev/ttyUSB0\"\n\n[arm.timeouts]\nread_ms = 400\nread_ms_typo = 5\n";
    let message = error_of(text);
    assert!(
        message.starts_with(
            "config/cell.toml:6:1: arm.timeouts.read_ms_typo: unknown field `read_ms_typo`"
        ),
        "{message}"
    );
}

#[test]
fn an_unknown_table_names_its_line() {
    let message = error_of("[arm]\nserial = \"/dev/x\"\n[armm]\nserial = 1\n");
    assert!(
        message.starts_with("config/cell.toml:3:2: armm: unknown field `armm`"),
        "{message}"
    );
}

#[test]
fn a_wrong_type_names_its_line_and_path() {
    let text = "[cameras]\nleft = \"/dev/video0\"\nwidth = \"wide\"\n";
    let message = error_of(text);
    assert!(
        message.starts_with("config/cell.toml:3:9: cameras.width: invalid type: string \"wide\""),
        "{message}"
    );
}

#[test]
fn a_bad_enum_value_names_its_line_and_path() {
    let message = error_of("[cameras]\npixel_format = \"MJPG\"\n");
    assert!(
        message.starts_with("config/cell.toml:2:16: cameras.pixel_format: unknown variant `MJPG`"),
        "{message}"
    );
}

#[test]
fn an_out_of_range_value_names_its_line_and_path() {
    let text = "# cell 7\n[arm.timeouts]\nread_ms = 0\n";
    assert_eq!(
        error_of(text),
        "config/cell.toml:3:1: arm.timeouts.read_ms: must be between 1 and 60000, got 0"
    );
}

#[test]
fn an_out_of_range_value_in_a_dotted_key_names_its_line() {
    let text = "[arm]\nserial = \"/dev/dobot\"\ntimeouts.home_ms = 5\n";
    assert_eq!(
        error_of(text),
        "config/cell.toml:3:10: arm.timeouts.home_ms: must be between 1000 and 120000, got 5"
    );
}

#[test]
fn a_nan_is_out_of_range() {
    let message = error_of("[speeds]\nvelocity_ratio = nan\n");
    assert_eq!(
        message,
        "config/cell.toml:2:1: speeds.velocity_ratio: must be between 1 and 100, got NaN"
    );
}

#[test]
fn inconsistent_values_name_the_dependent_key() {
    let message = error_of("[stereo]\np1 = 50\np2 = 40\n");
    assert_eq!(
        message,
        "config/cell.toml:3:1: stereo.p2: must be between 51 and 193, got 40"
    );
    let message = error_of("[stereo]\nflat_step = 4\nflat_p1 = 50\nflat_p2 = 200\n");
    assert_eq!(
        message,
        "config/cell.toml:4:1: stereo.flat_p2: must be between 50 and 193, got 200"
    );
    let message = error_of("[budgets]\nstereo_ms = 900\n");
    assert_eq!(
        message,
        "config/cell.toml:1:2: budgets.cycle_ms: must be between 1400 and 600000, got 1000"
    );
}

#[test]
fn a_disparity_band_parses_and_a_bad_one_is_refused() {
    let config = Config::parse("[stereo]\ndisparity = [64, 192]\n", Path::new("c.toml")).unwrap();
    assert_eq!(
        config.stereo.disparity,
        Disparity::Band { min: 64, max: 192 }
    );
    let message = error_of("[stereo]\ndisparity = [192, 64]\n");
    assert!(
        message.starts_with("config/cell.toml:2:1: stereo.disparity: must be"),
        "{message}"
    );
    let message = error_of("[stereo]\ndisparity = \"wide\"\n");
    assert!(
        message.starts_with("config/cell.toml:2:13: stereo.disparity: invalid value"),
        "{message}"
    );
}

#[test]
fn the_bin_and_the_segmenter_are_checked() {
    assert_eq!(
        error_of("[bin]\nsize_mm = [120.0, 5.0]\n"),
        "config/cell.toml:2:1: bin.size_mm: must be between 10 and 400, got 5"
    );
    assert_eq!(
        error_of("[segment]\nmin_score = 1.5\n"),
        "config/cell.toml:2:1: segment.min_score: must be between 0 and 1, got 1.5"
    );
    let config = Config::parse("", Path::new("/etc/pickcell/pickcell.toml")).unwrap();
    assert_eq!(
        config.segment.model,
        Path::new("/etc/pickcell/../models/segment.onnx")
    );
}

#[test]
fn a_bad_pin_hash_is_refused() {
    let message = error_of("[console]\npin_hash = \"2468\"\n");
    assert!(
        message.starts_with("config/cell.toml:2:1: console.pin_hash: not an Argon2 PHC string"),
        "{message}"
    );
}

#[test]
fn a_syntax_error_names_its_line() {
    let message = error_of("[arm]\nserial = /dev/dobot\n");
    assert!(message.starts_with("config/cell.toml:2:10: "), "{message}");
}

#[test]
fn the_effective_configuration_reads_back_unchanged() {
    let config =
        Config::parse("[stereo]\ndisparity = [10, 90]\n", Path::new("/etc/c.toml")).unwrap();
    let again = Config::parse(&config.to_toml(), Path::new("/elsewhere/c.toml")).unwrap();
    assert_eq!(again, config);
}

#[test]
fn the_shipped_iceoryx2_config_is_iceoryx2s_defaults() {
    // iceoryx2 ignores keys it does not know, so a stale file would go
    // unnoticed; comparing with its defaults catches that on upgrade.
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("config/iceoryx2.toml");
    let text = std::fs::read_to_string(path).unwrap();
    let shipped: iceoryx2::config::Config = toml::from_str(&text).unwrap();
    assert_eq!(shipped, iceoryx2::config::Config::default());
    assert_eq!(shipped.global.root_path().to_string(), "/tmp/iceoryx2/");
}

#[test]
fn the_cells_retries_and_timeouts_are_checked_by_key_and_line() {
    assert_eq!(
        error_of("[cell]\nmax_grasp_attempts = 3\n\n[cell.timeouts]\nmotion_ms = 5\n"),
        "config/cell.toml:5:1: cell.timeouts.motion_ms: must be between 10 and 600000, got 5"
    );
    assert_eq!(
        error_of("[cell]\nmax_grasp_attempts = 0\n"),
        "config/cell.toml:2:1: cell.max_grasp_attempts: must be between 1 and 20, got 0"
    );
    assert!(
        error_of("[cell.timeouts]\nplan_ms = \"soon\"\n")
            .starts_with("config/cell.toml:2:11: cell.timeouts.plan_ms: invalid type"),
        "{}",
        error_of("[cell.timeouts]\nplan_ms = \"soon\"\n")
    );
    assert_eq!(
        error_of("[arm.timeouts]\nmotion_factor = 0.5\n"),
        "config/cell.toml:2:1: arm.timeouts.motion_factor: must be between 1 and 10, got 0.5"
    );
    assert!(
        error_of("[park]\nx_mm = 0.0\ny_mm = 0.0\n")
            .starts_with("config/cell.toml:1:2: park: (0, 0) is 0.0 mm from the arm's axis"),
        "{}",
        error_of("[park]\nx_mm = 0.0\ny_mm = 0.0\n")
    );
}

#[test]
fn the_console_is_served_only_where_a_tty_is_given() {
    let config = Config::parse("", Path::new("/etc/pickcell/pickcell.toml")).unwrap();
    assert_eq!(config.console.tty, None);
    assert!(!config.to_toml().contains("tty"));
    let config = Config::parse(
        "[console]\ntty = \"/dev/ttyS1\"\n",
        Path::new("/etc/pickcell/pickcell.toml"),
    )
    .unwrap();
    assert_eq!(config.console.tty.as_deref(), Some(Path::new("/dev/ttyS1")));
    assert_eq!(
        error_of("[console]\ntty = \"\"\n"),
        "config/cell.toml:2:1: console.tty: must not be empty"
    );
}

#[test]
fn workpiece_sizes_of_a_mixed_bin_are_checked() {
    let config = Config::parse(
        "[workpiece]\nedge_mm = 10.0\nother_edges_mm = [5.0]\n",
        Path::new("c.toml"),
    )
    .unwrap();
    assert_eq!(config.workpiece.edges_mm().collect::<Vec<_>>(), [10.0, 5.0]);
    assert_eq!(
        error_of("[workpiece]\nedge_mm = 10.0\nother_edges_mm = [5.0, 60.0]\n"),
        "config/cell.toml:3:1: workpiece.other_edges_mm: must be between 1 and 50, got 60"
    );
    assert_eq!(
        error_of("[workpiece]\nedge_mm = 10.0\nother_edges_mm = [8.0]\n"),
        "config/cell.toml:3:1: workpiece.other_edges_mm: 8 is within twice \
         workpiece.edge_tolerance_mm (3) of the configured edge 10: the sizes cannot be told apart"
    );
    assert_eq!(
        error_of("[workpiece]\nother_edges_mm = [\"small\"]\n"),
        "config/cell.toml:2:19: workpiece.other_edges_mm.0: invalid type: string \"small\", expected f64"
    );
    // The jaws must open past the largest size.
    assert_eq!(
        error_of("[workpiece]\nedge_mm = 5.0\nother_edges_mm = [25.0]\n"),
        "config/cell.toml:1:1: gripper.opening_mm: must exceed the largest workpiece edge (25) \
         for the jaws to close around it, got 20"
    );
}
