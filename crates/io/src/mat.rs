//! A MATLAB 5.0 MAT-file (level 5, incl. the compressed v7 variant) reader of our own.
//!
//! (Over 600 lines on purpose: the element parser, the bounded inflation and the recording
//! mapping share the tag and size checks; splitting them would spread one format's limits
//! over several files.)
//!
//! # Why not the `matfile` crate
//! The grip-force recordings (`recording_force_v*.mat`) were saved by a MATLAB session that
//! also held MATLAB class objects (a `string` object `datalogs`, stored as an `mxOPAQUE_CLASS`
//! element with its `MCOS` subsystem data in an unnamed trailing uint8 element, the `None`
//! entry other readers print). The `matfile` crate fails on the whole file when it meets such
//! an element, so it refuses v1, v2, v3, v4 and v6. What we need is the opposite policy: read
//! every numeric array and skip whatever cannot be decoded with a warning
//! ([`Quirk`] kind `skipped_element`). The format is small enough to read directly, which also
//! lets every error name the element and its byte offset.
//!
//! # What is read
//! The 128-byte header (text, subsystem offset, version, endianness indicator `IM`/`MI`), then
//! a sequence of data elements: each an 8-byte tag (data type, byte count) or a 4-byte "small
//! data element" (byte count in the upper 16 bits, type in the lower), data padded to 8 bytes.
//! `miCOMPRESSED` elements hold a zlib stream of further elements (not padded). `miMATRIX`
//! elements of a numeric class (double, single, int8..uint64, incl. logical) become
//! [`MatArray`]s; MATLAB stores values in the smallest type that holds them (a double array
//! of small integers as `miUINT8` or `miINT16`), so every storage type is converted to f64.
//! Imaginary parts are dropped with a quirk; cell, struct, object, char, sparse, function and
//! opaque arrays, unnamed elements and unknown classes or data types are skipped with a quirk.
//!
//! Bounds: a compressed element's stream starts with the tag of the element it holds; its
//! declared byte count is checked (at most [`crate::limits::MAX_ELEMENT_BYTES`], and at most
//! 1032 times the compressed size, zlib's maximum expansion) before the buffer is allocated,
//! and inflating stops at that count (anything after it is ignored with a `trailing_data`
//! quirk). An array's dimensions are checked against [`crate::limits::MAX_VALUES`] and
//! against its data's length before any value is converted. Quirks are kept one per kind.
//!
//! Units: `emg` holding fractions of full scale (every value in [-1, 1], some not whole) is
//! multiplied by 128 to Myo counts; counts are kept. `Ts` must give a rate in 1..=100 000 Hz.
//!
//! Not supported: v4 files (no text header) and v7.3 files (HDF5); both give an error.
//! int64/uint64 values beyond 2^53 lose precision in the f64 conversion.

use crate::limits::{
    MAX_CHANNELS, MAX_DEFLATE_RATIO, MAX_ELEMENT_BYTES, MAX_SAMPLES, MAX_VALUES, QuirkLog,
    check_count, check_rate, clip, try_vec,
};
use crate::{IoError, ReadOptions};
use flate2::read::ZlibDecoder;
use std::io::Read;
use std::path::Path;
use wristemg_core::{EmgUnit, ForceChannel, Hand, Meta, Quirk, Recording, Signals};

/// The nominal rate of the grip-force recordings (Hz), used when `Ts` is absent.
pub const NOMINAL_RATE_HZ: f64 = 200.0;

/// The numeric class of a MAT array.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MatClass {
    /// double (class 6).
    Double,
    /// single (7).
    Single,
    /// int8 (8).
    Int8,
    /// uint8 (9), also used by logical arrays.
    UInt8,
    /// int16 (10).
    Int16,
    /// uint16 (11).
    UInt16,
    /// int32 (12).
    Int32,
    /// uint32 (13).
    UInt32,
    /// int64 (14).
    Int64,
    /// uint64 (15).
    UInt64,
}

impl MatClass {
    fn from_code(c: u8) -> Option<Self> {
        use MatClass::*;
        Some(match c {
            6 => Double,
            7 => Single,
            8 => Int8,
            9 => UInt8,
            10 => Int16,
            11 => UInt16,
            12 => Int32,
            13 => UInt32,
            14 => Int64,
            15 => UInt64,
            _ => return None,
        })
    }

