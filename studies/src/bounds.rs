//! The allowed range of every number an `analyze` or `bench` command takes, checked where the
//! command line is read.
//!
//! One helper for all of them: [`Bounds`] says what a number may be (whole or not, its least and
//! largest value, the least one excluded or not) and its [`Bounds::parser`] turns an option's
//! text into the value or into a refusal that says what was given and what is allowed. The
//! command-line reader (clap) adds the option's name, so a refusal reads
//! `invalid value 'nan' for '--fd-eps <FD_EPS>': not a finite number; allowed: more than 0, at
//! most 0.1`. Nothing is computed before every option has passed: an option a search loops on
//! (a scan step of 0) or one the Newton shooting divides by (a difference step of 0) is refused
//! before it can hang or fail inside.

/// What a number may be.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bounds {
    pub min: f64,
    pub max: f64,
    /// `min` itself is not allowed.
    pub min_excluded: bool,
    /// Only whole numbers.
    pub whole: bool,
}

/// A finite number from `min` to `max`.
pub const fn number(min: f64, max: f64) -> Bounds {
    Bounds {
        min,
        max,
        min_excluded: false,
        whole: false,
    }
}

/// A finite number more than `min`, at most `max`.
pub const fn above(min: f64, max: f64) -> Bounds {
    Bounds {
        min,
        max,
        min_excluded: true,
        whole: false,
    }
}

/// A whole number from `min` to `max`.
pub const fn whole(min: u64, max: u64) -> Bounds {
    Bounds {
        min: min as f64,
        max: max as f64,
        min_excluded: false,
        whole: true,
    }
}

fn shown(x: f64) -> String {
    if x != 0.0 && (x.abs() >= 1e6 || x.abs() < 1e-3) {
        format!("{x:e}")
    } else {
        format!("{x}")
    }
}

impl Bounds {
    /// What is allowed, in words.
    pub fn allowed(&self) -> String {
        let kind = if self.whole { "whole numbers " } else { "" };
        if self.min_excluded {
            format!(
                "{kind}more than {}, at most {}",
                shown(self.min),
                shown(self.max)
            )
        } else {
            format!("{kind}{} to {}", shown(self.min), shown(self.max))
        }
    }

    fn contains(&self, x: f64) -> bool {
        x.is_finite()
            && (if self.min_excluded {
                x > self.min
            } else {
                x >= self.min
            })
            && x <= self.max
    }

    /// The number `text` gives, or what is wrong with it and what is allowed.
    pub fn check(&self, text: &str) -> Result<f64, String> {
        let t = text.trim();
        if self.whole {
            return match t.parse::<u64>() {
                Ok(n) if self.contains(n as f64) => Ok(n as f64),
                Ok(_) => Err(format!("out of range; allowed: {}", self.allowed())),
                Err(_) => Err(format!("not a whole number; allowed: {}", self.allowed())),
            };
        }
        match t.parse::<f64>() {
            Ok(x) if !x.is_finite() => {
                Err(format!("not a finite number; allowed: {}", self.allowed()))
            }
            Ok(x) if self.contains(x) => Ok(x),
            Ok(_) => Err(format!("out of range; allowed: {}", self.allowed())),
            Err(_) => Err(format!("not a number; allowed: {}", self.allowed())),
        }
    }

    /// A command-line value parser for a number of type `T` within these bounds (`f64` for
    /// numbers, an unsigned integer type for [`whole`] ones).
    pub fn parser<T: FromChecked>(
        self,
    ) -> impl Fn(&str) -> Result<T, String> + Clone + Send + Sync {
        move |text: &str| self.check(text).map(T::from_checked)
    }
}

/// The types [`Bounds::parser`] gives: a checked number converts without loss (whole bounds
/// for the integer types, whose largest value each bound fits).
pub trait FromChecked {
    fn from_checked(x: f64) -> Self;
}

impl FromChecked for f64 {
    fn from_checked(x: f64) -> Self {
        x
    }
}

macro_rules! from_checked_whole {
    ($($t:ty),*) => {$(
        impl FromChecked for $t {
            fn from_checked(x: f64) -> Self {
                x as $t
            }
        }
    )*};
}
from_checked_whole!(u32, u64, usize);

#[cfg(test)]
mod tests {
    use super::*;

    /// Zero, NaN, infinities, text and numbers past either end are refused with what is
    /// allowed; the ends themselves are taken (the least one only when not excluded).
    #[test]
    fn a_number_outside_its_bounds_is_refused_with_the_range() {
        let b = above(0.0, 0.1);
        for bad in ["0", "nan", "inf", "-inf", "-1e-5", "0.2", "abc", ""] {
            let e = b.check(bad).unwrap_err();
            assert!(
                e.ends_with("allowed: more than 0, at most 0.1"),
                "{bad}: {e}"
            );
        }
        assert_eq!(b.check("1e-5"), Ok(1e-5));
        assert_eq!(b.check("0.1"), Ok(0.1));
        assert_eq!(number(-10.0, 10.0).check("-10"), Ok(-10.0));
        let w = whole(1, 100);
        for bad in ["0", "101", "2.5", "-1", "nan", "1e3"] {
            let e = w.check(bad).unwrap_err();
            assert!(e.ends_with("allowed: whole numbers 1 to 100"), "{bad}: {e}");
        }
        let p = w.parser::<u32>();
        assert_eq!(p("100"), Ok(100u32));
        assert!(above(0.0, 0.1)
            .check("nan")
            .unwrap_err()
            .starts_with("not a finite number"));
    }
}
