//! Content hashes of the files a run writes and later reads back (checkpoints, saved batch
//! states) and of the files a problem reads (meshes, packings): a file changed by one bit, or cut
//! short, is refused on load instead of being resumed.
//!
//! The hash is 64-bit FNV-1a: `h₀ = 0xcbf29ce484222325`, `h ← (h ⊕ b)·0x100000001b3 mod 2⁶⁴` for
//! each byte `b`. Each step is a bijection of `h` for a given byte, so two inputs that differ in
//! one byte always hash differently; it detects corruption, it is not a defence against forgery.
//!
//! A sealed binary file is `FXDM` (4 bytes), the format name's length (u32, little-endian), the
//! format name, the payload's length (u64), the hash of name and payload (u64), then the payload.

use crate::error::{Error, Result};

const MAGIC: &[u8; 4] = b"FXDM";
const OFFSET: u64 = 0xcbf2_9ce4_8422_2325;
const PRIME: u64 = 0x0100_0000_01b3;

/// FNV-1a of `bytes`, continued from `h` (start from [`fnv1a`] of nothing, or `OFFSET`).
fn fnv_from(mut h: u64, bytes: &[u8]) -> u64 {
    for &b in bytes {
        h ^= u64::from(b);
        h = h.wrapping_mul(PRIME);
    }
    h
}

/// The 64-bit FNV-1a hash of `bytes`.
pub fn fnv1a(bytes: &[u8]) -> u64 {
    fnv_from(OFFSET, bytes)
}

/// The hash as 16 hex digits.
pub fn hex(h: u64) -> String {
    format!("{h:016x}")
}

/// The content hash of a file (16 hex digits); an unreadable file is an input error on `field`.
pub fn file_digest(path: &std::path::Path, file: &str, field: &str) -> Result<String> {
    let bytes =
        std::fs::read(path).map_err(|e| Error::input(file, field, path.display(), &format!("cannot be read: {e}")))?;
    Ok(hex(fnv1a(&bytes)))
}

/// `payload` sealed as a file of format `format` (see the module doc).
pub fn seal(format: &str, payload: &[u8]) -> Vec<u8> {
    let name = format.as_bytes();
    let h = fnv_from(fnv1a(name), payload);
    let mut out = Vec::with_capacity(payload.len() + name.len() + 24);
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&(name.len() as u32).to_le_bytes());
    out.extend_from_slice(name);
    out.extend_from_slice(&(payload.len() as u64).to_le_bytes());
    out.extend_from_slice(&h.to_le_bytes());
    out.extend_from_slice(payload);
    out
}

/// The format name in the header of a sealed file, if it has one (its content not checked).
pub fn format_of(bytes: &[u8]) -> Option<&str> {
    if bytes.get(0..4) != Some(MAGIC.as_slice()) {
        return None;
    }
    let nlen = u32::from_le_bytes(bytes.get(4..8)?.try_into().ok()?) as usize;
    std::str::from_utf8(bytes.get(8..8usize.checked_add(nlen)?)?).ok()
}

/// The payload of a file sealed by [`seal`] with format `format`; `file` names it in errors. A
/// file of another format, cut short, extended or changed in any byte is an input error.
pub fn open<'a>(bytes: &'a [u8], format: &str, file: &str) -> Result<&'a [u8]> {
    let bad = |why: String| Error::input(file, "(file)", "", &why);
    let take = |at: usize, n: usize| bytes.get(at..at + n);
    if take(0, 4) != Some(MAGIC.as_slice()) {
        return Err(bad(format!("not a sealed femxdem file (expected a {format} file)")));
    }
    let nlen = take(4, 4).map(|b| u32::from_le_bytes(b.try_into().unwrap_or([0; 4])) as usize).unwrap_or(0);
    let name = take(8, nlen).ok_or_else(|| bad("cut short in its header".into()))?;
    if name != format.as_bytes() {
        return Err(bad(format!("is a {} file, expected {format}", String::from_utf8_lossy(name))));
    }
    let at = 8 + nlen;
    let head = take(at, 16).ok_or_else(|| bad("cut short in its header".into()))?;
    let plen = u64::from_le_bytes(head[..8].try_into().unwrap_or([0; 8]));
    let want = u64::from_le_bytes(head[8..].try_into().unwrap_or([0; 8]));
    let payload = &bytes[at + 16..];
    if payload.len() as u64 != plen {
        return Err(bad(format!(
            "holds {} bytes of content where its header says {plen}: it was cut short or extended",
            payload.len()
        )));
    }
    let got = fnv_from(fnv1a(name), payload);
    if got != want {
        return Err(bad(format!(
            "its content hash is {} where it was written with {}: the file was changed or corrupted since it was written",
            hex(got),
            hex(want)
        )));
    }
    Ok(payload)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fnv1a_matches_its_reference_values() {
        // The published test vectors of 64-bit FNV-1a.
        assert_eq!(fnv1a(b""), 0xcbf29ce484222325);
        assert_eq!(fnv1a(b"a"), 0xaf63dc4c8601ec8c);
        assert_eq!(fnv1a(b"foobar"), 0x85944171f73967e8);
    }

    #[test]
    fn every_flipped_bit_and_every_cut_is_refused() {
        let payload: Vec<u8> = (0..200u32).map(|i| (i * 37 % 251) as u8).collect();
        let s = seal("test-1", &payload);
        assert_eq!(open(&s, "test-1", "f").unwrap(), payload.as_slice());
        for byte in 0..s.len() {
            for bit in 0..8 {
                let mut t = s.clone();
                t[byte] ^= 1 << bit;
                assert!(open(&t, "test-1", "f").is_err(), "a flip of bit {bit} of byte {byte} was accepted");
            }
        }
        for cut in 0..s.len() {
            assert!(open(&s[..cut], "test-1", "f").is_err(), "a cut at {cut} was accepted");
        }
        let e = open(&s, "other-2", "f").unwrap_err().to_string();
        assert!(e.contains("is a test-1 file, expected other-2"), "{e}");
    }
}
