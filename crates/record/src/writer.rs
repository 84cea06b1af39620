//! The crash-safe incremental `.wemg` writer.
//!
//! The file is the incremental variant of the project's format (crates/io/FORMAT.md,
//! "Incremental files"): the preamble with `"incremental": true`, then rows as they are
//! recorded, then on [`IncrementalWriter::finish`] an `# end:` line with the row count and
//! the quirks found while recording. Rows are written and the file is `fsync`ed at least
//! every [`SYNC_INTERVAL`], so after a kill or a power loss everything up to the last second is
//! on disk; the reader takes an unclosed file to its last complete row and says so.
//!
//! Nothing is overwritten: the file is created with `create_new` (atomic), and when the name
//! is taken the next free `-2`, `-3`, ... name is used; [`IncrementalWriter::path`] tells which.

use std::fs::{File, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};
use wristemg_core::{Gesture, Phase, Quirk};
use wristemg_io::wemg::{self, END_PREFIX, End, Header};

/// Longest time between two `fsync`s of a recording.
pub const SYNC_INTERVAL: Duration = Duration::from_secs(1);
/// Most alternative names tried when a file name is taken.
pub const MAX_NAME_TRIES: u32 = 1000;

/// Errors of the writer, naming the file.
#[derive(Debug, thiserror::Error)]
pub enum WriteError {
    /// An I/O error.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The error.
        #[source]
        source: std::io::Error,
    },
    /// The header cannot be written, or no free name.
    #[error("{path}: {message}")]
    Invalid {
        /// The file.
        path: PathBuf,
        /// Why.
        message: String,
    },
}

/// Writes one recording incrementally.
#[derive(Debug)]
pub struct IncrementalWriter {
    path: PathBuf,
    file: File,
    buf: Vec<u8>,
    width: usize,
    rows: usize,
    last_sync: Instant,
    quirks: Vec<Quirk>,
    renamed: bool,
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> WriteError + '_ {
    move |source| WriteError::Io {
        path: path.to_path_buf(),
        source,
    }
}

impl IncrementalWriter {
    /// Creates `dir/<stem>.wemg` (or the first free `dir/<stem>-N.wemg`) and writes the
    /// preamble of `header` (marked incremental, count 0), synced to disk with the folder.
    pub fn create(dir: &Path, stem: &str, header: &Header) -> Result<Self, WriteError> {
        let mut h = header.clone();
        h.incremental = true;
        h.samples = 0;
        let pre = wemg::preamble(&h).map_err(|message| WriteError::Invalid {
            path: dir.join(stem),
            message,
        })?;
        let mut chosen = None;
        for n in 1..=MAX_NAME_TRIES {
            let name = if n == 1 {
                format!("{stem}.wemg")
            } else {
                format!("{stem}-{n}.wemg")
            };
            let p = dir.join(name);
            match OpenOptions::new().write(true).create_new(true).open(&p) {
                Ok(f) => {
                    chosen = Some((p, f, n > 1));
                    break;
                }
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => continue,
                Err(e) => return Err(io(&p)(e)),
            }
        }
        let Some((path, mut file, renamed)) = chosen else {
            return Err(WriteError::Invalid {
                path: dir.join(stem),
                message: format!("{MAX_NAME_TRIES} names taken; choose another --out folder"),
            });
        };
        file.write_all(&pre).map_err(io(&path))?;
        file.sync_all().map_err(io(&path))?;
        // The new name itself must survive a power loss: sync the folder too.
        if let Ok(d) = File::open(dir) {
            let _ = d.sync_all();
        }
        let width = 1 + h.channels + h.force.len() + h.imu.as_ref().map_or(0, |v| v.len());
        Ok(IncrementalWriter {
            path,
            file,
            buf: Vec::with_capacity(64 * 1024),
            width,
            rows: 0,
            last_sync: Instant::now(),
            quirks: Vec::new(),
            renamed,
        })
    }

    /// The file being written.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// True when the wanted name was taken and a `-N` name was chosen.
    pub fn was_renamed(&self) -> bool {
        self.renamed
    }

    /// Rows written so far (including those not yet synced).
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// Adds a quirk for the end line.
    pub fn add_quirk(&mut self, q: Quirk) {
        self.quirks.push(q);
    }

