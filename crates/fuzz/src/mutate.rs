//! Mutations of a valid input: what a corrupt disk, a truncated download, a hand edit or a
//! broken peer does to a file or a message.
//!
//! Byte mutations (any input): bit flips, overwrites with boundary values (0, 0xff, 0x7f, 0x80,
//! `i16`/`i32`/`u32` extremes and `f32` NaN/Inf in both byte orders, number texts such as
//! `1e308`), insertions, deletions, truncation and duplicated ranges. Text mutations (headers,
//! JSON): a number token replaced by a huge, negative, NaN, empty or malformed value (one
//! occurrence, or every occurrence of the same token, which keeps fields that must agree
//! agreeing), a line dropped, duplicated (a duplicate key) or two lines swapped, and a token of
//! the target's own vocabulary inserted.
//!
//! Positions are [`At`]s, fractions of the input's length resolved when applied, so one
//! mutation means something for any input and proptest shrinks it towards the start.

use proptest::prelude::*;

/// A position as a fraction of a length: `At(x)` is `x / 2^64` of the way along (as proptest's
/// `sample::Index`, but constructible, so tests can name positions).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct At(pub u64);

impl At {
    /// The position in `0..size`.
    ///
    /// # Panics
    /// If `size` is 0.
    pub fn index(&self, size: usize) -> usize {
        assert!(size > 0, "a position in an empty range");
        ((size as u128 * u128::from(self.0)) >> 64) as usize
    }

    /// The position `i` of `n` (the start of its fraction).
    pub fn of(i: usize, n: usize) -> At {
        At((((i as u128) << 64).div_ceil(n as u128)) as u64)
    }
}

fn at() -> impl Strategy<Value = At> {
    any::<u64>().prop_map(At)
}

/// One edit of an input (see the module documentation).
#[derive(Clone, Debug)]
pub enum Mutation {
    FlipBit {
        at: At,
        bit: u8,
    },
    Overwrite {
        at: At,
        bytes: Vec<u8>,
    },
    Insert {
        at: At,
        bytes: Vec<u8>,
    },
    Delete {
        at: At,
        len: usize,
    },
    Truncate {
        at: At,
    },
    Duplicate {
        from: At,
        len: usize,
        to: At,
    },
    /// Replaces the `which`-th number token.
    ReplaceNumber {
        which: At,
        with: String,
    },
    /// Replaces every occurrence of the text of the `which`-th number token.
    ReplaceAllNumbers {
        which: At,
        with: String,
    },
    DropLine {
        which: At,
    },
    DuplicateLine {
        which: At,
    },
    SwapLines {
        a: At,
        b: At,
    },
}

/// Values that sit on the edges of what fields hold, as bytes.
pub fn boundary_values() -> Vec<Vec<u8>> {
    let mut v: Vec<Vec<u8>> = vec![vec![0x00], vec![0xff], vec![0x7f], vec![0x80], vec![0x01]];
    for x in [i16::MIN, i16::MAX, -1, 0, 3, 4] {
        v.push(x.to_le_bytes().to_vec());
        v.push(x.to_be_bytes().to_vec());
    }
    for x in [i32::MIN, i32::MAX, -1, 0, 348, 540, 1 << 20] {
        v.push(x.to_le_bytes().to_vec());
        v.push(x.to_be_bytes().to_vec());
    }
    v.push(u32::MAX.to_le_bytes().to_vec());
    v.push(u64::MAX.to_le_bytes().to_vec());
    v.push((1u64 << 63).to_le_bytes().to_vec());
    for x in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY, f32::MAX, -f32::MAX, 1e-45, -0.0, 0.5, 1e20] {
        v.push(x.to_le_bytes().to_vec());
        v.push(x.to_be_bytes().to_vec());
    }
    for s in ["1e308", "-1", "nan", "inf", "0", "-0", "99999999999999999999", "\n", "\n\n", "\0", "\r\n"] {
        v.push(s.as_bytes().to_vec());
    }
    v
}

/// Number texts that readers tend to mishandle: huge, negative, NaN, empty, past `u32`/`i32`/
/// `i64`/`u64`, subnormal, past `f32`, malformed.
pub const NUMBER_TOKENS: &[&str] = &[
    "0",
    "-1",
    "1",
    "2",
    "-0",
    "0.5",
    "1e308",
    "-1e308",
    "1e39",
    "3.5e38",
    "-3.5e38",
    "3e38",
    "-3e38",
    "1e20",
    "-1e20",
    "1e-45",
    "1e-320",
    "nan",
    "NaN",
    "inf",
    "-inf",
    "",
    "65535",
    "65536",
    "32767",
    "32768",
    "1048576",
    "1048577",
    "2147483647",
    "2147483648",
    "-2147483648",
    "4294967295",
    "4294967296",
    "9223372036854775807",
    "9223372036854775808",
    "18446744073709551616",
    "1e400",
    "0x10",
    "1,2",
    "1 2",
    "\"1\"",
    "null",
    "[]",
    "{}",
    "true",
];

