//! Small helpers shared by the CSV-based readers: reading a file, iterating records with their
//! line numbers, parsing numbers with a precise error.

use crate::IoError;
use crate::limits::{MAX_FIELD_BYTES, MAX_FILE_BYTES, MAX_LINE_BYTES, clip, try_vec};
use std::io::Read;
use std::path::Path;

/// True for the paths that name standard input (`-`, `/dev/stdin`).
pub(crate) fn is_stdin(path: &Path) -> bool {
    path == Path::new("-") || path == Path::new("/dev/stdin")
}

/// What a non-regular file is, for [`IoError::NotRegular`].
pub(crate) fn kind_of(ft: &std::fs::FileType) -> &'static str {
    #[cfg(unix)]
    {
        use std::os::unix::fs::FileTypeExt;
        if ft.is_char_device() {
            return "character device";
        }
        if ft.is_block_device() {
            return "block device";
        }
        if ft.is_fifo() {
            return "FIFO";
        }
        if ft.is_socket() {
            return "socket";
        }
    }
    if ft.is_dir() {
        return "folder";
    }
    "special file"
}

/// Refuses anything but a regular file (checked before opening: opening a FIFO would block).
pub(crate) fn check_regular(path: &Path) -> Result<std::fs::Metadata, IoError> {
    let md = std::fs::metadata(path).map_err(|e| IoError::io(path, e))?;
    if !md.is_file() {
        return Err(IoError::NotRegular {
            path: path.to_path_buf(),
            kind: kind_of(&md.file_type()),
        });
    }
    Ok(md)
}

/// Reads at most `limit + 1` bytes; more than `limit` is [`IoError::TooLarge`].
fn read_limited(r: impl Read, path: &Path, size_hint: u64, limit: u64) -> Result<Vec<u8>, IoError> {
    let mut buf = try_vec(size_hint.min(limit) as usize, path, "the file's bytes")?;
    r.take(limit + 1)
        .read_to_end(&mut buf)
        .map_err(|e| IoError::io(path, e))?;
    if buf.len() as u64 > limit {
        return Err(IoError::TooLarge {
            path: path.to_path_buf(),
            what: "the file's size".into(),
            limit: format!("at most {limit} bytes"),
        });
    }
    Ok(buf)
}

/// Reads a whole recording file: a regular file of at most [`MAX_FILE_BYTES`] (or standard
/// input for `-` / `/dev/stdin`, equally bounded). Devices, FIFOs and sockets are refused.
pub(crate) fn read_bytes(path: &Path) -> Result<Vec<u8>, IoError> {
    if is_stdin(path) {
        return read_limited(std::io::stdin().lock(), path, 0, MAX_FILE_BYTES);
    }
    let md = check_regular(path)?;
    if md.len() > MAX_FILE_BYTES {
        return Err(IoError::TooLarge {
            path: path.to_path_buf(),
            what: format!("the file's size, {} bytes,", md.len()),
            limit: format!("at most {MAX_FILE_BYTES} bytes"),
        });
    }
    let f = std::fs::File::open(path).map_err(|e| IoError::io(path, e))?;
    read_limited(f, path, md.len(), MAX_FILE_BYTES)
}

/// The first `n` bytes of a regular file (for format detection).
pub(crate) fn read_head(path: &Path, n: u64) -> Result<Vec<u8>, IoError> {
    check_regular(path)?;
    let f = std::fs::File::open(path).map_err(|e| IoError::io(path, e))?;
    let mut buf = Vec::with_capacity(n as usize);
    f.take(n)
        .read_to_end(&mut buf)
        .map_err(|e| IoError::io(path, e))?;
    Ok(buf)
}

/// A CSV reader that does not interpret a header and accepts rows of any length, so that the
/// readers can check the field count themselves and name the offending line.
pub(crate) fn csv_reader(bytes: &[u8], comment: bool) -> csv::Reader<&[u8]> {
    csv::ReaderBuilder::new()
        .has_headers(false)
        .flexible(true)
        .comment(if comment { Some(b'#') } else { None })
        .from_reader(bytes)
}