    /// Appends one row: `values` = time, EMG, force, IMU in column order. Syncs when the last
    /// sync is [`SYNC_INTERVAL`] old.
    pub fn push(
        &mut self,
        values: &[f64],
        gesture: Option<Gesture>,
        phase: Option<Phase>,
    ) -> Result<(), WriteError> {
        if values.len() != self.width {
            return Err(WriteError::Invalid {
                path: self.path.clone(),
                message: format!(
                    "a row of {} values, the columns need {}",
                    values.len(),
                    self.width
                ),
            });
        }
        wemg::write_row(&mut self.buf, values, gesture, phase);
        self.rows += 1;
        if self.last_sync.elapsed() >= SYNC_INTERVAL {
            self.sync()?;
        }
        Ok(())
    }

    /// Writes the buffered rows and `fsync`s the file.
    pub fn sync(&mut self) -> Result<(), WriteError> {
        if !self.buf.is_empty() {
            self.file.write_all(&self.buf).map_err(io(&self.path))?;
            self.buf.clear();
        }
        self.file.sync_data().map_err(io(&self.path))?;
        self.last_sync = Instant::now();
        Ok(())
    }

    /// Call often: syncs when due even if no row came (a silent device).
    pub fn tick(&mut self) -> Result<(), WriteError> {
        if self.last_sync.elapsed() >= SYNC_INTERVAL {
            self.sync()?;
        }
        Ok(())
    }

    /// Writes the rest, the `# end:` line, and syncs. Returns the path and the row count.
    pub fn finish(mut self) -> Result<(PathBuf, usize), WriteError> {
        let end = End {
            samples: self.rows,
            quirks: std::mem::take(&mut self.quirks),
        };
        let json = serde_json::to_string(&end).map_err(|e| WriteError::Invalid {
            path: self.path.clone(),
            message: e.to_string(),
        })?;
        self.buf.extend_from_slice(END_PREFIX.as_bytes());
        self.buf.extend_from_slice(json.as_bytes());
        self.buf.push(b'\n');
        self.sync()?;
        Ok((self.path, self.rows))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use wristemg_core::{LabelSource, Meta, Recording, Signals};

    fn header() -> Header {
        let mut r = Recording::new(Meta::default(), 200.0, Signals::new(2, vec![]).unwrap());
        r.time_s = Some(vec![]);
        r.labels.gesture = Some(vec![]);
        r.labels.phase = Some(vec![]);
        r.labels.source = LabelSource::ProtocolTiming;
        wemg::header_of(&r)
    }

    #[test]
    fn rows_are_readable_before_and_after_finish_and_names_are_never_reused() {
        let dir = tempfile::tempdir().unwrap();
        let mut w = IncrementalWriter::create(dir.path(), "s", &header()).unwrap();
        for i in 0..10 {
            let t = i as f64 / 200.0;
            w.push(
                &[t, i as f64, -(i as f64)],
                Some(Gesture::Neutral),
                Some(Phase::Rest),
            )
            .unwrap();
        }
        w.sync().unwrap();
        // Readable while still open: 10 rows, marked unfinished.
        let r = wemg::read(w.path()).unwrap();
        assert_eq!(r.len(), 10);
        assert_eq!(r.quirks[0].kind, "unfinished");
        w.add_quirk(Quirk {
            kind: "gap".into(),
            detail: "x".into(),
        });
        w.push(&[1.0, 5.0, 5.0], None, None).unwrap();
        let (p, n) = w.finish().unwrap();
        assert_eq!(n, 11);
        let r = wemg::read(&p).unwrap();
        assert_eq!(r.len(), 11);
        assert_eq!(r.emg.row(10), &[5.0, 5.0]);
        assert_eq!(r.quirks.len(), 1);
        assert_eq!(r.quirks[0].kind, "gap");
        let before = std::fs::read(&p).unwrap();
        // The same stem again: a new name, the first file untouched.
        let w2 = IncrementalWriter::create(dir.path(), "s", &header()).unwrap();
        assert!(w2.was_renamed());
        assert_eq!(w2.path().file_name().unwrap(), "s-2.wemg");
        assert_eq!(std::fs::read(&p).unwrap(), before);
        // A wrong row width is an error naming the file.
        let mut w2 = w2;
        let e = w2.push(&[0.0], None, None).unwrap_err().to_string();
        assert!(e.contains("s-2.wemg") && e.contains("need 3"), "{e}");
    }
}