    /// MATLAB's name of the class.
    pub fn name(self) -> &'static str {
        use MatClass::*;
        match self {
            Double => "double",
            Single => "single",
            Int8 => "int8",
            UInt8 => "uint8",
            Int16 => "int16",
            UInt16 => "uint16",
            Int32 => "int32",
            UInt32 => "uint32",
            Int64 => "int64",
            UInt64 => "uint64",
        }
    }
}

fn class_name(code: u8) -> String {
    match code {
        1 => "cell".into(),
        2 => "struct".into(),
        3 => "object".into(),
        4 => "char".into(),
        5 => "sparse".into(),
        16 => "function handle".into(),
        17 => "opaque (MATLAB class object)".into(),
        c => MatClass::from_code(c)
            .map(|m| m.name().to_string())
            .unwrap_or_else(|| format!("unknown class {c}")),
    }
}

/// One numeric array.
#[derive(Debug, Clone, PartialEq)]
pub struct MatArray {
    /// Variable name.
    pub name: String,
    /// Numeric class.
    pub class: MatClass,
    /// Dimensions (at least 2).
    pub dims: Vec<usize>,
    /// The real part, column-major (MATLAB order), converted to f64 without scaling.
    pub real: Vec<f64>,
    /// The data type the values were stored with (e.g. `miINT16`).
    pub stored_as: &'static str,
}

impl MatArray {
    /// Number of rows (first dimension).
    pub fn rows(&self) -> usize {
        self.dims.first().copied().unwrap_or(0)
    }

    /// Number of columns (product of the other dimensions).
    pub fn cols(&self) -> usize {
        self.dims.iter().skip(1).product()
    }

    /// True when one dimension is 1 (a row or column vector, or a scalar).
    pub fn is_vector(&self) -> bool {
        self.dims.iter().filter(|&&d| d != 1).count() <= 1
    }
}

/// The readable content of a MAT-file.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct MatFile {
    /// The header's descriptive text (trimmed).
    pub header_text: String,
    /// True for a big-endian file (`MI`).
    pub big_endian: bool,
    /// The numeric arrays, in file order.
    pub arrays: Vec<MatArray>,
    /// What was skipped and why (kind `skipped_element` or `imaginary_part`).
    pub skipped: Vec<Quirk>,
}

impl MatFile {
    /// The array of that name (exact match first, then ignoring case).
    pub fn get(&self, name: &str) -> Option<&MatArray> {
        self.arrays.iter().find(|a| a.name == name).or_else(|| {
            self.arrays
                .iter()
                .find(|a| a.name.eq_ignore_ascii_case(name))
        })
    }
}

/// True when the bytes start like a level-5 MAT-file.
pub fn sniff(bytes: &[u8]) -> bool {
    bytes.starts_with(b"MATLAB 5.0 MAT-file")
}

struct Parser<'a> {
    path: &'a Path,
    be: bool,
    out: MatFile,
    /// Skipped elements and other oddities, one entry per kind.
    log: QuirkLog,
}

/// One element's tag and data.
struct Element<'a> {
    dtype: u32,
    data: &'a [u8],
    next: usize,
}

impl<'a> Parser<'a> {
    fn err(&self, element: &str, offset: usize, message: impl Into<String>) -> IoError {
        IoError::Mat {
            path: self.path.to_path_buf(),
            element: clip(element),
            offset,
            message: message.into(),
        }
    }

    fn u32_at(&self, b: &[u8], at: usize) -> Option<u32> {
        let s: [u8; 4] = b.get(at..at.checked_add(4)?)?.try_into().ok()?;
        Some(if self.be {
            u32::from_be_bytes(s)
        } else {
            u32::from_le_bytes(s)
        })
    }

