//! Seeded random numbers. Every stochastic step in the project draws from a [`SeededRng`] whose seed is
//! derived from a base seed and a label naming the step (model, noise type, σ, trial, …), so a result
//! can be re-drawn exactly and two steps never share a stream by accident.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// The generator used everywhere: ChaCha8, portable and reproducible across platforms.
pub type SeededRng = ChaCha8Rng;

/// A generator from a 64-bit seed.
pub fn seeded(seed: u64) -> SeededRng {
    ChaCha8Rng::seed_from_u64(seed)
}

/// SplitMix64's finaliser: a bijective mix of 64 bits.
pub fn mix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// A stable 64-bit hash of bytes (FNV-1a followed by [`mix64`]); the same on every platform and build,
/// unlike `std`'s hasher.
pub fn stable_hash(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xCBF2_9CE4_8422_2325;
    for b in bytes {
        h ^= *b as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01B3);
    }
    mix64(h)
}

/// A key of 16 hex digits: [`stable_hash`] of `bytes`. Every key of the project (a model's, a
/// spec's, a grid's settings) is one.
pub fn key_of(bytes: &[u8]) -> String {
    format!("{:016x}", stable_hash(bytes))
}

/// The key of a value as its JSON says it ([`key_of`]): a spec's key hashes everything its file
/// says, so a result slot never takes a result of another spec.
pub fn json_key<T: serde::Serialize>(value: &T) -> String {
    key_of(
        serde_json::to_string(value)
            .expect("a spec serialises")
            .as_bytes(),
    )
}

/// A seed for the step `label` under the base seed `base`.
pub fn derive_seed(base: u64, label: &str) -> u64 {
    mix64(base ^ stable_hash(label.as_bytes()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::Rng;

    #[test]
    fn same_seed_same_stream_and_labels_differ() {
        let a: Vec<u32> = seeded(7).random_iter().take(4).collect();
        let b: Vec<u32> = seeded(7).random_iter().take(4).collect();
        assert_eq!(a, b);
        assert_ne!(
            derive_seed(42, "gaussian/0.1"),
            derive_seed(42, "gaussian/0.2")
        );
        assert_eq!(derive_seed(42, "x"), derive_seed(42, "x"));
    }

    #[test]
    fn stable_hash_golden() {
        // FNV-1a of the empty input is the offset basis; mix64 of it is fixed forever.
        assert_eq!(stable_hash(b""), mix64(0xCBF2_9CE4_8422_2325));
        assert_eq!(mix64(0), 0xE220_A839_7B1D_CDAF);
    }
}
