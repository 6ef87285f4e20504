//! Seeds of independent random streams derived from one seed and an index.

/// The seed of stream `index` of a family seeded with `seed` (SplitMix64 of both), so that,
/// e.g., each swimmer's draws depend neither on the batch size nor on the other swimmers.
pub fn indexed_seed(seed: u64, index: usize) -> u64 {
    let mut z = seed ^ (index as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15).wrapping_add(0x632B_E59B_D9B4_E019);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}