/// `n` mutations (1 to `max`); text mutations are drawn more often when `text` is set, and
/// inserted tokens come from `vocabulary` as well as from [`NUMBER_TOKENS`].
pub fn mutations(max: usize, text: bool, vocabulary: &'static [&'static str]) -> impl Strategy<Value = Vec<Mutation>> {
    proptest::collection::vec(mutation(text, vocabulary), 1..=max.max(1))
}

/// One mutation (see [`mutations`]).
pub fn mutation(text: bool, vocabulary: &'static [&'static str]) -> impl Strategy<Value = Mutation> {
    let values = boundary_values();
    let token = prop_oneof![
        proptest::sample::select(NUMBER_TOKENS).prop_map(str::to_string),
        proptest::sample::select(if vocabulary.is_empty() { NUMBER_TOKENS } else { vocabulary })
            .prop_map(str::to_string),
    ];
    let bytes = prop_oneof![
        3 => proptest::sample::select(values),
        1 => proptest::collection::vec(any::<u8>(), 1..16),
        1 => token.clone().prop_map(String::into_bytes),
    ];
    // Text inputs: mostly text mutations (a flipped bit mostly breaks the syntax, which the
    // first lines of a parser catch), with byte mutations one draw in seven.
    let (bin, txt) = if text { (1, 9) } else { (3, 0) };
    prop_oneof![
        bin * 3 => (at(), 0u8..8).prop_map(|(at, bit)| Mutation::FlipBit { at, bit }),
        bin * 3 => (at(), bytes.clone()).prop_map(|(at, bytes)| Mutation::Overwrite { at, bytes }),
        bin * 2 => (at(), bytes).prop_map(|(at, bytes)| Mutation::Insert { at, bytes }),
        bin * 2 => (at(), 1usize..64).prop_map(|(at, len)| Mutation::Delete { at, len }),
        bin => at().prop_map(|at| Mutation::Truncate { at }),
        bin => (at(), 1usize..64, at())
            .prop_map(|(from, len, to)| Mutation::Duplicate { from, len, to }),
        txt * 4 + 1 => (at(), token.clone()).prop_map(|(which, with)| Mutation::ReplaceNumber { which, with }),
        txt + 1 => (at(), token).prop_map(|(which, with)| Mutation::ReplaceAllNumbers { which, with }),
        txt + 1 => at().prop_map(|which| Mutation::DropLine { which }),
        txt + 1 => at().prop_map(|which| Mutation::DuplicateLine { which }),
        txt + 1 => (at(), at()).prop_map(|(a, b)| Mutation::SwapLines { a, b }),
    ]
}

/// `input` with every mutation applied in turn.
pub fn apply_all(input: &[u8], mutations: &[Mutation]) -> Vec<u8> {
    let mut out = input.to_vec();
    for m in mutations {
        out = apply(&out, m);
    }
    out
}

/// `input` with `m` applied (a position-based edit of an empty input leaves it empty, a text
/// edit of an input without numbers or lines leaves it as it is).
pub fn apply(input: &[u8], m: &Mutation) -> Vec<u8> {
    let mut v = input.to_vec();
    let n = v.len();
    let pos = |i: &At| if n == 0 { 0 } else { i.index(n) };
    match m {
        Mutation::FlipBit { at, bit } => {
            if n > 0 {
                v[pos(at)] ^= 1 << bit;
            }
        }
        Mutation::Overwrite { at, bytes } => {
            let at = pos(at);
            for (k, b) in bytes.iter().enumerate() {
                match v.get_mut(at + k) {
                    Some(slot) => *slot = *b,
                    None => v.push(*b),
                }
            }
        }
        Mutation::Insert { at, bytes } => {
            let at = if n == 0 { 0 } else { at.index(n + 1) };
            v.splice(at..at, bytes.iter().copied());
        }
        Mutation::Delete { at, len } => {
            let at = pos(at);
            v.drain(at..(at + len).min(n));
        }
        Mutation::Truncate { at } => v.truncate(pos(at)),
        Mutation::Duplicate { from, len, to } => {
            if n > 0 {
                let from = pos(from);
                let piece = v[from..(from + len).min(n)].to_vec();
                let to = to.index(n + 1);
                v.splice(to..to, piece);
            }
        }
        Mutation::ReplaceNumber { which, with } => {
            let tokens = number_tokens(&v);
            if !tokens.is_empty() {
                let (a, b) = tokens[which.index(tokens.len())];
                v.splice(a..b, with.bytes());
            }
        }
        Mutation::ReplaceAllNumbers { which, with } => {
            let tokens = number_tokens(&v);
            if !tokens.is_empty() {
                let (a, b) = tokens[which.index(tokens.len())];
                let target = v[a..b].to_vec();
                let same: Vec<(usize, usize)> = tokens.into_iter().filter(|&(a, b)| v[a..b] == target[..]).collect();
                // Back to front, so earlier ranges stay valid.
                for &(a, b) in same.iter().rev() {
                    v.splice(a..b, with.bytes());
                }
            }
        }
        Mutation::DropLine { which } => {
            let lines = line_ranges(&v);
            if !lines.is_empty() {
                let (a, b) = lines[which.index(lines.len())];
                v.drain(a..b);
            }
        }
        Mutation::DuplicateLine { which } => {
            let lines = line_ranges(&v);
            if !lines.is_empty() {
                let (a, b) = lines[which.index(lines.len())];
                let line = v[a..b].to_vec();
                v.splice(b..b, line);
            }
        }
        Mutation::SwapLines { a, b } => {
            let lines = line_ranges(&v);
            if lines.len() > 1 {
                let (i, j) = (a.index(lines.len()), b.index(lines.len()));
                let (i, j) = (i.min(j), i.max(j));
                if i != j {
                    let (la, lb) = (lines[i], lines[j]);
                    let mut out = v[..la.0].to_vec();
                    out.extend_from_slice(&v[lb.0..lb.1]);
                    out.extend_from_slice(&v[la.1..lb.0]);
                    out.extend_from_slice(&v[la.0..la.1]);
                    out.extend_from_slice(&v[lb.1..]);
                    v = out;
                }
            }
        }
    }
    v
}

