//! The little-endian byte encoding shared by every payload of this crate.
//!
//! Each payload starts with a one-byte tag naming its kind, then `u32` counts and indices and
//! `u64` sums, all little endian. Decoding never trusts a count: it checks that the bytes are
//! there before it allocates, so a truncated or malformed payload gives a [`DecodeError`], never
//! a panic or a huge allocation.

use crate::partition::PartitionError;
use thiserror::Error;

/// Why a byte payload could not be decoded.
#[derive(Clone, Debug, PartialEq, Eq, Error)]
pub enum DecodeError {
    #[error("payload truncated: {what} needs {needed} bytes, {available} left")]
    Truncated { what: &'static str, needed: usize, available: usize },
    #[error("wrong payload kind: expected tag {expected:#04x}, found {found:#04x}")]
    WrongTag { expected: u8, found: u8 },
    #[error("{extra} unexpected bytes after the payload")]
    TrailingBytes { extra: usize },
    #[error("malformed payload: {what}")]
    Malformed { what: &'static str },
    #[error("decoded partition is invalid: {0}")]
    Partition(#[from] PartitionError),
}

/// Payload tags (first byte).
pub(crate) const TAG_STAGE1: u8 = 0x51;
pub(crate) const TAG_STAGE2: u8 = 0x52;
pub(crate) const TAG_ROW_SPLITS: u8 = 0x53;
pub(crate) const TAG_PARTITION: u8 = 0x50;

/// Bytes of the tag, of a `u32` and of a `u64` field.
pub(crate) const TAG_BYTES: usize = 1;
pub(crate) const U32_BYTES: usize = 4;
pub(crate) const U64_BYTES: usize = 8;

pub(crate) struct Writer {
    buf: Vec<u8>,
}

impl Writer {
    pub(crate) fn new(tag: u8, n_bytes: usize) -> Self {
        let mut buf = Vec::with_capacity(n_bytes);
        buf.push(tag);
        Self { buf }
    }

    /// Writes a count or index; every one this crate writes is bounded by validated screen and
    /// grid sizes, which fit in `u32`.
    pub(crate) fn u32(&mut self, v: usize) {
        let v = u32::try_from(v).expect("counts and indices are validated to fit in u32");
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    pub(crate) fn u32s(&mut self, vs: &[usize]) {
        vs.iter().for_each(|&v| self.u32(v));
    }

    pub(crate) fn u64s(&mut self, vs: &[u64]) {
        vs.iter().for_each(|v| self.buf.extend_from_slice(&v.to_le_bytes()));
    }

    pub(crate) fn finish(self) -> Vec<u8> {
        self.buf
    }
}

pub(crate) struct Reader<'a> {
    rest: &'a [u8],
}

impl<'a> Reader<'a> {
    pub(crate) fn new(bytes: &'a [u8], tag: u8) -> Result<Self, DecodeError> {
        let mut reader = Self { rest: bytes };
        let found = reader.take(TAG_BYTES, "tag")?[0];
        if found != tag {
            return Err(DecodeError::WrongTag { expected: tag, found });
        }
        Ok(reader)
    }

    fn take(&mut self, n: usize, what: &'static str) -> Result<&'a [u8], DecodeError> {
        if n > self.rest.len() {
            return Err(DecodeError::Truncated { what, needed: n, available: self.rest.len() });
        }
        let (head, tail) = self.rest.split_at(n);
        self.rest = tail;
        Ok(head)
    }

    /// Bytes for `count` fields of `size` bytes, checked before anything is allocated.
    fn take_array(&mut self, count: usize, size: usize, what: &'static str) -> Result<&'a [u8], DecodeError> {
        let n = count.checked_mul(size).ok_or(DecodeError::Malformed { what: "count overflows" })?;
        self.take(n, what)
    }

    pub(crate) fn u32(&mut self, what: &'static str) -> Result<usize, DecodeError> {
        let b = self.take(U32_BYTES, what)?;
        Ok(u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as usize)
    }

    pub(crate) fn u32s(&mut self, count: usize, what: &'static str) -> Result<Vec<usize>, DecodeError> {
        let b = self.take_array(count, U32_BYTES, what)?;
        Ok(b.chunks_exact(U32_BYTES).map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]]) as usize).collect())
    }

    pub(crate) fn u64s(&mut self, count: usize, what: &'static str) -> Result<Vec<u64>, DecodeError> {
        let b = self.take_array(count, U64_BYTES, what)?;
        Ok(b.chunks_exact(U64_BYTES).map(|c| u64::from_le_bytes(c.try_into().expect("8-byte chunk"))).collect())
    }

    pub(crate) fn finish(self) -> Result<(), DecodeError> {
        match self.rest.len() {
            0 => Ok(()),
            extra => Err(DecodeError::TrailingBytes { extra }),
        }
    }
}
