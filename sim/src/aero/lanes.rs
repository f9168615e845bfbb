//! Two wings side by side: scalars and 3-vectors with one lane per wing, so that the
//! per-wing arithmetic around the element loop runs once for both wings (two-lane vector
//! instructions) instead of twice.
//!
//! Every operation is the one [`glam`] performs on each lane, in glam's order (its `dot` is
//! `(x x' + y y') + z z'`, its `cross` is `(y z' - y' z, z x' - z' x, x y' - x' y)`), so a
//! lane's bits equal those of the same expression written with [`DVec3`].

use glam::DVec3;
use std::ops::{Add, Mul, Neg, Sub};

/// One `f64` per wing.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub(crate) struct P(pub [f64; 2]);

impl P {
    #[inline(always)]
    pub fn splat(a: f64) -> P {
        P([a, a])
    }
}

macro_rules! lanewise {
    ($tr:ident, $f:ident, $op:tt) => {
        impl $tr for P {
            type Output = P;
            #[inline(always)]
            fn $f(self, b: P) -> P {
                P([self.0[0] $op b.0[0], self.0[1] $op b.0[1]])
            }
        }
    };
}
lanewise!(Add, add, +);
lanewise!(Sub, sub, -);
lanewise!(Mul, mul, *);

impl Neg for P {
    type Output = P;
    #[inline(always)]
    fn neg(self) -> P {
        P([-self.0[0], -self.0[1]])
    }
}

/// One 3-vector per wing, component-major.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub(crate) struct P3 {
    pub x: P,
    pub y: P,
    pub z: P,
}

impl P3 {
    /// Wing 0's vector `a` and wing 1's `b`.
    #[inline(always)]
    pub fn pair(a: DVec3, b: DVec3) -> P3 {
        P3 {
            x: P([a.x, b.x]),
            y: P([a.y, b.y]),
            z: P([a.z, b.z]),
        }
    }

    /// The same vector for both wings.
    #[inline(always)]
    pub fn splat(a: DVec3) -> P3 {
        P3::pair(a, a)
    }

    /// Wing `l`'s vector.
    #[inline(always)]
    pub fn lane(self, l: usize) -> DVec3 {
        DVec3::new(self.x.0[l], self.y.0[l], self.z.0[l])
    }

    #[inline(always)]
    pub fn dot(self, b: P3) -> P {
        self.x * b.x + self.y * b.y + self.z * b.z
    }

    #[inline(always)]
    pub fn cross(self, b: P3) -> P3 {
        P3 {
            x: self.y * b.z - b.y * self.z,
            y: self.z * b.x - b.z * self.x,
            z: self.x * b.y - b.x * self.y,
        }
    }

    /// Every component times the lane's scalar `s` (glam's `s * v`).
    #[inline(always)]
    pub fn scale(self, s: P) -> P3 {
        P3 {
            x: s * self.x,
            y: s * self.y,
            z: s * self.z,
        }
    }
}

impl Add for P3 {
    type Output = P3;
    #[inline(always)]
    fn add(self, b: P3) -> P3 {
        P3 {
            x: self.x + b.x,
            y: self.y + b.y,
            z: self.z + b.z,
        }
    }
}

impl Sub for P3 {
    type Output = P3;
    #[inline(always)]
    fn sub(self, b: P3) -> P3 {
        P3 {
            x: self.x - b.x,
            y: self.y - b.y,
            z: self.z - b.z,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn bits(v: DVec3) -> [u64; 3] {
        v.to_array().map(f64::to_bits)
    }

    /// Lane arithmetic gives glam's bits, lane by lane.
    #[test]
    fn lanes_have_glam_bits() {
        let mut seed = 99u64;
        let mut rnd = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((seed >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0) * 1e3
        };
        for _ in 0..1000 {
            let v = [0; 6].map(|_| DVec3::new(rnd(), rnd(), rnd()));
            let s = [rnd(), rnd()];
            let (a, b) = (P3::pair(v[0], v[1]), P3::pair(v[2], v[3]));
            for l in 0..2 {
                let (x, y) = (v[l], v[l + 2]);
                assert_eq!(a.dot(b).0[l].to_bits(), x.dot(y).to_bits());
                assert_eq!(bits(a.cross(b).lane(l)), bits(x.cross(y)));
                assert_eq!(bits((a + b).lane(l)), bits(x + y));
                assert_eq!(bits((a - b).lane(l)), bits(x - y));
                assert_eq!(bits(a.scale(P(s)).lane(l)), bits(s[l] * x));
            }
        }
    }
}