/// Byte ranges of the number tokens of `text`: a digit, or a sign or point followed by a
/// digit, not preceded by a letter, digit or `_` (so `NRRD0004` is a word, not a number), then
/// digits, points and exponents.
pub fn number_tokens(text: &[u8]) -> Vec<(usize, usize)> {
    let word = |b: u8| b.is_ascii_alphanumeric() || b == b'_';
    let mut out = Vec::new();
    let mut i = 0;
    while i < text.len() {
        let starts = text[i].is_ascii_digit()
            || (matches!(text[i], b'-' | b'+' | b'.') && text.get(i + 1).is_some_and(u8::is_ascii_digit));
        if starts && (i == 0 || !word(text[i - 1])) {
            let mut j = i + 1;
            while j < text.len() {
                let b = text[j];
                let exponent_sign = matches!(b, b'-' | b'+') && matches!(text[j - 1], b'e' | b'E');
                if b.is_ascii_digit() || b == b'.' || b == b'e' || b == b'E' || exponent_sign {
                    j += 1;
                } else {
                    break;
                }
            }
            out.push((i, j));
            i = j;
        } else {
            i += 1;
        }
    }
    out
}

/// Byte ranges of the lines of `text`, each with its `\n`.
pub fn line_ranges(text: &[u8]) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    let mut start = 0;
    for (i, &b) in text.iter().enumerate() {
        if b == b'\n' {
            out.push((start, i + 1));
            start = i + 1;
        }
    }
    if start < text.len() {
        out.push((start, text.len()));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn index(i: usize, n: usize) -> At {
        let at = At::of(i, n);
        assert_eq!(at.index(n), i);
        at
    }

    #[test]
    fn number_tokens_skip_words_and_keep_exponents() {
        let t = b"NRRD0004\nsizes: 3 -4 1e-5\nx: (1.5,0,-2)\n";
        let found: Vec<&[u8]> = number_tokens(t).into_iter().map(|(a, b)| &t[a..b]).collect();
        assert_eq!(found, [&b"3"[..], b"-4", b"1e-5", b"1.5", b"0", b"-2"]);
    }

    #[test]
    fn replacing_every_occurrence_keeps_fields_equal() {
        let t = b"a: 4\nb: 4 5\n";
        let m = Mutation::ReplaceAllNumbers { which: index(0, 3), with: "1e308".into() };
        assert_eq!(apply(t, &m), b"a: 1e308\nb: 1e308 5\n");
    }

    #[test]
    fn line_edits() {
        let t = b"a\nb\nc";
        assert_eq!(apply(t, &Mutation::DropLine { which: index(1, 3) }), b"a\nc");
        assert_eq!(apply(t, &Mutation::DuplicateLine { which: index(0, 3) }), b"a\na\nb\nc");
        assert_eq!(apply(t, &Mutation::SwapLines { a: index(0, 3), b: index(1, 3) }), b"b\na\nc");
    }

    #[test]
    fn byte_edits_stay_in_bounds_on_empty_input() {
        let all = [
            Mutation::FlipBit { at: index(0, 1), bit: 3 },
            Mutation::Overwrite { at: index(0, 1), bytes: vec![1, 2] },
            Mutation::Delete { at: index(0, 1), len: 5 },
            Mutation::Truncate { at: index(0, 1) },
            Mutation::Duplicate { from: index(0, 1), len: 9, to: index(0, 1) },
        ];
        for m in &all {
            let out = apply(b"", m);
            assert!(out.len() <= 2, "{m:?}: {out:?}");
        }
        assert_eq!(apply(b"xyz", &Mutation::Truncate { at: index(1, 3) }), b"x");
        assert_eq!(apply(b"xyz", &Mutation::Delete { at: index(1, 3), len: 9 }), b"x");
    }
}
