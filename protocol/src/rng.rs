//! The one random-number generator of flyloop: xoshiro256** 1.0 (Blackman and Vigna 2018,
//! "Scrambled linear pseudorandom number generators") with its state expanded from a 64-bit
//! seed by splitmix64 (Steele, Lea and Flood 2014), and normal numbers by the Box-Muller
//! transform (Box and Muller 1958).
//!
//! Written here so that the bits depend on nothing but the seed: no dependency whose
//! algorithm may change between versions. Everything seeded draws from it: the sensors' noise,
//! the gusts, the basis fit, the random circuits of the benchmark. Its first outputs are fixed
//! by the tests below; a change would silently change every seeded result.

/// One splitmix64 step: advances `state` and returns the next output.
pub fn splitmix64(state: &mut u64) -> u64 {
    *state = state.wrapping_add(0x9e37_79b9_7f4a_7c15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// xoshiro256** 1.0.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Xoshiro256 {
    s: [u64; 4],
}

impl Xoshiro256 {
    /// The generator whose state is the first four splitmix64 outputs from `seed`.
    pub fn seed(seed: u64) -> Self {
        let mut sm = seed;
        Self {
            s: [
                splitmix64(&mut sm),
                splitmix64(&mut sm),
                splitmix64(&mut sm),
                splitmix64(&mut sm),
            ],
        }
    }

    /// The generator for stream `stream` of `seed`: independent streams drawn from one seed
    /// (the seed is mixed with the stream number before the splitmix64 expansion).
    pub fn stream(seed: u64, stream: u64) -> Self {
        Self::seed(seed ^ stream.wrapping_mul(0xd1b5_4a32_d192_ed03))
    }

    pub fn next_u64(&mut self) -> u64 {
        let result = self.s[1].wrapping_mul(5).rotate_left(7).wrapping_mul(9);
        let t = self.s[1] << 17;
        self.s[2] ^= self.s[0];
        self.s[3] ^= self.s[1];
        self.s[1] ^= self.s[2];
        self.s[0] ^= self.s[3];
        self.s[2] ^= t;
        self.s[3] = self.s[3].rotate_left(45);
        result
    }

    /// Uniform in `[0, 1)` with 53 random bits.
    pub fn next_f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Uniform in `(0, 1]` with 53 random bits: never zero, so its logarithm is finite.
    pub fn next_f64_nonzero(&mut self) -> f64 {
        ((self.next_u64() >> 11) + 1) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Uniform in `[-1, 1)`.
    pub fn symmetric(&mut self) -> f64 {
        2.0 * self.next_f64() - 1.0
    }

    /// Uniform in `0..n` (`n > 0`), from [`Xoshiro256::next_f64`].
    pub fn below(&mut self, n: usize) -> usize {
        (self.next_f64() * n as f64) as usize
    }

    /// Two independent standard normal numbers by Box-Muller from two
    /// [`Xoshiro256::next_f64_nonzero`] draws `u1`, `u2`: `r cos(2 pi u2)` and `r sin(2 pi u2)`
    /// with `r = sqrt(-2 ln u1)`.
    pub fn normal_pair(&mut self) -> (f64, f64) {
        let u1 = self.next_f64_nonzero();
        let u2 = self.next_f64_nonzero();
        let r = (-2.0 * u1.ln()).sqrt();
        let (s, c) = (std::f64::consts::TAU * u2).sin_cos();
        (r * c, r * s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The reference implementations' first outputs: splitmix64 from 0, and xoshiro256** from
    /// the state `[1, 2, 3, 4]`.
    #[test]
    fn first_outputs_are_the_reference_ones() {
        let mut sm = 0u64;
        let want = [
            0xe220_a839_7b1d_cdaf,
            0x6e78_9e6a_a1b9_65f4,
            0x06c4_5d18_8009_454f,
        ];
        for w in want {
            assert_eq!(splitmix64(&mut sm), w);
        }
        let mut x = Xoshiro256 { s: [1, 2, 3, 4] };
        let want: [u64; 10] = [
            11520,
            0,
            1509978240,
            1215971899390074240,
            1216172134540287360,
            607988272756665600,
            16172922978634559625,
            8476171486693032832,
            10595114339597558777,
            2904607092377533576,
        ];
        for w in want {
            assert_eq!(x.next_u64(), w);
        }
    }

    /// The seeded generator's first outputs are fixed forever: every seeded result (gusts,
    /// sensor noise, shipped bases) depends on them.
    #[test]
    fn seeded_first_outputs_are_fixed() {
        let mut a = Xoshiro256::seed(0);
        for w in [
            0x99ec_5f36_cb75_f2b4,
            0xbf6e_1f78_4956_452a,
            0x1a5f_849d_4933_e6e0,
            0x6aa5_94f1_262d_2d2c,
        ] {
            assert_eq!(a.next_u64(), w);
        }
        let mut b = Xoshiro256::seed(7);
        for w in [
            0xb358_faf7_4ef9_765a,
            0x475c_3d96_4f48_2cd2,
            0xd6f1_d349_952c_7996,
            0xfb29_3873_1e80_7240,
        ] {
            assert_eq!(b.next_u64(), w);
        }
        // Stream 0 is the seed itself; other streams differ.
        assert_eq!(Xoshiro256::stream(7, 0), Xoshiro256::seed(7));
        assert_ne!(Xoshiro256::stream(7, 1), Xoshiro256::seed(7));
        assert_eq!(
            Xoshiro256::stream(7, 1),
            Xoshiro256::seed(7 ^ 0xd1b5_4a32_d192_ed03)
        );
    }

    #[test]
    fn floats_stay_in_their_ranges_and_use_the_top_53_bits() {
        let mut r = Xoshiro256::seed(1);
        for _ in 0..10_000 {
            let u = r.next_f64();
            assert!((0.0..1.0).contains(&u));
            let v = r.next_f64_nonzero();
            assert!(v > 0.0 && v <= 1.0);
            let s = r.symmetric();
            assert!((-1.0..1.0).contains(&s));
            assert!(r.below(7) < 7);
        }
        let (mut a, mut b) = (Xoshiro256::seed(3), Xoshiro256::seed(3));
        let bits = a.next_u64() >> 11;
        assert_eq!(b.next_f64(), bits as f64 / (1u64 << 53) as f64);
        let bits = a.next_u64() >> 11;
        assert_eq!(
            b.next_f64_nonzero(),
            (bits + 1) as f64 / (1u64 << 53) as f64
        );
    }

    #[test]
    fn below_covers_every_value_about_equally() {
        let mut r = Xoshiro256::seed(11);
        let mut counts = [0u32; 5];
        for _ in 0..50_000 {
            counts[r.below(5)] += 1;
        }
        // 10,000 expected each; the standard deviation is about 90.
        for c in counts {
            assert!((9_500..10_500).contains(&c), "{counts:?}");
        }
    }

    #[test]
    fn normal_pairs_have_standard_moments_and_are_uncorrelated() {
        let mut g = Xoshiro256::seed(12345);
        let n = 100_000;
        let (mut s1, mut s2, mut s4, mut sxy) = (0.0, 0.0, 0.0, 0.0);
        for _ in 0..n {
            let (x, y) = g.normal_pair();
            for z in [x, y] {
                s1 += z;
                s2 += z * z;
                s4 += z * z * z * z;
            }
            sxy += x * y;
        }
        let m = 2.0 * n as f64;
        let (mean, var, k) = (s1 / m, s2 / m, s4 / m);
        // Standard errors: mean 0.0022, variance 0.0032, product 0.0032.
        assert!(mean.abs() < 0.01, "mean {mean}");
        assert!((var - 1.0).abs() < 0.015, "variance {var}");
        assert!((k - 3.0).abs() < 0.1, "fourth moment {k}");
        assert!(
            (sxy / n as f64).abs() < 0.015,
            "correlation {}",
            sxy / n as f64
        );
    }
}