    /// Reads the element whose tag starts at `pos` in `buf`.
    fn element<'b>(
        &self,
        buf: &'b [u8],
        pos: usize,
        what: &str,
        padded: bool,
    ) -> Result<Element<'b>, IoError> {
        let first = self.u32_at(buf, pos).ok_or_else(|| {
            self.err(
                what,
                pos,
                format!(
                    "truncated: {} bytes left, expected a tag",
                    buf.len() - pos.min(buf.len())
                ),
            )
        })?;
        if first >> 16 != 0 {
            // Small data element: up to 4 bytes packed into the tag itself.
            let n = (first >> 16) as usize;
            let dtype = first & 0xffff;
            if n > 4 {
                return Err(self.err(
                    what,
                    pos,
                    format!("small element claims {n} bytes (at most 4)"),
                ));
            }
            let data = buf.get(pos + 4..pos + 4 + n).ok_or_else(|| {
                self.err(what, pos, "truncated small data element (expected 8 bytes)")
            })?;
            if buf.len() < pos + 8 {
                return Err(self.err(what, pos, "truncated small data element (expected 8 bytes)"));
            }
            return Ok(Element {
                dtype,
                data,
                next: pos + 8,
            });
        }
        let dtype = first;
        let n = self
            .u32_at(buf, pos + 4)
            .ok_or_else(|| self.err(what, pos, "truncated tag (expected 8 bytes)"))?
            as usize;
        let start = pos + 8;
        let end = start
            .checked_add(n)
            .filter(|&e| e <= buf.len())
            .ok_or_else(|| {
                self.err(
                    what,
                    pos,
                    format!(
                        "truncated: the tag announces {n} bytes but only {} remain",
                        buf.len().saturating_sub(start)
                    ),
                )
            })?;
        let next = if padded {
            start + n.div_ceil(8) * 8
        } else {
            end
        };
        Ok(Element {
            dtype,
            data: &buf[start..end],
            // Tolerate missing padding after the very last element.
            next: next.min(buf.len()),
        })
    }

    /// Parses a stream of top-level elements.
    fn stream(&mut self, buf: &[u8], base: usize, depth: u32) -> Result<(), IoError> {
        let mut pos = base;
        let mut index = 0usize;
        while pos < buf.len() {
            let label = format!("#{index}");
            let el = self.element(buf, pos, &label, true)?;
            match el.dtype {
                15 => {
                    if depth >= 3 {
                        return Err(self.err(&label, pos, "compressed elements nested too deeply"));
                    }
                    let inner = self.inflate(el.data, &label, pos)?;
                    self.stream(&inner, 0, depth + 1).map_err(|e| match e {
                        IoError::Mat {
                            path,
                            element,
                            offset,
                            message,
                        } => IoError::Mat {
                            path,
                            element: format!("{label} (compressed) {element}"),
                            offset,
                            message: format!("{message} (offset within the decompressed data)"),
                        },
                        other => other,
                    })?;
                    // Compressed elements are not padded.
                    pos = pos + 8 + el.data.len();
                }
                14 => {
                    self.matrix(el.data, pos + 8, &label)?;
                    pos = el.next;
                }
                t => {
                    self.skip(format!(
                        "top-level element {label} of data type {t} (expected miMATRIX or \
                         miCOMPRESSED)"
                    ));
                    pos = el.next;
                }
            }
            index += 1;
        }
        Ok(())
    }

    /// Decompresses one miCOMPRESSED element. The stream starts with the tag of the element
    /// it holds; the byte count that tag declares is checked (against
    /// [`MAX_ELEMENT_BYTES`] and against what the compressed bytes can expand to) before the
    /// buffer is allocated, and decompression stops there: anything after the declared
    /// element is ignored with a quirk.
    fn inflate(&mut self, data: &[u8], label: &str, pos: usize) -> Result<Vec<u8>, IoError> {
        let mut dec = ZlibDecoder::new(data);
        let mut tag = [0u8; 8];
        let mut got = 0;
        while got < 8 {
            match dec.read(&mut tag[got..]) {
                Ok(0) => break,
                Ok(k) => got += k,
                Err(e) => {
                    return Err(self.err(
                        label,
                        pos,
                        format!("corrupt or truncated zlib stream ({e})"),
                    ));
                }
            }
        }
        if got < 8 {
            return Err(self.err(
                label,
                pos,
                format!("decompresses to {got} bytes, expected at least an 8-byte element tag"),
            ));
        }
        let first = self.u32_at(&tag, 0).unwrap_or(0);
        let declared: u64 = if first >> 16 != 0 {
            8
        } else {
            8 + u64::from(self.u32_at(&tag, 4).unwrap_or(0))
        };
        let ceiling = (data.len() as u64)
            .saturating_mul(MAX_DEFLATE_RATIO)
            .saturating_add(64);
        if declared > MAX_ELEMENT_BYTES {
            return Err(self.err(
                label,
                pos,
                format!(
                    "the compressed element declares {declared} bytes (at most \
                     {MAX_ELEMENT_BYTES} are read)"
                ),
            ));
        }
        if declared > ceiling {
            return Err(self.err(
                label,
                pos,
                format!(
                    "the compressed element declares {declared} bytes, more than {} compressed \
                     bytes can hold (zlib expands at most {MAX_DEFLATE_RATIO}:1)",
                    data.len()
                ),
            ));
        }
        let mut inner = try_vec(declared as usize, self.path, "a decompressed MAT element")?;
        inner.extend_from_slice(&tag);
        (&mut dec)
            .take(declared - 8)
            .read_to_end(&mut inner)
            .map_err(|e| {
                self.err(
                    label,
                    pos,
                    format!("corrupt or truncated zlib stream ({e})"),
                )
            })?;
        // Anything after the declared element is not read (it would be unbounded).
        let mut probe = [0u8; 1];
        if matches!(dec.read(&mut probe), Ok(n) if n > 0) {
            self.log.push(
                "trailing_data",
                format!(
                    "compressed element {label} holds more than the {declared} bytes its element \
                     declares; the rest was ignored"
                ),
            );
        }
        Ok(inner)
    }

    /// Parses the content of one miMATRIX element.
    fn matrix(&mut self, b: &[u8], offset: usize, label: &str) -> Result<(), IoError> {
        if b.is_empty() {
            self.skip(format!("empty miMATRIX element {label}"));
            return Ok(());
        }
        let flags = self.element(b, 0, label, true)?;
        if flags.dtype != 6 || flags.data.len() != 8 {
            return Err(self.err(
                label,
                offset,
                format!(
                    "array flags: data type {} with {} bytes (expected miUINT32, 8 bytes)",
                    flags.dtype,
                    flags.data.len()
                ),
            ));
        }
        let w = self.u32_at(flags.data, 0).unwrap_or(0);
        let class = (w & 0xff) as u8;
        let complex = (w >> 8) & 0x08 != 0;
        if class == 17 {
            // Opaque: flags, name, type system ("MCOS"), class name, then the object data.
            let name = self.element(b, flags.next, label, true)?;
            let vname = clip(&String::from_utf8_lossy(name.data));
            let cls = self
                .element(b, name.next, label, true)
                .ok()
                .and_then(|ts| self.element(b, ts.next, label, true).ok())
                .map(|c| clip(&String::from_utf8_lossy(c.data)))
                .unwrap_or_default();
            self.skip(format!(
                "'{vname}': a MATLAB class object (opaque element, class '{cls}') cannot be decoded"
            ));
            return Ok(());
        }
        let dims_el = self.element(b, flags.next, label, true)?;
        if dims_el.dtype != 5 || dims_el.data.len() < 8 || dims_el.data.len() % 4 != 0 {
            return Err(self.err(
                label,
                offset,
                format!(
                    "dimensions: data type {} with {} bytes (expected miINT32, at least 2 values)",
                    dims_el.dtype,
                    dims_el.data.len()
                ),
            ));
        }
        let mut dims = Vec::new();
        for k in 0..dims_el.data.len() / 4 {
            let d = self.u32_at(dims_el.data, 4 * k).unwrap_or(0) as i32;
            if d < 0 {
                return Err(self.err(label, offset, format!("negative dimension {d}")));
            }
            dims.push(d as usize);
        }
        let name_el = self.element(b, dims_el.next, label, true)?;
        let full_name = String::from_utf8_lossy(name_el.data);
        // MATLAB names have at most 63 characters; a longer one is kept short.
        let name = clip(&full_name);
        let Some(mclass) = MatClass::from_code(class) else {
            self.skip(format!(
                "'{name}' of class {} cannot be read as a numeric array",
                class_name(class)
            ));
            return Ok(());
        };
        if name.is_empty() {
            self.skip(format!(
                "unnamed {} element {label} (MATLAB's subsystem data for class objects)",
                mclass.name()
            ));
            return Ok(());
        }
        let count = dims
            .iter()
            .try_fold(1usize, |a, &d| a.checked_mul(d))
            .filter(|&c| c <= MAX_VALUES)
            .ok_or_else(|| {
                self.err(
                    &name,
                    offset,
                    format!(
                        "dimensions {:?} hold more than {MAX_VALUES} values (the limit)",
                        &dims[..dims.len().min(8)]
                    ),
                )
            })?;
        let real_el = self.element(b, name_el.next, &name, true)?;
        self.check_len(real_el.dtype, real_el.data, count, &dims, &name, offset)?;
        let (real, stored_as) = self.numbers(real_el.dtype, real_el.data, &name, offset)?;
        if complex {
            let im = self.element(b, real_el.next, &name, true)?;
            self.check_len(im.dtype, im.data, count, &dims, &name, offset)?;
            self.log.push(
                "imaginary_part",
                format!("'{name}' is complex; its imaginary part was ignored"),
            );
        }
        self.out.arrays.push(MatArray {
            name,
            class: mclass,
            dims,
            real,
            stored_as,
        });
        Ok(())
    }

    fn skip(&mut self, detail: String) {
        self.log.push("skipped_element", detail);
    }

    /// Checks that a numeric data element holds exactly `count` values, before converting.
    fn check_len(
        &self,
        dtype: u32,
        d: &[u8],
        count: usize,
        dims: &[usize],
        name: &str,
        offset: usize,
    ) -> Result<(), IoError> {
        let width = match dtype {
            1 | 2 => 1,
            3 | 4 => 2,
            5..=7 => 4,
            9 | 12 | 13 => 8,
            // Not numeric: `numbers` names the problem.
            _ => return Ok(()),
        };
        if d.len() % width == 0 && d.len() / width != count {
            return Err(self.err(
                name,
                offset,
                format!(
                    "the data holds {} values, the dimensions {:?} need {count}",
                    d.len() / width,
                    &dims[..dims.len().min(8)]
                ),
            ));
        }
        Ok(())
    }

    /// Converts a numeric data element to f64.
    fn numbers(
        &self,
        dtype: u32,
        d: &[u8],
        name: &str,
        offset: usize,
    ) -> Result<(Vec<f64>, &'static str), IoError> {
        let be = self.be;
        macro_rules! conv {
            ($t:ty, $n:expr, $label:expr) => {{
                let width: usize = $n;
                if d.len() % width != 0 {
                    return Err(self.err(
                        name,
                        offset,
                        format!(
                            "{} data of {} bytes is not a whole number of {}-byte values",
                            $label,
                            d.len(),
                            $n
                        ),
                    ));
                }
                let mut v = try_vec(d.len() / width, self.path, "a MAT array's values")?;
                v.extend(d.chunks_exact($n).map(|c| {
                    let a: [u8; $n] = c.try_into().unwrap_or([0; $n]);
                    (if be {
                        <$t>::from_be_bytes(a)
                    } else {
                        <$t>::from_le_bytes(a)
                    }) as f64
                }));
                Ok((v, $label))
            }};
        }
        match dtype {
            1 => conv!(i8, 1, "miINT8"),
            2 => conv!(u8, 1, "miUINT8"),
            3 => conv!(i16, 2, "miINT16"),
            4 => conv!(u16, 2, "miUINT16"),
            5 => conv!(i32, 4, "miINT32"),
            6 => conv!(u32, 4, "miUINT32"),
            7 => conv!(f32, 4, "miSINGLE"),
            9 => conv!(f64, 8, "miDOUBLE"),
            12 => conv!(i64, 8, "miINT64"),
            13 => conv!(u64, 8, "miUINT64"),
            t => Err(self.err(name, offset, format!(
                "data type {t} cannot hold numbers (expected miINT8..miUINT64, miSINGLE, miDOUBLE)"
            ))),
        }
    }
}

