//! The bounded, rotating event log the controller writes while it runs.
use std::fs::{self, File};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use crate::cell::{Action, Cell, Event, Millis};

/// How much log to keep: at most `max_files` files of about `max_bytes`
/// each (a file is closed after the line that crosses the limit).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LogLimits {
    pub max_bytes: u64,
    pub max_files: usize,
}

#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    #[error("event log {path}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("event log limits: max_files must be at least 1")]
    NoFiles,
}

pub struct RotatingLog {
    dir: PathBuf,
    limits: LogLimits,
    index: u64,
    file: BufWriter<File>,
    written: u64,
    /// Reused for every line, so that a steady-state step allocates nothing.
    line: Vec<u8>,
}

const PREFIX: &str = "events-";
const SUFFIX: &str = ".jsonl";

/// The log files in `dir`, oldest first.
pub fn log_files(dir: &Path) -> std::io::Result<Vec<PathBuf>> {
    Ok(indexed_files(dir)?
        .into_iter()
        .map(|(_, path)| path)
        .collect())
}

fn indexed_files(dir: &Path) -> std::io::Result<Vec<(u64, PathBuf)>> {
    let mut files: Vec<(u64, PathBuf)> = fs::read_dir(dir)?
        .filter_map(|entry| {
            let path = entry.ok()?.path();
            let name = path.file_name()?.to_str()?;
            let index = name
                .strip_prefix(PREFIX)?
                .strip_suffix(SUFFIX)?
                .parse()
                .ok()?;
            Some((index, path))
        })
        .collect();
    files.sort();
    Ok(files)
}

impl RotatingLog {
    /// Start a new file in `dir` (created if missing), after any files an
    /// earlier run left there, with a snapshot of `cell`.
    pub fn open(dir: &Path, limits: LogLimits, cell: &Cell) -> Result<RotatingLog, RecordError> {
        if limits.max_files == 0 {
            return Err(RecordError::NoFiles);
        }
        let io = |source| RecordError::Io {
            path: dir.to_owned(),
            source,
        };
        fs::create_dir_all(dir).map_err(io)?;
        let index = indexed_files(dir)
            .map_err(io)?
            .last()
            .map_or(0, |(last, _)| last + 1);
        let file = create(dir, index)?;
        let mut log = RotatingLog {
            dir: dir.to_owned(),
            limits,
            index,
            file,
            written: 0,
            line: Vec::new(),
        };
        log.write_snapshot(cell)?;
        log.prune()?;
        Ok(log)
    }

    /// Append one step: `event` handled at `t`, the `actions` it produced,
    /// and `cell` as it is afterwards (the snapshot if the file rotates).
    pub fn record(
        &mut self,
        t: Millis,
        event: &Event,
        actions: &[Action],
        cell: &Cell,
    ) -> Result<(), RecordError> {
        self.line.clear();
        super::write_step(&mut self.line, t, event, actions);
        self.write_line()?;
        if self.written >= self.limits.max_bytes {
            self.rotate(cell)?;
        }
        Ok(())
    }

    /// Push buffered lines to the file (the controller does this once per
    /// cycle and on shutdown).
    pub fn flush(&mut self) -> Result<(), RecordError> {
        let path = self.path();
        self.file
            .flush()
            .map_err(|source| RecordError::Io { path, source })
    }

    fn path(&self) -> PathBuf {
        path_of(&self.dir, self.index)
    }

    fn write_line(&mut self) -> Result<(), RecordError> {
        self.line.push(b'\n');
        self.file
            .write_all(&self.line)
            .map_err(|source| RecordError::Io {
                path: self.path(),
                source,
            })?;
        self.written += self.line.len() as u64;
        Ok(())
    }

    fn write_snapshot(&mut self, cell: &Cell) -> Result<(), RecordError> {
        self.line.clear();
        super::write_snapshot(&mut self.line, cell);
        self.write_line()
    }

    fn rotate(&mut self, cell: &Cell) -> Result<(), RecordError> {
        self.flush()?;
        self.index += 1;
        self.file = create(&self.dir, self.index)?;
        self.written = 0;
        self.write_snapshot(cell)?;
        self.prune()
    }

    /// Delete the oldest files beyond `max_files`.
    fn prune(&self) -> Result<(), RecordError> {
        let io = |path: &Path| {
            let path = path.to_owned();
            move |source| RecordError::Io { path, source }
        };
        let files = log_files(&self.dir).map_err(io(&self.dir))?;
        let excess = files.len().saturating_sub(self.limits.max_files);
        for path in &files[..excess] {
            fs::remove_file(path).map_err(io(path))?;
        }
        Ok(())
    }
}

fn path_of(dir: &Path, index: u64) -> PathBuf {
    dir.join(format!("{PREFIX}{index:06}{SUFFIX}"))
}

fn create(dir: &Path, index: u64) -> Result<BufWriter<File>, RecordError> {
    let path = path_of(dir, index);
    match File::create_new(&path) {
        Ok(file) => Ok(BufWriter::new(file)),
        Err(source) => Err(RecordError::Io { path, source }),
    }
}
