//! The LCM wire format: big-endian primitives, strings as int32 length (including the NUL)
//! followed by the bytes and a NUL, booleans as int8, nested structs inline without fingerprint.
//!
//! Generated code (see the `lcmgen` crate) is written against this module only.

use thiserror::Error;

/// Why bytes could not be decoded into a message. Never a panic: received bytes are external input.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum DecodeError {
    #[error("fingerprint mismatch: expected {expected:#018x}, found {found:#018x} (wrong type on this channel, or a different version of it)")]
    Fingerprint { expected: u64, found: u64 },
    #[error("truncated message: needed {needed} more bytes at offset {offset}")]
    Truncated { offset: usize, needed: usize },
    #[error("{count} trailing bytes after the message")]
    TrailingBytes { count: usize },
    #[error("field `{field}`: array length {value} is negative")]
    NegativeLength { field: &'static str, value: i64 },
    #[error("field `{field}`: {count} array elements exceed what the message can hold")]
    TooManyElements { field: &'static str, count: usize },
    #[error("structs nested deeper than {max} levels")]
    TooDeep { max: u32 },
    #[error("string at offset {offset}: invalid length {len}")]
    StringLength { offset: usize, len: i64 },
    #[error("string at offset {offset} is not NUL-terminated")]
    StringNotTerminated { offset: usize },
    #[error("string at offset {offset} contains a NUL byte before its end")]
    StringNul { offset: usize },
    #[error("string at offset {offset} is not valid UTF-8")]
    StringUtf8 { offset: usize },
}

/// Why a value could not be encoded. Encoding refuses data that would produce a corrupt message.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum EncodeError {
    #[error("field `{field}`: array has {actual} elements but its size is {expected}")]
    LengthMismatch {
        field: &'static str,
        expected: usize,
        actual: usize,
    },
    #[error("field `{field}`: length member value {value} is negative")]
    NegativeLength { field: &'static str, value: i64 },
    #[error("field `{field}`: string contains a NUL byte, which LCM cannot carry")]
    StringNul { field: &'static str },
    #[error("field `{field}`: string of {len} bytes is too long for LCM")]
    StringTooLong { field: &'static str, len: usize },
}

/// Deepest nesting of structs a decoder follows (recursive types): deeper input is refused
/// instead of overflowing the stack.
pub const MAX_DEPTH: u32 = 256;

/// A cursor over received bytes, with budgets that bound the work hostile input can cause.
#[derive(Debug)]
pub struct Reader<'a> {
    buf: &'a [u8],
    pos: usize,
    /// Array elements still allowed: 2 per byte plus 1024, so that elements of zero wire size
    /// (empty inner arrays, empty structs) cannot make a tiny message decode forever.
    elements_left: usize,
    depth: u32,
}

impl<'a> Reader<'a> {
    pub fn new(buf: &'a [u8]) -> Self {
        Reader {
            buf,
            pos: 0,
            elements_left: buf.len().saturating_mul(2).saturating_add(1024),
            depth: 0,
        }
    }

    /// Accounts for an array of `n` elements about to be decoded.
    pub fn elements(&mut self, n: usize, field: &'static str) -> Result<(), DecodeError> {
        if n > self.elements_left {
            return Err(DecodeError::TooManyElements { field, count: n });
        }
        self.elements_left -= n;
        Ok(())
    }

    /// Enters a nested struct; refuses nesting deeper than [`MAX_DEPTH`].
    pub fn enter(&mut self) -> Result<(), DecodeError> {
        if self.depth >= MAX_DEPTH {
            return Err(DecodeError::TooDeep { max: MAX_DEPTH });
        }
        self.depth += 1;
        Ok(())
    }

    pub fn leave(&mut self) {
        self.depth = self.depth.saturating_sub(1);
    }

    pub fn position(&self) -> usize {
        self.pos
    }

    pub fn remaining(&self) -> usize {
        self.buf.len() - self.pos
    }

    pub fn take(&mut self, n: usize) -> Result<&'a [u8], DecodeError> {
        if self.remaining() < n {
            return Err(DecodeError::Truncated {
                offset: self.pos,
                needed: n - self.remaining(),
            });
        }
        let s = &self.buf[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }

    fn array<const N: usize>(&mut self) -> Result<[u8; N], DecodeError> {
        let mut a = [0u8; N];
        a.copy_from_slice(self.take(N)?);
        Ok(a)
    }

    /// Capacity to reserve for `n` elements: at most 4096 (the vector grows past that as
    /// elements really arrive), so a hostile length cannot make us allocate up front.
    pub fn capacity_hint(&self, n: usize) -> usize {
        n.min(4096)
    }
}

/// A value with an LCM encoding: the primitives, and every generated struct (without fingerprint).
pub trait Codec: Sized {
    fn encode_one(&self, buf: &mut Vec<u8>) -> Result<(), EncodeError>;
    fn decode_one(r: &mut Reader<'_>) -> Result<Self, DecodeError>;
}

macro_rules! numeric {
    ($($t:ty),*) => {$(
        impl Codec for $t {
            #[inline]
            fn encode_one(&self, buf: &mut Vec<u8>) -> Result<(), EncodeError> {
                buf.extend_from_slice(&self.to_be_bytes());
                Ok(())
            }
            #[inline]
            fn decode_one(r: &mut Reader<'_>) -> Result<Self, DecodeError> {
                Ok(<$t>::from_be_bytes(r.array()?))
            }
        }
    )*};
}
numeric!(i8, u8, i16, i32, i64, f32, f64);

impl Codec for bool {
    fn encode_one(&self, buf: &mut Vec<u8>) -> Result<(), EncodeError> {
        buf.push(u8::from(*self));
        Ok(())
    }
    fn decode_one(r: &mut Reader<'_>) -> Result<Self, DecodeError> {
        // As liblcm's C and Python decoders: any non-zero int8 is true.
        Ok(r.array::<1>()?[0] != 0)
    }
}

impl Codec for String {
    fn encode_one(&self, buf: &mut Vec<u8>) -> Result<(), EncodeError> {
        encode_str(self, "string", buf)
    }
    fn decode_one(r: &mut Reader<'_>) -> Result<Self, DecodeError> {
        let offset = r.position();
        let len = i32::decode_one(r)?;
        if len < 1 {
            return Err(DecodeError::StringLength {
                offset,
                len: len.into(),
            });
        }
        let bytes = r.take(len as usize)?;
        let (last, body) = bytes.split_last().unwrap_or((&0, &[]));
        if *last != 0 {
            return Err(DecodeError::StringNotTerminated { offset });
        }
        // An interior NUL would end the string for C readers and cannot be re-encoded.
        if body.contains(&0) {
            return Err(DecodeError::StringNul { offset });
        }
        String::from_utf8(body.to_vec()).map_err(|_| DecodeError::StringUtf8 { offset })
    }
}

/// Encodes a string member, naming the field in errors.
pub fn encode_str(s: &str, field: &'static str, buf: &mut Vec<u8>) -> Result<(), EncodeError> {
    if s.as_bytes().contains(&0) {
        return Err(EncodeError::StringNul { field });
    }
    let len = i32::try_from(s.len() + 1).map_err(|_| EncodeError::StringTooLong {
        field,
        len: s.len(),
    })?;
    len.encode_one(buf)?;
    buf.extend_from_slice(s.as_bytes());
    buf.push(0);
    Ok(())
}

/// The size of a variable dimension, from its length member, at encode time.
pub fn encode_dim(value: i64, field: &'static str) -> Result<usize, EncodeError> {
    usize::try_from(value).map_err(|_| EncodeError::NegativeLength { field, value })
}

/// The size of a variable dimension, from its (already decoded) length member.
pub fn decode_dim(value: i64, field: &'static str) -> Result<usize, DecodeError> {
    usize::try_from(value).map_err(|_| DecodeError::NegativeLength { field, value })
}

/// Refuses an array whose element count disagrees with its declared size.
pub fn check_len(field: &'static str, actual: usize, expected: usize) -> Result<(), EncodeError> {
    if actual == expected {
        Ok(())
    } else {
        Err(EncodeError::LengthMismatch {
            field,
            expected,
            actual,
        })
    }
}
