//! Per-iteration random streams. Every random draw of iteration `i` comes from a generator
//! seeded with `(seed, i, stream)`, and the device RNG is reseeded the same way, so a run
//! resumed at iteration `i` draws exactly what an uninterrupted run draws there.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// Stream names, so that e.g. data sampling and quantizer dropout never share draws.
#[derive(Clone, Copy, Debug)]
pub enum Stream {
    Data = 1,
    Model = 2,
    Device = 3,
    /// Weight initialisation, drawn once before iteration 0.
    Init = 4,
}

/// SplitMix64 finaliser: spreads `(seed, iteration, stream)` over all 64 bits.
pub fn mix(seed: u64, iteration: u64, stream: Stream) -> u64 {
    let mut z = seed ^ iteration.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ (stream as u64).wrapping_mul(0xD1B5_4A32_D192_ED03);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

pub fn generator(seed: u64, iteration: u64, stream: Stream) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(mix(seed, iteration, stream))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::RngExt;

    #[test]
    fn streams_are_reproducible_and_distinct() {
        let a: u64 = generator(1, 5, Stream::Data).random();
        let b: u64 = generator(1, 5, Stream::Data).random();
        let c: u64 = generator(1, 5, Stream::Model).random();
        let d: u64 = generator(1, 6, Stream::Data).random();
        assert_eq!(a, b);
        assert_ne!(a, c);
        assert_ne!(a, d);
    }
}
