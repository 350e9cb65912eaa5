//! [`Key`]: the pre-shared key of the HMAC-SHA256 tag.

use core::fmt;
use core::str::FromStr;

use hmac::{Hmac, Mac};
use sha2::Sha256;

/// HMAC-SHA256 as used for the datagram tag.
pub(crate) type HmacSha256 = Hmac<Sha256>;

/// A pre-shared key can not be built.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum KeyError {
    /// Fewer than [`Key::MIN_LEN`] bytes.
    #[error("key of {len} bytes is too short: at least {min} bytes (32 recommended)")]
    TooShort {
        /// Bytes given.
        len: usize,
        /// [`Key::MIN_LEN`].
        min: usize,
    },
    /// A hex string with an odd number of digits.
    #[error("hex key has an odd number of digits ({len})")]
    OddHexLength {
        /// Digits given (after trimming white space).
        len: usize,
    },
    /// A character that is not a hex digit.
    #[error("hex key has {found:?} at position {position}, not a hex digit")]
    BadHexDigit {
        /// Index of the character in the trimmed string, from 0.
        position: usize,
        /// The character.
        found: char,
    },
}

/// The pre-shared key that authenticates datagrams with HMAC-SHA256.
///
/// It holds the HMAC state prepared from the key, so tagging a datagram copies that state and
/// allocates nothing. `Debug` shows only the key's length.
#[derive(Clone)]
pub struct Key {
    mac: HmacSha256,
    len: usize,
}

impl Key {
    /// Shortest key accepted, in bytes. Use 32 random bytes.
    pub const MIN_LEN: usize = 16;

    /// A key from raw bytes, at least [`Key::MIN_LEN`] of them.
    pub fn from_bytes(bytes: &[u8]) -> Result<Self, KeyError> {
        if bytes.len() < Self::MIN_LEN {
            return Err(KeyError::TooShort {
                len: bytes.len(),
                min: Self::MIN_LEN,
            });
        }
        // HMAC takes keys of any length, so this cannot fail.
        let mac = HmacSha256::new_from_slice(bytes).map_err(|_| KeyError::TooShort {
            len: bytes.len(),
            min: Self::MIN_LEN,
        })?;
        Ok(Self {
            mac,
            len: bytes.len(),
        })
    }

    /// A key from hex digits (either case; white space around it, such as the newline at the
    /// end of a key file, is ignored), at least 2 × [`Key::MIN_LEN`] digits.
    pub fn from_hex(hex: &str) -> Result<Self, KeyError> {
        let hex = hex.trim();
        let digits = hex.as_bytes();
        if !digits.len().is_multiple_of(2) {
            return Err(KeyError::OddHexLength { len: digits.len() });
        }
        let digit = |position: usize| -> Result<u8, KeyError> {
            let b = digits[position];
            match b {
                b'0'..=b'9' => Ok(b - b'0'),
                b'a'..=b'f' => Ok(b - b'a' + 10),
                b'A'..=b'F' => Ok(b - b'A' + 10),
                _ => Err(KeyError::BadHexDigit {
                    position,
                    // Report the whole (possibly multi-byte) character that starts here or
                    // contains this byte.
                    found: hex
                        .char_indices()
                        .take_while(|&(i, _)| i <= position)
                        .last()
                        .map_or('?', |(_, c)| c),
                }),
            }
        };
        let mut bytes = Vec::with_capacity(digits.len() / 2);
        for i in (0..digits.len()).step_by(2) {
            bytes.push(digit(i)? << 4 | digit(i + 1)?);
        }
        Self::from_bytes(&bytes)
    }

    /// Key length in bytes.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Always false: a key has at least [`Key::MIN_LEN`] bytes.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// A fresh HMAC state keyed with this key.
    pub(crate) fn mac(&self) -> HmacSha256 {
        self.mac.clone()
    }
}

impl FromStr for Key {
    type Err = KeyError;
    /// Same as [`Key::from_hex`].
    fn from_str(s: &str) -> Result<Self, KeyError> {
        Self::from_hex(s)
    }
}

impl fmt::Debug for Key {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "Key({} bytes, redacted)", self.len)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hex_and_bytes_give_the_same_tag() {
        let bytes: Vec<u8> = (0u8..32).collect();
        let hex: String = bytes.iter().map(|b| format!("{b:02X}")).collect();
        let a = Key::from_bytes(&bytes).unwrap();
        let b = Key::from_hex(&format!("  {}\n", hex.to_lowercase())).unwrap();
        let c: Key = hex.parse().unwrap();
        let tag = |k: &Key| {
            let mut m = k.mac();
            m.update(b"datagram");
            m.finalize().into_bytes()
        };
        assert_eq!(tag(&a), tag(&b));
        assert_eq!(tag(&a), tag(&c));
        assert_eq!(a.len(), 32);
    }

    #[test]
    fn bad_keys_are_typed_errors() {
        assert_eq!(
            Key::from_bytes(&[0; 15]).unwrap_err(),
            KeyError::TooShort { len: 15, min: 16 }
        );
        assert_eq!(
            Key::from_hex("abc").unwrap_err(),
            KeyError::OddHexLength { len: 3 }
        );
        assert_eq!(
            Key::from_hex(&"00".repeat(15)).unwrap_err(),
            KeyError::TooShort { len: 15, min: 16 }
        );
        let mut s = "00".repeat(16);
        s.replace_range(5..6, "g");
        assert_eq!(
            Key::from_hex(&s).unwrap_err(),
            KeyError::BadHexDigit {
                position: 5,
                found: 'g'
            }
        );
        // A multi-byte character is reported whole, not as a byte.
        let s = format!("{}é", "00".repeat(16));
        assert!(matches!(
            Key::from_hex(&s).unwrap_err(),
            KeyError::BadHexDigit { found: 'é', .. }
        ));
    }

    #[test]
    fn debug_does_not_print_the_key() {
        let k = Key::from_bytes(&[0xAB; 20]).unwrap();
        let d = format!("{k:?}");
        assert_eq!(d, "Key(20 bytes, redacted)");
        assert!(!d.to_lowercase().contains("ab"));
    }
}
