//! The production log: an append-only journal of what the cell did, in the
//! state directory, that survives a kill -9 or a power cut at any instant.
//!
//! Each record is one line, `SEQ UNIX_MS JSON CRC`, where CRC is the CRC32
//! (8 hex digits) of everything before it on the line. A record is
//! committed once its line is written and fsync'd. Only the last line can
//! be cut short by a crash; [`ProductionLog::open`] detects such a torn
//! line (no newline, or a checksum that does not match) and truncates it
//! away. The counts are never stored: they are rebuilt from the committed
//! records, so they can neither lose a record nor count one twice.

use std::fs::{File, OpenOptions};
use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

use serde::{Deserialize, Serialize};

/// The log's file name inside the state directory.
pub const FILE_NAME: &str = "production.log";

/// One thing the cell did. Positions are in the cell frame, mm.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Record {
    /// A workpiece was placed and Verify saw it leave the bin.
    Pick { x_mm: f64, y_mm: f64, layer: u32 },
    /// A grasp at this position failed (the workpiece is still there).
    FailedGrasp { x_mm: f64, y_mm: f64, attempt: u32 },
    /// A workpiece was given up after its grasp attempts.
    Skipped { x_mm: f64, y_mm: f64, attempts: u32 },
    /// The cell entered safe stop.
    Fault { reason: String },
}

/// Counts rebuilt from the committed records.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
pub struct Totals {
    pub picks: u64,
    pub failed_grasps: u64,
    pub skipped: u64,
    pub faults: u64,
    /// Sequence number of the last committed record (0: none yet).
    pub last_seq: u64,
}

impl Totals {
    fn count(&mut self, seq: u64, record: &Record) {
        match record {
            Record::Pick { .. } => self.picks += 1,
            Record::FailedGrasp { .. } => self.failed_grasps += 1,
            Record::Skipped { .. } => self.skipped += 1,
            Record::Fault { .. } => self.faults += 1,
        }
        self.last_seq = seq;
    }
}

#[derive(Debug, thiserror::Error)]
pub enum LogError {
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{}: in use by another process", path.display())]
    Locked { path: PathBuf },
    /// A line before the last is damaged: not a crash but a damaged disk
    /// or a foreign edit. Refusing is the only way not to lose what
    /// follows it.
    #[error("{}:{line} (byte {offset}): damaged record: {what}", path.display())]
    Corrupt {
        path: PathBuf,
        line: usize,
        offset: u64,
        what: String,
    },
}

/// The open log; appends are committed when [`ProductionLog::append`] returns.
#[derive(Debug)]
pub struct ProductionLog {
    file: File,
    path: PathBuf,
    /// Length of the committed records; the file is cut back to it when an
    /// append fails half-way.
    committed_len: u64,
    totals: Totals,
}

impl ProductionLog {
    /// Opens (or creates) the log in `dir`, truncates a torn last line and
    /// rebuilds the counts. Holds an exclusive lock on the file while open.
    pub fn open(dir: &Path) -> Result<(ProductionLog, Totals), LogError> {
        let path = dir.join(FILE_NAME);
        let io = |source| LogError::Io {
            path: path.clone(),
            source,
        };
        let existed = path.exists();
        let mut file = OpenOptions::new()
            .read(true)
            .append(true)
            .create(true)
            .open(&path)
            .map_err(io)?;
        file.try_lock().map_err(|err| match err {
            std::fs::TryLockError::WouldBlock => LogError::Locked { path: path.clone() },
            std::fs::TryLockError::Error(source) => io(source),
        })?;
        if !existed {
            // The new file's name must survive a power cut too.
            File::open(dir).and_then(|d| d.sync_all()).map_err(io)?;
        }
        let mut bytes = Vec::new();
        file.read_to_end(&mut bytes).map_err(io)?;
        let (totals, committed_len) = replay(&bytes, &path)?;
        if committed_len < bytes.len() as u64 {
            tracing::warn!(
                log = %path.display(),
                torn_bytes = bytes.len() as u64 - committed_len,
                "truncating a torn last record"
            );
            file.set_len(committed_len).map_err(io)?;
            file.sync_all().map_err(io)?;
        }
        let log = ProductionLog {
            file,
            path,
            committed_len,
            totals,
        };
        Ok((log, totals))
    }

