//! Text headers (NRRD, MetaImage, the JSON sidecar): bounded reading of header lines and
//! parsing of header values with errors that name the file and the field.

use crate::error::VolumeError;
use std::io::{BufRead, Read};
use std::path::Path;
use std::str::FromStr;

/// The most header text read before giving up on finding the end of a header: real headers are
/// a few KiB, and a binary file mistaken for a header must not be read whole.
pub(crate) const MAX_HEADER_BYTES: u64 = 1 << 20;

/// The lines of a text header and where it ends (the end of the stop line, or of the file).
pub(crate) struct HeaderLines {
    /// The lines, without line terminators (`\n` or `\r\n`).
    pub lines: Vec<String>,
    /// The byte offset just after the last line read (where attached data starts).
    pub end: u64,
}

/// Reads lines from `r` until one for which `is_last` holds (that line included) or the end of
/// the file, reading at most [`MAX_HEADER_BYTES`].
pub(crate) fn read_lines(
    path: &Path,
    r: &mut impl BufRead,
    is_last: impl Fn(&str) -> bool,
) -> Result<HeaderLines, VolumeError> {
    let mut lines = Vec::new();
    let mut end = 0u64;
    let mut buf = Vec::new();
    loop {
        buf.clear();
        let n = r
            .by_ref()
            .take(MAX_HEADER_BYTES - end)
            .read_until(b'\n', &mut buf)
            .map_err(|e| VolumeError::io(path, e))?;
        if n == 0 {
            if end >= MAX_HEADER_BYTES {
                return Err(VolumeError::field(
                    path,
                    "header",
                    format!("no end of the header in the first {MAX_HEADER_BYTES} bytes"),
                ));
            }
            return Ok(HeaderLines { lines, end });
        }
        end += n as u64;
        let line = String::from_utf8_lossy(&buf);
        let line = line.trim_end_matches(['\n', '\r']).to_string();
        let last = is_last(&line);
        lines.push(line);
        if last {
            return Ok(HeaderLines { lines, end });
        }
    }
}

/// Reads a whole small text file (a sidecar), refusing one longer than [`MAX_HEADER_BYTES`].
pub(crate) fn read_small(path: &Path) -> Result<String, VolumeError> {
    let mut bytes = Vec::new();
    std::fs::File::open(path)
        .and_then(|f| f.take(MAX_HEADER_BYTES + 1).read_to_end(&mut bytes))
        .map_err(|e| VolumeError::io(path, e))?;
    if bytes.len() as u64 > MAX_HEADER_BYTES {
        return Err(VolumeError::field(
            path,
            "header",
            format!("a header file must be under {MAX_HEADER_BYTES} bytes"),
        ));
    }
    Ok(String::from_utf8_lossy(&bytes).into_owned())
}

/// `value` shortened for an error message.
pub(crate) fn quote(value: &str) -> String {
    const MAX: usize = 60;
    match value.char_indices().nth(MAX) {
        Some((i, _)) => format!("`{}...`", &value[..i]),
        None => format!("`{value}`"),
    }
}

/// One number.
pub(crate) fn number<T: FromStr>(path: &Path, field: &str, value: &str) -> Result<T, VolumeError> {
    value
        .trim()
        .parse()
        .map_err(|_| VolumeError::field(path, field, format!("{} is not a number of the expected kind", quote(value))))
}

/// Exactly `n` numbers separated by white space (or commas).
pub(crate) fn numbers<T: FromStr>(path: &Path, field: &str, value: &str, n: usize) -> Result<Vec<T>, VolumeError> {
    let items: Vec<&str> = value.split(|c: char| c.is_whitespace() || c == ',').filter(|s| !s.is_empty()).collect();
    if items.len() != n {
        return Err(VolumeError::field(path, field, format!("expected {n} numbers, found {}", quote(value))));
    }
    items.iter().map(|s| number(path, field, s)).collect()
}

/// A boolean written `True`/`False` (any case) or `1`/`0`.
pub(crate) fn boolean(path: &Path, field: &str, value: &str) -> Result<bool, VolumeError> {
    match value.trim().to_ascii_lowercase().as_str() {
        "true" | "1" | "yes" => Ok(true),
        "false" | "0" | "no" => Ok(false),
        _ => Err(VolumeError::field(path, field, format!("expected True or False, found {}", quote(value)))),
    }
}

/// The error for a required header field that is absent.
pub(crate) fn missing(path: &Path, field: &str) -> VolumeError {
    VolumeError::field(path, field, "required field is missing")
}
