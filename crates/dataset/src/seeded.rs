//! Keyed random streams: every seeded draw of a sample (its stage pose, its randomised look,
//! a training epoch's mirror) comes from a ChaCha8 generator keyed by the dataset or training
//! seed, the sample's index, a tag naming the group of draws and a sub-stream (a training
//! epoch; 0 where there is none), so that groups added later never move earlier draws and a
//! resumed or sharded run draws what an uninterrupted one does.

/// The generator of (`seed`, `index`, `tag`, `sub`): the four fill its 32-byte key in that
/// order, little-endian.
pub fn stream(seed: u64, index: u64, tag: &[u8; 8], sub: u64) -> rand_chacha::ChaCha8Rng {
    use rand::SeedableRng;
    let mut key = [0u8; 32];
    key[..8].copy_from_slice(&seed.to_le_bytes());
    key[8..16].copy_from_slice(&index.to_le_bytes());
    key[16..24].copy_from_slice(tag);
    key[24..].copy_from_slice(&sub.to_le_bytes());
    rand_chacha::ChaCha8Rng::from_seed(key)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::RngExt;

    /// Each part of the key gives another stream, and the same key the same one.
    #[test]
    fn every_part_of_the_key_moves_the_stream() {
        let first = |mut r: rand_chacha::ChaCha8Rng| r.random::<u64>();
        let base = first(stream(1, 2, b"tag\0\0\0\0\0", 3));
        assert_eq!(base, first(stream(1, 2, b"tag\0\0\0\0\0", 3)));
        for other in [
            stream(9, 2, b"tag\0\0\0\0\0", 3),
            stream(1, 9, b"tag\0\0\0\0\0", 3),
            stream(1, 2, b"gat\0\0\0\0\0", 3),
            stream(1, 2, b"tag\0\0\0\0\0", 9),
            // The parts do not mix: a seed and an index swapped is another stream.
            stream(2, 1, b"tag\0\0\0\0\0", 3),
        ] {
            assert_ne!(base, first(other));
        }
    }
}