/// Parses the bytes of a level-5 MAT-file (`path` is only used in errors).
pub fn parse(path: &Path, bytes: &[u8]) -> Result<MatFile, IoError> {
    if bytes.is_empty() {
        return Err(IoError::Empty {
            path: path.to_path_buf(),
            expected: "a MATLAB 5.0 MAT-file",
        });
    }
    let header_err = |m: String| IoError::Mat {
        path: path.to_path_buf(),
        element: "header".into(),
        offset: 0,
        message: m,
    };
    if bytes.len() < 128 {
        return Err(header_err(format!(
            "truncated: {} bytes, expected a 128-byte header",
            bytes.len()
        )));
    }
    let text = String::from_utf8_lossy(&bytes[..116])
        .trim_end_matches(['\0', ' '])
        .to_string();
    if text.starts_with("MATLAB 7.3") {
        return Err(header_err(
            "MAT v7.3 (HDF5) files are not supported; save with -v7".into(),
        ));
    }
    if !sniff(bytes) {
        return Err(header_err(
            "no 'MATLAB 5.0 MAT-file' text (expected a level-5 MAT-file; v4 files are not supported)"
                .into(),
        ));
    }
    let be = match &bytes[126..128] {
        b"IM" => false,
        b"MI" => true,
        other => {
            return Err(header_err(format!(
                "endianness indicator {:?} (expected 'IM' or 'MI')",
                String::from_utf8_lossy(other)
            )));
        }
    };
    let mut p = Parser {
        path,
        be,
        out: MatFile {
            header_text: clip(&text),
            big_endian: be,
            ..MatFile::default()
        },
        log: QuirkLog::default(),
    };
    p.stream(bytes, 128, 0)?;
    let mut out = p.out;
    out.skipped = p.log.into_vec();
    Ok(out)
}

