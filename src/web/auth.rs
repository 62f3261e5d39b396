//! The token that actions on the page need (start and stop a sweep, train, delete): shown on the
//! serial console when `serve` starts, or set in the board profile (`web.token`, checked when the
//! board loads). Compared in constant time.

use std::io::Read;

/// Bytes of randomness in a generated token (shown as 2 hex digits each).
const TOKEN_BYTES: usize = 12;

#[derive(Debug, thiserror::Error)]
pub enum TokenError {
    #[error("reading /dev/urandom for the web token: {0}")]
    Random(#[from] std::io::Error),
}

/// A token from the kernel's random source.
pub fn generate() -> Result<String, TokenError> {
    let mut bytes = [0u8; TOKEN_BYTES];
    std::fs::File::open("/dev/urandom")?.read_exact(&mut bytes)?;
    Ok(bytes.iter().map(|b| format!("{b:02x}")).collect())
}

/// Whether `given` equals `expected`, in time that depends only on their lengths: every byte is
/// compared, and the differences are OR-ed, not branched on.
pub fn matches(expected: &str, given: &str) -> bool {
    let (a, b) = (expected.as_bytes(), given.as_bytes());
    let mut diff = (a.len() ^ b.len()) as u8 | u8::from(a.len() != b.len());
    for i in 0..a.len() {
        // Index b cyclically so the loop runs a's length whatever b is.
        let y = if b.is_empty() { 0 } else { b[i % b.len()] };
        diff |= a[i] ^ y;
    }
    std::hint::black_box(diff) == 0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_the_exact_token_matches() {
        let t = generate().unwrap();
        assert_eq!(t.len(), 2 * TOKEN_BYTES);
        assert_ne!(t, generate().unwrap(), "two tokens differ");
        assert!(matches(&t, &t));
        assert!(!matches(&t, ""));
        assert!(!matches(&t, &t[..t.len() - 1]));
        assert!(!matches(&t, &format!("{t}0")));
        assert!(!matches(&t, &format!("{t}{t}")), "a repeat is longer");
        for i in 0..t.len() {
            let mut b = t.clone().into_bytes();
            b[i] ^= 1;
            assert!(!matches(&t, std::str::from_utf8(&b).unwrap()), "byte {i} flipped");
        }
    }
}
