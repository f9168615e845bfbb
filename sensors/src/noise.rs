//! Reproducible Gaussian noise: a stream of standard normal numbers from the project's one
//! generator ([`protocol::rng`]: xoshiro256** seeded by splitmix64, Box-Muller), one number at
//! a time.

use protocol::rng::Xoshiro256;

/// A seeded stream of standard normal numbers.
#[derive(Debug, Clone, PartialEq)]
pub struct GaussianNoise {
    rng: Xoshiro256,
    /// The second number of the last Box-Muller pair, not yet returned.
    spare: Option<f64>,
}

impl GaussianNoise {
    /// A stream for `seed`; `stream` separates independent streams drawn from one seed.
    pub fn new(seed: u64, stream: u64) -> GaussianNoise {
        GaussianNoise {
            rng: Xoshiro256::stream(seed, stream),
            spare: None,
        }
    }

    /// A standard normal number: the first of a Box-Muller pair, then the second.
    pub fn next_normal(&mut self) -> f64 {
        if let Some(z) = self.spare.take() {
            return z;
        }
        let (c, s) = self.rng.normal_pair();
        self.spare = Some(s);
        c
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The first numbers of three streams the sensors use, as the generator written here
    /// before it moved to `protocol::rng` gave them: moving it changed no bit.
    #[test]
    fn first_numbers_are_the_ones_of_before() {
        for (seed, stream, want) in [
            (
                7,
                0,
                [
                    0xbfc366bc58650270u64,
                    0x3fea8e84567bf47a,
                    0x3fe2c9850f54fcae,
                    0xbfb1ef4948321682,
                    0x3fb82f4ed1aa899e,
                ],
            ),
            (
                7,
                0xAFFE_0001,
                [
                    0xbfc3cedcb32fed2d,
                    0xc000c128e4ebb85d,
                    0xbfce36fcace8b69e,
                    0x3fdc2ff6055ca67e,
                    0x3fd888456d093798,
                ],
            ),
            (
                12345,
                0x5E45_111A,
                [
                    0xbfeee86906b56055,
                    0xbfdbe603fc390455,
                    0x3ff5670726421c49,
                    0xbfdd55157ad3b6ff,
                    0x3fe65bd8a8969158,
                ],
            ),
        ] {
            let mut g = GaussianNoise::new(seed, stream);
            for w in want {
                assert_eq!(
                    g.next_normal().to_bits(),
                    w,
                    "seed {seed} stream {stream:#x}"
                );
            }
        }
    }

    #[test]
    fn same_seed_same_bits_and_streams_differ() {
        let mut a = GaussianNoise::new(7, 0);
        let mut b = GaussianNoise::new(7, 0);
        let mut c = GaussianNoise::new(7, 1);
        let mut differ = 0;
        for _ in 0..100 {
            let (x, y, z) = (a.next_normal(), b.next_normal(), c.next_normal());
            assert_eq!(x.to_bits(), y.to_bits());
            differ += (x != z) as u32;
        }
        assert!(differ > 95);
    }

    #[test]
    fn moments_are_standard_normal() {
        let mut g = GaussianNoise::new(12345, 0);
        let n = 200_000;
        let (mut s1, mut s2, mut s4) = (0.0, 0.0, 0.0);
        for _ in 0..n {
            let x = g.next_normal();
            s1 += x;
            s2 += x * x;
            s4 += x * x * x * x;
        }
        let (m, v, k) = (s1 / n as f64, s2 / n as f64, s4 / n as f64);
        // Standard errors: mean 1/sqrt(n) = 0.0022, variance sqrt(2/n) = 0.0032.
        assert!(m.abs() < 0.01, "mean {m}");
        assert!((v - 1.0).abs() < 0.015, "variance {v}");
        assert!((k - 3.0).abs() < 0.1, "fourth moment {k}");
    }
}
