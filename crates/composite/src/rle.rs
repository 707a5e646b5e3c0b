//! Run-length encoding of empty pixels (IceT's active-pixel encoding): the one codec for every
//! image piece that travels with its empty runs encoded (sort-first's sub-images, sort-last's
//! partials and final pieces).
//!
//! Pixels are fixed-size byte strings (`bpp` bytes each), coded in order as runs
//! `empty: u32, literal: u32` (little endian) followed by the `literal` pixels, where an empty
//! pixel equals the format's `empty` value; the runs cover the pixels exactly. Lossless.

/// Why a run-length body could not be decoded.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum RunError {
    /// The body ended inside a run header, after `done` of `n` pixels.
    HeaderCut { done: usize, n: usize },
    /// A run of `empty + literal` pixels runs past the `n` pixels, at pixel `done`.
    Overrun { empty: usize, literal: usize, n: usize, done: usize },
    /// A run of `literal` pixels has only `bytes` bytes.
    LiteralsCut { literal: usize, bytes: usize },
    /// A run of no pixels at all (which would let a body grow without end), at pixel `done`.
    EmptyRun { done: usize },
    /// `bytes` bytes follow the run that covers the last pixel.
    Trailing { bytes: usize },
}

impl std::fmt::Display for RunError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match *self {
            RunError::HeaderCut { done, n } => write!(f, "run header cut off after {done} of {n} pixels"),
            RunError::Overrun { empty, literal, n, done } => {
                write!(f, "runs of {empty} + {literal} pixels overrun {n} pixels at pixel {done}")
            }
            RunError::LiteralsCut { literal, bytes } => write!(f, "a run of {literal} pixels has only {bytes} bytes"),
            RunError::EmptyRun { done } => write!(f, "an empty run at pixel {done}"),
            RunError::Trailing { bytes } => write!(f, "{bytes} bytes after the last run"),
        }
    }
}

impl std::error::Error for RunError {}

/// Appends `pixels` (`bpp` bytes each) to `out` as runs, pixels equal to `empty` (`bpp` bytes)
/// counted instead of written.
pub fn encode_runs(out: &mut Vec<u8>, pixels: &[u8], bpp: usize, empty: &[u8]) {
    debug_assert_eq!(empty.len(), bpp);
    debug_assert_eq!(pixels.len() % bpp, 0);
    let px: Vec<&[u8]> = pixels.chunks_exact(bpp).collect();
    let mut i = 0;
    while i < px.len() {
        let skip = px[i..].iter().take_while(|p| **p == empty).count();
        let literal = px[i + skip..].iter().take_while(|p| **p != empty).count();
        out.extend_from_slice(&(skip as u32).to_le_bytes());
        out.extend_from_slice(&(literal as u32).to_le_bytes());
        for p in &px[i + skip..i + skip + literal] {
            out.extend_from_slice(p);
        }
        i += skip + literal;
    }
}

/// Decodes the `n` pixels (`bpp` bytes each) that the runs of `body` code, `body` holding
/// exactly them; `n` is the receiver's (from a rectangle it checked), never the body's.
pub fn decode_runs(body: &[u8], n: usize, bpp: usize, empty: &[u8]) -> Result<Vec<u8>, RunError> {
    debug_assert_eq!(empty.len(), bpp);
    let mut out = Vec::with_capacity(n * bpp);
    let mut rest = body;
    while out.len() < n * bpp {
        let done = out.len() / bpp;
        let Some((run, tail)) = rest.split_first_chunk::<8>() else {
            return Err(RunError::HeaderCut { done, n });
        };
        let skip = u32::from_le_bytes(run[..4].try_into().expect("4 bytes")) as usize;
        let literal = u32::from_le_bytes(run[4..].try_into().expect("4 bytes")) as usize;
        if skip.saturating_add(literal) > n - done {
            return Err(RunError::Overrun { empty: skip, literal, n, done });
        }
        if tail.len() < literal * bpp {
            return Err(RunError::LiteralsCut { literal, bytes: tail.len() });
        }
        if skip + literal == 0 {
            return Err(RunError::EmptyRun { done });
        }
        for _ in 0..skip {
            out.extend_from_slice(empty);
        }
        out.extend_from_slice(&tail[..literal * bpp]);
        rest = &tail[literal * bpp..];
    }
    if !rest.is_empty() {
        return Err(RunError::Trailing { bytes: rest.len() });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn runs_round_trip(px in proptest::collection::vec(prop_oneof![Just([0u8, 0]), any::<[u8; 2]>()], 0..40)) {
            let bytes: Vec<u8> = px.concat();
            let mut body = Vec::new();
            encode_runs(&mut body, &bytes, 2, &[0, 0]);
            prop_assert_eq!(decode_runs(&body, px.len(), 2, &[0, 0]).unwrap(), bytes);
            // Every cut of the body is an error, never a panic.
            for cut in 0..body.len() {
                prop_assert!(decode_runs(&body[..cut], px.len(), 2, &[0, 0]).is_err());
            }
        }
    }

    #[test]
    fn empty_pixels_cost_a_run_not_their_bytes() {
        let mut px = vec![0u8; 100 * 4];
        px[200..204].copy_from_slice(&[1, 2, 3, 4]);
        let mut body = Vec::new();
        encode_runs(&mut body, &px, 4, &[0; 4]);
        // Two runs: 50 empty + 1 literal, then 49 empty + 0 literals.
        assert_eq!(body.len(), 2 * 8 + 4);
        let mut bad = body.clone();
        bad[..4].copy_from_slice(&1000u32.to_le_bytes());
        assert!(decode_runs(&bad, 100, 4, &[0; 4]).unwrap_err().to_string().contains("overrun"));
        bad = body.clone();
        bad.push(0);
        assert!(decode_runs(&bad, 100, 4, &[0; 4]).unwrap_err().to_string().contains("after the last run"));
        assert_eq!(decode_runs(&[0; 8], 1, 4, &[0; 4]), Err(RunError::EmptyRun { done: 0 }));
    }
}
