//! Replays the committed fuzz corpus (fuzz/corpus/decoder) through the same
//! checks as the fuzz target, so that `cargo test` runs them without
//! nightly or cargo-fuzz.
#[path = "../fuzz/check.rs"]
mod check;

#[test]
fn replay_decoder_corpus() {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/fuzz/corpus/decoder");
    let mut inputs = 0;
    for entry in std::fs::read_dir(dir).unwrap_or_else(|e| panic!("{dir}: {e}")) {
        let path = entry.unwrap().path();
        let data = std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        check::check(&data);
        inputs += 1;
    }
    assert!(inputs >= 10, "only {inputs} corpus inputs in {dir}");
}