    /// Appends `record` and returns once it is on disk.
    pub fn append(&mut self, record: Record) -> Result<(), LogError> {
        let seq = self.totals.last_seq + 1;
        let unix_ms = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map_or(0, |d| d.as_millis());
        let json = serde_json::to_string(&record).expect("a Record always serialises");
        let body = format!("{seq} {unix_ms} {json}");
        let line = format!("{body} {:08x}\n", crc32fast::hash(body.as_bytes()));
        let written = self
            .file
            .write_all(line.as_bytes())
            .and_then(|()| self.file.sync_data());
        if let Err(source) = written {
            // Cut a partial line away so that the next append does not
            // follow garbage; if even that fails, open() will.
            let _ = self.file.set_len(self.committed_len);
            return Err(LogError::Io {
                path: self.path.clone(),
                source,
            });
        }
        self.committed_len += line.len() as u64;
        self.totals.count(seq, &record);
        Ok(())
    }

    /// The counts so far, including every record appended since open.
    pub fn totals(&self) -> Totals {
        self.totals
    }
}

/// Counts the valid records of `bytes`; returns the counts and the length of
/// the valid prefix. Only the last line may be invalid (torn).
fn replay(bytes: &[u8], path: &Path) -> Result<(Totals, u64), LogError> {
    let mut totals = Totals::default();
    let mut offset = 0;
    for (index, line) in bytes.split_inclusive(|&b| b == b'\n').enumerate() {
        let parsed = match line.strip_suffix(b"\n") {
            Some(body) => parse_line(body, totals.last_seq + 1),
            None => Err("no newline at the end".to_owned()),
        };
        match parsed {
            Ok(record) => totals.count(totals.last_seq + 1, &record),
            Err(_) if offset + line.len() == bytes.len() => break,
            Err(what) => {
                return Err(LogError::Corrupt {
                    path: path.to_owned(),
                    line: index + 1,
                    offset: offset as u64,
                    what,
                })
            }
        }
        offset += line.len();
    }
    Ok((totals, offset as u64))
}

