//! Reading with a byte cap: a file, or a (decompressing) stream, never makes an allocation
//! larger than the cap, whatever its header claims.

use std::io::Read;
use std::path::Path;

/// Why a bounded read failed.
#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    /// The file could not be opened or read.
    #[error("cannot read: {0}")]
    Io(#[from] std::io::Error),
    /// The content is larger than the cap.
    #[error("larger than {cap} bytes")]
    TooLarge {
        /// What was read ("file", "main.xml", "compressed stream 0").
        what: String,
        /// The cap, bytes.
        cap: u64,
    },
}

/// Read a whole file of at most `cap` bytes (checked before reading, and while reading for
/// files that grow).
pub fn read_file(path: &Path, cap: u64) -> Result<Vec<u8>, ReadError> {
    let f = std::fs::File::open(path)?;
    let len = f.metadata()?.len();
    if len > cap {
        return Err(ReadError::TooLarge { what: "file".into(), cap });
    }
    read_capped(f, cap, len as usize, "file")
}

/// Read a whole text file of at most [`crate::limits::MAX_TEXT_BYTES`].
pub fn read_text(path: &Path) -> Result<String, ReadError> {
    let b = read_file(path, crate::limits::MAX_TEXT_BYTES)?;
    String::from_utf8(b).map_err(|_| ReadError::Io(std::io::Error::new(std::io::ErrorKind::InvalidData, "not UTF-8")))
}

/// Read `reader` to its end, refusing more than `cap` bytes. `expected` only sizes the first
/// allocation (it is clamped to the cap).
pub fn read_capped(reader: impl Read, cap: u64, expected: usize, what: &str) -> Result<Vec<u8>, ReadError> {
    let mut out = Vec::with_capacity(expected.min(cap as usize).min(64 << 20));
    reader.take(cap.saturating_add(1)).read_to_end(&mut out)?;
    if out.len() as u64 > cap {
        return Err(ReadError::TooLarge { what: what.into(), cap });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_stream_longer_than_the_cap_is_refused_without_reading_it_all() {
        let endless = std::io::repeat(7);
        let e = read_capped(endless, 1000, usize::MAX, "stream").unwrap_err();
        assert!(matches!(e, ReadError::TooLarge { cap: 1000, .. }), "{e}");
        assert_eq!(read_capped(&[1u8, 2, 3][..], 3, 3, "s").unwrap(), vec![1, 2, 3]);
    }
}