/// `recording_force_v3_2.mat` -> (`v3`, `2`); no suffix -> session `1`.
pub fn subject_session(file_stem: &str) -> (String, String) {
    let s = file_stem
        .strip_prefix("recording_force_")
        .unwrap_or(file_stem);
    match s.split_once('_') {
        Some((a, b)) if !a.is_empty() && !b.is_empty() => (a.to_string(), b.to_string()),
        _ => (s.to_string(), "1".into()),
    }
}

/// The unit of a signal: `fraction` when every value lies in [-1, 1] and some are not whole
/// numbers (a normalised signal), otherwise `counts`.
fn unit_of(values: &[f64]) -> &'static str {
    let bounded = values.iter().all(|v| v.abs() <= 1.0);
    let fractional = values.iter().any(|v| v.fract() != 0.0);
    if bounded && fractional {
        "fraction"
    } else {
        "counts"
    }
}

/// Reads a grip-force MAT-file into a recording.
pub fn read(path: &Path, opts: &ReadOptions) -> Result<Recording, IoError> {
    let bytes = crate::csv_input::read_bytes(path)?;
    parse_recording(path, &bytes, opts)
}

/// Builds a recording from the bytes of a MAT-file: `emg` (samples x channels, either
/// orientation: the axis of length 8 is the channel axis), `Force` (a row or column vector),
/// `Ts` (sample period, s).
pub fn parse_recording(
    path: &Path,
    bytes: &[u8],
    opts: &ReadOptions,
) -> Result<Recording, IoError> {
    let mat = parse(path, bytes)?;
    let mut quirks = mat.skipped.clone();
    let emg = mat.get("emg").ok_or_else(|| IoError::Missing {
        path: path.to_path_buf(),
        what: "variable 'emg'".into(),
        expected: format!(
            "a numeric 'emg' array (samples x 8); found: {}",
            clip(
                &mat.arrays
                    .iter()
                    .map(|a| a.name.as_str())
                    .collect::<Vec<_>>()
                    .join(", ")
            )
        ),
    })?;
    let (rows, cols) = (emg.rows(), emg.cols());
    // MATLAB stores column-major: element (r, c) is real[r + c * rows].
    let transposed = cols != 8 && rows == 8;
    let (n, ch) = if transposed {
        (cols, rows)
    } else {
        (rows, cols)
    };
    check_count(path, "samples of 'emg'", n, MAX_SAMPLES)?;
    check_count(path, "channels of 'emg'", ch, MAX_CHANNELS)?;
    if ch == 0 || n == 0 {
        return Err(IoError::invalid(
            path,
            format!("'emg' is empty (dimensions {:?})", emg.dims),
        ));
    }
    if ch != 8 {
        quirks.push(Quirk {
            kind: "unusual_channel_count".into(),
            detail: format!(
                "'emg' is {rows} x {cols}; no axis of length 8, read as {n} samples x {ch} channels"
            ),
        });
    }
    let mut data = try_vec(n * ch, path, "the EMG samples")?;
    for i in 0..n {
        for c in 0..ch {
            let v = if transposed {
                emg.real[c + i * rows]
            } else {
                emg.real[i + c * rows]
            };
            if !v.is_finite() && !opts.allow_non_finite {
                return Err(IoError::NonFiniteMat {
                    path: path.to_path_buf(),
                    variable: emg.name.clone(),
                    sample: i,
                    channel: c,
                    value: v,
                });
            }
            data.push(v);
        }
    }
    let emg_unit = unit_of(&data);

    let stem = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let (subject, session) = subject_session(&stem);
    let mut meta = Meta {
        subject,
        hand: Hand::Unknown,
        session,
        task: "grip".into(),
        cycle: None,
        source: path.to_path_buf(),
        format: crate::Format::Mat.name().into(),
        ..Meta::default()
    };
    let stored_as = format!("{} as {}", emg.class.name(), emg.stored_as);
    if emg_unit == "fraction" {
        crate::fraction_to_counts(
            &mut meta,
            &mut data,
            &format!("fractions of full scale in [-1, 1] ({stored_as})"),
            &mut quirks,
        );
    } else {
        crate::set_emg_unit(
            &mut meta,
            EmgUnit::MyoCounts,
            &format!("Myo counts ({stored_as})"),
            "none",
        );
    }
    meta.extra.insert("emg_stored_as".into(), stored_as);
    meta.extra.insert(
        "mat_variables".into(),
        clip(
            &mat.arrays
                .iter()
                .map(|a| a.name.as_str())
                .collect::<Vec<_>>()
                .join(","),
        ),
    );
    if !mat.header_text.is_empty() {
        meta.extra
            .insert("mat_header".into(), mat.header_text.clone());
    }

    let mut rate = NOMINAL_RATE_HZ;
    if let Some(ts) = mat.get("Ts") {
        match ts.real.as_slice() {
            [t] => {
                let r = check_rate(
                    path,
                    1.0 / t,
                    &format!("the sample period in variable 'Ts' ({t} s)"),
                )?;
                // 1/0.005 is 200 up to rounding; keep the round number when it is that close.
                rate = if (r - r.round()).abs() < 1e-6 * r {
                    r.round()
                } else {
                    r
                };
                meta.extra.insert("Ts".into(), format!("{t}"));
            }
            _ => quirks.push(Quirk {
                kind: "ignored_variable".into(),
                detail: format!(
                    "'Ts' is not a scalar sample period (dimensions {:?}); rate \
                     {NOMINAL_RATE_HZ} Hz assumed",
                    &ts.dims[..ts.dims.len().min(8)]
                ),
            }),
        }
    }

    let emg_sig = Signals::new(ch, data).map_err(|e| IoError::invalid(path, e.to_string()))?;
    let mut rec = Recording::new(meta, rate, emg_sig);
    if let Some(f) = mat.get("Force") {
        if !f.is_vector() {
            return Err(IoError::invalid(
                path,
                format!(
                    "'Force' has dimensions {:?} (expected a row or column vector)",
                    f.dims
                ),
            ));
        }
        let mut values = f.real.clone();
        if let Some(i) = values.iter().position(|v| !v.is_finite()) {
            if !opts.allow_non_finite {
                return Err(IoError::NonFiniteMat {
                    path: path.to_path_buf(),
                    variable: f.name.clone(),
                    sample: i,
                    channel: 0,
                    value: values[i],
                });
            }
        }
        let unit = unit_of(&values);
        let m = values.len();
        if m != n {
            let ratio = n as f64 / m.max(1) as f64;
            if m == 0 || !(1.0 / 32.0..=32.0).contains(&ratio) {
                return Err(IoError::invalid(
                    path,
                    format!(
                        "'Force' has {m} samples and 'emg' {n}: no plausible ratio (expected equal \
                     lengths or within a factor of 32)"
                    ),
                ));
            }
            // Sample-and-hold onto the EMG's time base: both span the same recording, so EMG
            // sample i takes the last force sample at or before its time, index floor(i*m/n).
            values = (0..n).map(|i| values[i * m / n]).collect();
            quirks.push(Quirk {
                kind: "force_resampled".into(),
                detail: format!(
                    "'Force' had {m} samples for {n} EMG samples; held to the EMG rate \
                     (nearest previous sample)"
                ),
            });
        }
        rec.force.push(ForceChannel {
            name: "Force".into(),
            unit: unit.into(),
            values,
        });
    } else {
        quirks.push(Quirk {
            kind: "no_force".into(),
            detail: "no 'Force' variable".into(),
        });
    }
    if opts.allow_non_finite {
        crate::non_finite_quirk(&rec, &mut quirks);
    }
    rec.quirks = crate::limits::merge_quirks(quirks);
    Ok(rec)
}
