//! The memory limit checked before any large allocation, so that an absurd header gives an
//! error that says how big the volume is and what the limit is, not an out-of-memory crash.

use crate::error::VolumeError;

/// The environment variable that overrides the limit (bytes, or with a KiB/MiB/GiB/TiB suffix).
pub const LIMIT_ENV: &str = "SORTFIRST_MEMORY_LIMIT";

/// Bytes this process may allocate for one volume: `SORTFIRST_MEMORY_LIMIT` when set, else the
/// system's available memory (`MemAvailable` of /proc/meminfo), else 8 GiB.
pub fn limit_bytes() -> u64 {
    if let Some(v) = std::env::var(LIMIT_ENV).ok().and_then(|s| parse_bytes(&s)) {
        return v;
    }
    available_bytes().unwrap_or(8 << 30)
}

fn available_bytes() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = text.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib * 1024)
}

/// Parses `850MiB`, `16GiB`, `2G`, `123` (bytes). Decimal and binary suffixes are both taken as
/// binary (the usual meaning for memory).
pub fn parse_bytes(s: &str) -> Option<u64> {
    let s = s.trim();
    let split = s.find(|c: char| !(c.is_ascii_digit() || c == '.')).unwrap_or(s.len());
    let (num, unit) = s.split_at(split);
    let num: f64 = num.parse().ok()?;
    let mult: u64 = match unit.trim().to_ascii_lowercase().as_str() {
        "" | "b" => 1,
        "k" | "kb" | "kib" => 1 << 10,
        "m" | "mb" | "mib" => 1 << 20,
        "g" | "gb" | "gib" => 1 << 30,
        "t" | "tb" | "tib" => 1 << 40,
        _ => return None,
    };
    let v = num * mult as f64;
    (v.is_finite() && v >= 0.0).then_some(v as u64)
}

/// `1.5 GiB`-style text for a byte count.
pub fn human_bytes(bytes: u64) -> String {
    const UNITS: [&str; 5] = ["B", "KiB", "MiB", "GiB", "TiB"];
    let mut v = bytes as f64;
    let mut u = 0;
    while v >= 1024.0 && u + 1 < UNITS.len() {
        v /= 1024.0;
        u += 1;
    }
    if u == 0 {
        format!("{bytes} B")
    } else {
        format!("{v:.1} {}", UNITS[u])
    }
}

/// What a volume too large for memory can do instead.
pub const VOLUME_REMEDY: &str = "convert the volume to a bricked store";

/// Errors when `bytes` for `what` (a volume or its bricks) exceed [`limit_bytes`].
pub fn check_fits(what: &str, bytes: u64) -> Result<(), VolumeError> {
    check_fits_or(what, bytes, VOLUME_REMEDY)
}

/// [`check_fits`] for anything else: the error suggests `remedy` (e.g. "render a smaller
/// --size") beside raising the limit.
pub fn check_fits_or(what: &str, bytes: u64, remedy: &str) -> Result<(), VolumeError> {
    let limit = limit_bytes();
    if bytes > limit {
        return Err(VolumeError::TooLarge {
            what: what.to_string(),
            bytes,
            human: human_bytes(bytes),
            limit,
            limit_human: human_bytes(limit),
            remedy: remedy.to_string(),
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_sizes() {
        assert_eq!(parse_bytes("850MiB"), Some(850 << 20));
        assert_eq!(parse_bytes("2G"), Some(2 << 30));
        assert_eq!(parse_bytes("123"), Some(123));
        assert_eq!(parse_bytes("12 parsecs"), None);
        assert_eq!(human_bytes(3 << 20), "3.0 MiB");
    }
}