/// Reads the next record; returns its 1-based line number with it.
pub(crate) fn next_record(
    rdr: &mut csv::Reader<&[u8]>,
    rec: &mut csv::StringRecord,
    path: &Path,
) -> Result<Option<u64>, IoError> {
    match rdr.read_record(rec) {
        Ok(true) => {
            let line = rec.position().map(|p| p.line()).unwrap_or(0);
            if let Some((k, f)) = rec
                .iter()
                .enumerate()
                .find(|(_, f)| f.len() > MAX_FIELD_BYTES)
            {
                return Err(IoError::TooLarge {
                    path: path.to_path_buf(),
                    what: format!(
                        "line {line}, field {}: {} bytes ('{}')",
                        k + 1,
                        f.len(),
                        clip(f)
                    ),
                    limit: format!("at most {MAX_FIELD_BYTES} bytes per field"),
                });
            }
            let bytes = rec.as_slice().len();
            if bytes > MAX_LINE_BYTES {
                return Err(IoError::TooLarge {
                    path: path.to_path_buf(),
                    what: format!("line {line}: {bytes} bytes of fields"),
                    limit: format!("at most {MAX_LINE_BYTES} bytes per line"),
                });
            }
            Ok(Some(line))
        }
        Ok(false) => Ok(None),
        Err(e) => {
            let line = e.position().map(|p| p.line()).unwrap_or(0);
            let message = match e.kind() {
                csv::ErrorKind::Utf8 { .. } => {
                    "invalid UTF-8 text (expected a text CSV file)".into()
                }
                _ => format!("unreadable CSV ({e})"),
            };
            Err(IoError::Syntax {
                path: path.to_path_buf(),
                line,
                message,
            })
        }
    }
}

/// Parses one numeric field. `allow_non_finite` keeps NaN/infinity; otherwise they are an
/// error naming line and column. Values are never altered.
pub(crate) fn parse_num(
    field: &str,
    path: &Path,
    line: u64,
    column: &str,
    allow_non_finite: bool,
) -> Result<f64, IoError> {
    let t = field.trim();
    match t.parse::<f64>() {
        Ok(v) if v.is_finite() || allow_non_finite => Ok(v),
        Ok(_) => Err(IoError::NonFinite {
            path: path.to_path_buf(),
            line,
            column: clip(column),
            value: clip(t),
        }),
        Err(_) => Err(IoError::NotNumeric {
            path: path.to_path_buf(),
            line,
            column: clip(column),
            value: clip(t),
        }),
    }
}

/// Counts non-finite values.
pub(crate) fn count_non_finite(xs: &[f64]) -> usize {
    xs.iter().filter(|v| !v.is_finite()).count()
}

/// Decodes `%XX` escapes; returns `None` when an escape is not valid hex or the result is not
/// UTF-8.
pub(crate) fn percent_decode(s: &str) -> Option<String> {
    let b = s.as_bytes();
    let mut out = Vec::with_capacity(b.len());
    let mut i = 0;
    while i < b.len() {
        if b[i] == b'%' {
            let hex = s.get(i + 1..i + 3)?;
            out.push(u8::from_str_radix(hex, 16).ok()?);
            i += 3;
        } else {
            out.push(b[i]);
            i += 1;
        }
    }
    String::from_utf8(out).ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percent_decoding() {
        assert_eq!(percent_decode("22%3A44%3A18").as_deref(), Some("22:44:18"));
        assert_eq!(percent_decode("a%zz"), None);
        assert_eq!(percent_decode("a%4"), None);
    }

    #[test]
    fn numbers_keep_their_value_or_fail_precisely() {
        let p = Path::new("x.csv");
        assert_eq!(parse_num(" -8.00000000", p, 3, "c", false).unwrap(), -8.0);
        assert!(matches!(
            parse_num("abc", p, 3, "c", false),
            Err(IoError::NotNumeric { line: 3, .. })
        ));
        assert!(matches!(
            parse_num("NaN", p, 4, "c", false),
            Err(IoError::NonFinite { line: 4, .. })
        ));
        assert!(parse_num("inf", p, 4, "c", true).unwrap().is_infinite());
    }
}