fn parse_line(line: &[u8], expected_seq: u64) -> Result<Record, String> {
    let line = std::str::from_utf8(line).map_err(|_| "not UTF-8".to_owned())?;
    let (body, crc) = line
        .rsplit_once(' ')
        .ok_or_else(|| "no checksum".to_owned())?;
    let crc = u32::from_str_radix(crc, 16).map_err(|_| format!("bad checksum field {crc:?}"))?;
    let actual = crc32fast::hash(body.as_bytes());
    if crc != actual {
        return Err(format!("checksum {crc:08x}, computed {actual:08x}"));
    }
    let mut fields = body.splitn(3, ' ');
    let seq = fields.next().and_then(|s| s.parse::<u64>().ok());
    if seq != Some(expected_seq) {
        return Err(format!("sequence number {seq:?}, expected {expected_seq}"));
    }
    let json = fields.nth(1).ok_or_else(|| "no record".to_owned())?;
    serde_json::from_str(json).map_err(|err| format!("bad record: {err}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A fresh directory, removed with everything in it when dropped.
    fn temp_dir(name: &str) -> tempfile::TempDir {
        tempfile::Builder::new()
            .prefix(&format!("pickcell-production-log-{name}-"))
            .tempdir()
            .unwrap()
    }

    fn pick(x: f64) -> Record {
        Record::Pick {
            x_mm: x,
            y_mm: 40.0,
            layer: 2,
        }
    }

    fn write_three(dir: &Path) -> u64 {
        let (mut log, totals) = ProductionLog::open(dir).unwrap();
        assert_eq!(totals, Totals::default());
        log.append(pick(200.0)).unwrap();
        log.append(Record::FailedGrasp {
            x_mm: 210.0,
            y_mm: 30.0,
            attempt: 1,
        })
        .unwrap();
        log.append(Record::Fault {
            reason: "alarm 0x11".into(),
        })
        .unwrap();
        std::fs::metadata(dir.join(FILE_NAME)).unwrap().len()
    }

    const THREE: Totals = Totals {
        picks: 1,
        failed_grasps: 1,
        skipped: 0,
        faults: 1,
        last_seq: 3,
    };

    #[test]
    fn counts_are_rebuilt_on_open() {
        let tmp = temp_dir("rebuild");
        let dir = tmp.path();
        write_three(dir);
        let (log, totals) = ProductionLog::open(dir).unwrap();
        assert_eq!(totals, THREE);
        assert_eq!(log.totals(), THREE);
    }

    #[test]
    fn a_torn_last_line_at_every_length_is_truncated_and_not_counted() {
        let tmp = temp_dir("torn");
        let dir = tmp.path();
        let committed = write_three(dir);
        let path = dir.join(FILE_NAME);
        let full = {
            let (mut log, _) = ProductionLog::open(dir).unwrap();
            log.append(pick(190.0)).unwrap();
            std::fs::read(&path).unwrap()
        };
        // Every prefix of the fourth line is what a kill -9 mid-write
        // could leave; none of them may count, and none may survive.
        for cut in committed as usize..full.len() {
            std::fs::write(&path, &full[..cut]).unwrap();
            let (mut log, totals) = ProductionLog::open(dir).unwrap();
            assert_eq!(totals, THREE, "cut at byte {cut}");
            assert_eq!(std::fs::metadata(&path).unwrap().len(), committed);
            // The next record follows on cleanly with the next number.
            log.append(pick(180.0)).unwrap();
            drop(log);
            let (_, totals) = ProductionLog::open(dir).unwrap();
            assert_eq!(totals.picks, 2);
            assert_eq!(totals.last_seq, 4);
        }
    }

    #[test]
    fn a_zero_filled_tail_after_a_power_cut_is_truncated() {
        let tmp = temp_dir("zeros");
        let dir = tmp.path();
        let committed = write_three(dir);
        let path = dir.join(FILE_NAME);
        let mut bytes = std::fs::read(&path).unwrap();
        bytes.extend_from_slice(&[0; 100]);
        bytes.push(b'\n');
        std::fs::write(&path, &bytes).unwrap();
        let (_, totals) = ProductionLog::open(dir).unwrap();
        assert_eq!(totals, THREE);
        assert_eq!(std::fs::metadata(&path).unwrap().len(), committed);
    }

    #[test]
    fn a_damaged_line_before_the_last_is_refused_not_dropped() {
        let tmp = temp_dir("damaged");
        let dir = tmp.path();
        write_three(dir);
        let path = dir.join(FILE_NAME);
        let mut text = std::fs::read_to_string(&path).unwrap();
        let second = text.find('\n').unwrap() + 1;
        text.replace_range(second + 2..second + 3, "9");
        std::fs::write(&path, &text).unwrap();
        let err = ProductionLog::open(dir).unwrap_err().to_string();
        assert!(err.contains("production.log:2 (byte"), "{err}");
        assert!(err.contains("damaged record: checksum"), "{err}");
    }

    #[test]
    fn a_repeated_sequence_number_is_refused() {
        let tmp = temp_dir("repeat");
        let dir = tmp.path();
        write_three(dir);
        let path = dir.join(FILE_NAME);
        let text = std::fs::read_to_string(&path).unwrap();
        let first = text.lines().next().unwrap();
        std::fs::write(&path, format!("{first}\n{text}")).unwrap();
        let err = ProductionLog::open(dir).unwrap_err().to_string();
        assert!(err.contains("sequence number Some(1), expected 2"), "{err}");
    }

    #[test]
    fn a_second_opener_is_refused() {
        let tmp = temp_dir("locked");
        let dir = tmp.path();
        let (_log, _) = ProductionLog::open(dir).unwrap();
        let err = ProductionLog::open(dir).unwrap_err();
        assert!(matches!(err, LogError::Locked { .. }), "{err}");
    }
}
