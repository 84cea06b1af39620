//! The one error type of this crate.

use std::path::PathBuf;

/// Everything that can go wrong while reading or writing recordings.
///
/// Every variant names the file and, where it applies, the line (1-based, as an editor shows
/// it), the column or MAT element, and what was expected. Problems that leave the data usable
/// are not errors: they become [`wristemg_core::Quirk`]s on the recording or data set.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum IoError {
    /// The operating system refused to read or write a file.
    #[error("{}: {source}", .path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// A file with no content at all.
    #[error("{}: the file is empty (expected {expected})", .path.display())]
    Empty {
        /// The file.
        path: PathBuf,
        /// What the file should have held.
        expected: &'static str,
    },
    /// A raw binary file whose size is not a whole number of samples (cut off while copying).
    #[error(
        "{}: {bytes} bytes is not a whole number of {frame_bytes}-byte samples \
         ({expected}); the file looks truncated",
        .path.display()
    )]
    RaggedBinary {
        /// The file.
        path: PathBuf,
        /// Its size in bytes.
        bytes: u64,
        /// The size of one sample (all channels).
        frame_bytes: usize,
        /// The expected layout.
        expected: &'static str,
    },
    /// A CSV row with the wrong number of fields (often a row cut off mid-way).
    #[error(
        "{}: line {line}: {got} fields, expected {expected} ({context})",
        .path.display()
    )]
    ColumnCount {
        /// The file.
        path: PathBuf,
        /// 1-based line number.
        line: u64,
        /// Fields expected (from the header).
        expected: usize,
        /// Fields found.
        got: usize,
        /// What the expectation comes from.
        context: String,
    },
    /// A field that should be a number but is not.
    #[error(
        "{}: line {line}, column '{column}': '{value}' is not a number",
        .path.display()
    )]
    NotNumeric {
        /// The file.
        path: PathBuf,
        /// 1-based line number.
        line: u64,
        /// Column name from the header.
        column: String,
        /// The text found.
        value: String,
    },
    /// NaN or infinity in a signal. Refused by default because a non-finite EMG value poisons
    /// every filter after it; `ReadOptions::allow_non_finite` keeps them (reported as a quirk).
    #[error(
        "{}: line {line}, column '{column}': non-finite value '{value}' (expected a finite \
         number; set allow_non_finite to keep it)",
        .path.display()
    )]
    NonFinite {
        /// The file.
        path: PathBuf,
        /// 1-based line number.
        line: u64,
        /// Column name.
        column: String,
        /// The text found.
        value: String,
    },
    /// NaN or infinity in a MAT-file variable (see [`IoError::NonFinite`]).
    #[error(
        "{}: variable '{variable}', sample {sample}, channel {channel}: non-finite value {value} \
         (expected a finite number; set allow_non_finite to keep it)",
        .path.display()
    )]
    NonFiniteMat {
        /// The file.
        path: PathBuf,
        /// The MAT variable.
        variable: String,
        /// 0-based sample index.
        sample: usize,
        /// 0-based channel index.
        channel: usize,
        /// The value.
        value: f64,
    },
    /// A column or variable that must be present is missing.
    #[error("{}: missing {what} (expected {expected})", .path.display())]
    Missing {
        /// The file.
        path: PathBuf,
        /// What is missing (a column, a MAT variable).
        what: String,
        /// What would have been accepted.
        expected: String,
    },
    /// A line of a text format that does not have the expected shape.
    #[error("{}: line {line}: {message}", .path.display())]
    Syntax {
        /// The file.
        path: PathBuf,
        /// 1-based line number.
        line: u64,
        /// What was wrong and what was expected.
        message: String,
    },
    /// A MAT-file element that cannot be read (truncated, inconsistent sizes).
    #[error("{}: MAT element {element} at byte {offset}: {message}", .path.display())]
    Mat {
        /// The file.
        path: PathBuf,
        /// The element: its variable name when known, else its index.
        element: String,
        /// Byte offset of the element in the (decompressed) stream.
        offset: usize,
        /// What was wrong and what was expected.
        message: String,
    },
    /// An XDF chunk that cannot be read (bad framing, a field out of range, content that does
    /// not fit its chunk).
    #[error("{}: XDF {context}, byte {offset}: {message}", .path.display())]
    Xdf {
        /// The file.
        path: PathBuf,
        /// Where: the chunk (its index from 1, its tag and stream) or the stream.
        context: String,
        /// Byte offset in the file of the field at fault.
        offset: u64,
        /// What was wrong and what was expected.
        message: String,
    },
    /// Two files of one data set with different EMG channel counts.
    #[error(
        "{} has {first_channels} EMG channels but {} has {second_channels}; \
         every recording of a data set must have the same channels",
        .first.display(), .second.display()
    )]
    ChannelMismatch {
        /// The first file.
        first: PathBuf,
        /// Its channel count.
        first_channels: usize,
        /// The file that differs.
        second: PathBuf,
        /// Its channel count.
        second_channels: usize,
    },
    /// A folder without any file this crate can read.
    #[error("{}: no recognisable recording found ({detail})", .path.display())]
    NoRecordings {
        /// The folder.
        path: PathBuf,
        /// What was looked for and what was seen.
        detail: String,
    },
    /// A file whose format cannot be recognised.
    #[error("{}: cannot tell the format ({detail}); name one with --format", .path.display())]
    UnknownFormat {
        /// The file.
        path: PathBuf,
        /// What was seen.
        detail: String,
    },
    /// A format name that is not one of the known ones.
    #[error(
        "unknown format '{value}' (expected one of: pilot-csv, myo-dat, mat, generic-csv, wemg, xdf)"
    )]
    UnknownFormatName {
        /// The name given.
        value: String,
    },
    /// A malformed option string (e.g. a generic CSV column mapping).
    #[error("bad option '{option}': {reason}")]
    BadOption {
        /// The option text.
        option: String,
        /// What was wrong and what was expected.
        reason: String,
    },
    /// The content is readable but does not fit together (e.g. a force vector whose length
    /// has no plausible relation to the EMG's).
    #[error("{}: {message}", .path.display())]
    Invalid {
        /// The file.
        path: PathBuf,
        /// What was wrong and what was expected.
        message: String,
    },
    /// A sampling rate outside the accepted range (see [`crate::limits`]).
    #[error(
        "{}: sampling rate {rate_hz} Hz from {origin} is impossible (expected {}..={} Hz)",
        .path.display(), crate::limits::MIN_RATE_HZ, crate::limits::MAX_RATE_HZ
    )]
    Rate {
        /// The file.
        path: PathBuf,
        /// The rate found.
        rate_hz: f64,
        /// Where it came from (a metadata field, a MAT variable, the timestamps, an option).
        origin: String,
    },
    /// A size claimed by the file, or the file itself, beyond a documented limit
    /// (see [`crate::limits`]).
    #[error("{}: {what} is beyond the limit ({limit})", .path.display())]
    TooLarge {
        /// The file.
        path: PathBuf,
        /// What is too large, with its size and where it is (line, field, element).
        what: String,
        /// The limit.
        limit: String,
    },
    /// A buffer that the machine could not provide.
    #[error("{}: out of memory allocating {bytes} bytes for {what}", .path.display())]
    OutOfMemory {
        /// The file.
        path: PathBuf,
        /// What was being allocated.
        what: String,
        /// Its size in bytes.
        bytes: u64,
    },
    /// A path that is neither a regular file nor a folder (a device, FIFO or socket), or that
    /// is not what the caller needs.
    #[error(
        "{}: is a {kind}, not a regular file (devices, FIFOs and sockets are refused; \
         give '-' to read standard input)",
        .path.display()
    )]
    NotRegular {
        /// The path.
        path: PathBuf,
        /// What it is (`character device`, `FIFO`, ...).
        kind: &'static str,
    },
}

impl IoError {
    /// Wraps an I/O error with the file it concerns.
    pub(crate) fn io(path: &std::path::Path, source: std::io::Error) -> Self {
        IoError::Io {
            path: path.to_path_buf(),
            source,
        }
    }

    /// An [`IoError::Invalid`].
    pub(crate) fn invalid(path: &std::path::Path, message: impl Into<String>) -> Self {
        IoError::Invalid {
            path: path.to_path_buf(),
            message: message.into(),
        }
    }
}
