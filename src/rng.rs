//! Seeded random streams: every random number of sssfit comes from a stream identified by a seed and
//! an index (a pixel, a tile, a batch), so that results are the same whatever the thread count and
//! whatever the order in which the streams are used.

use rand::SeedableRng;
use rand_xoshiro::Xoshiro256PlusPlus;

/// The generator of every stream.
pub type Rng = Xoshiro256PlusPlus;

/// SplitMix64's finaliser: a bijective mix of 64 bits.
#[inline]
pub fn mix64(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// The stream `index` of the family `seed`: independent for different `(seed, index)` pairs.
pub fn stream(seed: u64, index: u64) -> Rng {
    let key = mix64(seed.wrapping_add(0x9e37_79b9_7f4a_7c15))
        ^ mix64(index.wrapping_mul(0xd1b5_4a32_d192_ed03) ^ 0x632b_e59b_d9b4_e019);
    Rng::seed_from_u64(mix64(key))
}

/// A stream identified by two indices (for example a pixel and a batch).
pub fn stream2(seed: u64, a: u64, b: u64) -> Rng {
    stream(seed, mix64(a) ^ b.rotate_left(32) ^ 0x5851_f42d_4c95_7f2d)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::RngExt;

    #[test]
    fn streams_are_reproducible_and_distinct() {
        let draw = |mut r: Rng| (0..4).map(|_| r.random::<u64>()).collect::<Vec<_>>();
        assert_eq!(draw(stream(1, 7)), draw(stream(1, 7)));
        assert_ne!(draw(stream(1, 7)), draw(stream(1, 8)));
        assert_ne!(draw(stream(2, 7)), draw(stream(1, 7)));
        assert_ne!(draw(stream2(1, 2, 3)), draw(stream2(1, 3, 2)));
    }
}
