//! The random generator behind every promised seed: ChaCha with 12 rounds, named.
//!
//! Manifests promise that a seed reproduces its draws (`pouch-mc` samples and sensor noise,
//! `pouch-id` starts, posterior walkers and synthetic recordings). `rand::rngs::StdRng` cannot
//! keep that promise: rand documents its algorithm as non-portable, free to change in any
//! release. [`SeededRng`] is the generator by its algorithm's name, `ChaCha12Rng` of the
//! `chacha20` crate (through rand's `chacha` feature), and [`seeded`] seeds it as
//! `SeedableRng::seed_from_u64` does (rand_core's PCG32 expansion of the `u64` into the 32-byte
//! key). rand 0.10's `StdRng` is that same generator with the same seeding, so the switch
//! changed no draw: every figure drawn before it stands (tested below, value for value).
//!
//! Outputs that record a seed record [`RNG_NAME`] beside it (`"rng": "ChaCha12"`).

use rand::SeedableRng;

/// The generator of every seeded draw.
pub type SeededRng = rand::rngs::ChaCha12Rng;

/// Its name, as manifests record it.
pub const RNG_NAME: &str = "ChaCha12";

/// The generator of `seed`.
pub fn seeded(seed: u64) -> SeededRng {
    SeededRng::seed_from_u64(seed)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::Rng;

    /// The first words of seeds 0, 1 and 2^64 − 1, as recorded on this generator (and rand
    /// 0.10's `StdRng`): a change of the algorithm or of its seeding fails here, not silently
    /// in a manifest's draws.
    const KNOWN: [(u64, [u64; 3]); 3] = [
        (
            0,
            [
                0xbb2a_3fb2_cd2c_6f7f,
                0xc601_7c94_8e27_697b,
                0x069d_c102_cf31_0a16,
            ],
        ),
        (
            1,
            [
                0xf968_1a64_d330_1861,
                0xb0f4_d125_cc0d_694a,
                0x6d8f_c15a_3248_c9da,
            ],
        ),
        (
            u64::MAX,
            [
                0x0fa7_9848_2e3d_5fb8,
                0x0a33_70b4_4112_469e,
                0x12a4_3d6f_65c6_1658,
            ],
        ),
    ];

    #[test]
    fn named_generator_keeps_its_recorded_stream() {
        for (seed, words) in KNOWN {
            let mut rng = seeded(seed);
            let got: Vec<u64> = (0..3).map(|_| rng.next_u64()).collect();
            assert_eq!(got, words, "seed {seed}: {got:x?}");
        }
    }

    /// With rand 0.10, `StdRng` is this generator: the switch moved no draw. (A later rand may
    /// change `StdRng`; then this test, not [`named_generator_keeps_its_recorded_stream`], is
    /// the one to drop.)
    #[test]
    fn same_stream_as_rand_0_10_std_rng() {
        for seed in [0, 1, 7, 42, 0x5851_F42D_4C95_7F2D, u64::MAX] {
            let mut ours = seeded(seed);
            let mut std = rand::rngs::StdRng::seed_from_u64(seed);
            for k in 0..1000 {
                assert_eq!(ours.next_u64(), std.next_u64(), "seed {seed}, word {k}");
            }
            let (mut a, mut b) = ([0u8; 97], [0u8; 97]);
            ours.fill_bytes(&mut a);
            std.fill_bytes(&mut b);
            assert_eq!(a, b, "seed {seed}: bytes");
            assert_eq!(
                ours.next_u32(),
                std.next_u32(),
                "seed {seed}: u32 after bytes"
            );
        }
    }
}
