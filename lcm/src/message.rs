//! The `Message` trait implemented by every generated LCM type.

use crate::codec::{Codec, DecodeError, EncodeError, Reader};

/// A complete LCM message type: an LCM struct with its fingerprint.
pub trait Message: Codec {
    /// lcm-gen's fingerprint of the type (the recursive hash), sent as the first 8 bytes.
    const FINGERPRINT: u64;
    /// The fully qualified LCM name, e.g. `telestudy.hand_pose_t`.
    const TYPE_NAME: &'static str;

    /// Encodes with the 8-byte fingerprint prefix, or refuses inconsistent data.
    fn encode(&self) -> Result<Vec<u8>, EncodeError> {
        let mut buf = Vec::with_capacity(64);
        buf.extend_from_slice(&Self::FINGERPRINT.to_be_bytes());
        self.encode_one(&mut buf)?;
        Ok(buf)
    }

    /// Decodes a whole message: fingerprint, body, and nothing after it.
    fn decode(bytes: &[u8]) -> Result<Self, DecodeError> {
        let mut r = Reader::new(bytes);
        let found =
            u64::from_be_bytes(r.take(8)?.try_into().map_err(|_| DecodeError::Truncated {
                offset: 0,
                needed: 8,
            })?);
        if found != Self::FINGERPRINT {
            return Err(DecodeError::Fingerprint {
                expected: Self::FINGERPRINT,
                found,
            });
        }
        let v = Self::decode_one(&mut r)?;
        match r.remaining() {
            0 => Ok(v),
            count => Err(DecodeError::TrailingBytes { count }),
        }
    }
}
