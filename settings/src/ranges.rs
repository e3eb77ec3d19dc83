//! Range checks shared by every config section.
//!
//! Every numeric setting has a documented range (on its field) that keeps a run physically
//! sensible and bounded in time and memory; out-of-range values are rejected when the config is
//! loaded, never clamped, so a typo cannot silently change an experiment. Floats are checked with
//! comparisons that NaN fails, so NaN and infinities are rejected by every range.

use std::fmt;
use std::ops::RangeInclusive;

/// A setting outside its range; `field` is its dotted path, e.g. `episode.max_steps`.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{field} {reason}")]
pub struct SettingError {
    pub field: String,
    pub reason: String,
}

impl SettingError {
    pub fn new(field: impl Into<String>, reason: impl Into<String>) -> Self {
        Self {
            field: field.into(),
            reason: reason.into(),
        }
    }
}

/// An interval of floats, each end open or closed, with an optional unit for messages.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Interval {
    lo: f64,
    hi: f64,
    lo_open: bool,
    hi_open: bool,
    unit: &'static str,
    /// How the interval reads in messages when its ends are fractions (e.g. `[1/2000, 1/60]`).
    shown: Option<&'static str>,
}

impl Interval {
    /// `[lo, hi]`.
    pub const fn closed(lo: f64, hi: f64) -> Self {
        Self {
            lo,
            hi,
            lo_open: false,
            hi_open: false,
            unit: "",
            shown: None,
        }
    }

    /// `(lo, hi]`: for quantities that must be positive.
    pub const fn above(lo: f64, hi: f64) -> Self {
        Self {
            lo_open: true,
            ..Self::closed(lo, hi)
        }
    }

    /// `(lo, hi)`.
    pub const fn open(lo: f64, hi: f64) -> Self {
        Self {
            lo_open: true,
            hi_open: true,
            ..Self::closed(lo, hi)
        }
    }

    pub const fn unit(self, unit: &'static str) -> Self {
        Self { unit, ..self }
    }

    pub const fn shown(self, text: &'static str) -> Self {
        Self {
            shown: Some(text),
            ..self
        }
    }

    pub fn contains(&self, v: f64) -> bool {
        let lo = if self.lo_open {
            v > self.lo
        } else {
            v >= self.lo
        };
        let hi = if self.hi_open {
            v < self.hi
        } else {
            v <= self.hi
        };
        lo && hi
    }
}

impl fmt::Display for Interval {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.shown {
            Some(text) => f.write_str(text)?,
            None => {
                let (l, r) = (
                    if self.lo_open { '(' } else { '[' },
                    if self.hi_open { ')' } else { ']' },
                );
                write!(f, "{l}{}, {}{r}", self.lo, self.hi)?;
            }
        }
        if !self.unit.is_empty() {
            write!(f, " {}", self.unit)?;
        }
        Ok(())
    }
}

/// Checks a float (f32 or f64) against its range.
pub fn check<V>(field: &str, value: V, range: Interval) -> Result<(), SettingError>
where
    V: Into<f64> + fmt::Display + fmt::LowerExp + Copy,
{
    let x: f64 = value.into();
    if range.contains(x) {
        return Ok(());
    }
    // Plain notation would print 1e300 with three hundred digits.
    let shown = if x.is_finite() && x != 0.0 && !(1e-4..1e6).contains(&x.abs()) {
        format!("{value:e}")
    } else {
        value.to_string()
    };
    Err(SettingError::new(
        field,
        format!("= {shown} is outside its range {range}"),
    ))
}

/// Checks an integer against its inclusive range.
pub fn check_int<V: PartialOrd + fmt::Display + Copy>(
    field: &str,
    value: V,
    range: RangeInclusive<V>,
) -> Result<(), SettingError> {
    if range.contains(&value) {
        Ok(())
    } else {
        Err(SettingError::new(
            field,
            format!(
                "= {value} is outside its range {}..={}",
                range.start(),
                range.end()
            ),
        ))
    }
}

/// Checks a list: at most `max_len` entries, each in `range` (errors name the entry, `field[i]`).
pub fn check_list(
    field: &str,
    values: &[f64],
    max_len: usize,
    range: Interval,
) -> Result<(), SettingError> {
    if values.len() > max_len {
        return Err(SettingError::new(
            field,
            format!(
                "has {} entries; at most {max_len} are allowed",
                values.len()
            ),
        ));
    }
    values
        .iter()
        .enumerate()
        .try_for_each(|(i, &v)| check(&format!("{field}[{i}]"), v, range))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn intervals_reject_their_open_ends_and_every_non_finite_value() {
        let r = Interval::above(0.0, 1.0);
        assert!(!r.contains(0.0) && r.contains(1e-9) && r.contains(1.0) && !r.contains(1.0 + 1e-9));
        for v in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            assert!(!Interval::closed(f64::MIN, f64::MAX).contains(v), "{v}");
        }
        assert!(!Interval::open(0.0, 170.0).contains(170.0));
        let e = check("a.b", 2.5f32, r.unit("m")).unwrap_err();
        assert_eq!(e.to_string(), "a.b = 2.5 is outside its range (0, 1] m");
        let e = check(
            "dt",
            1e-7,
            Interval::closed(0.0005, 1.0 / 60.0)
                .shown("[1/2000, 1/60]")
                .unit("s"),
        )
        .unwrap_err();
        assert_eq!(
            e.to_string(),
            "dt = 1e-7 is outside its range [1/2000, 1/60] s"
        );
        assert_eq!(
            check_int("n", 0u32, 1..=10).unwrap_err().to_string(),
            "n = 0 is outside its range 1..=10"
        );
        assert!(
            check_list("l", &[1.0; 9], 8, r)
                .unwrap_err()
                .to_string()
                .contains("at most 8")
        );
        assert_eq!(
            check_list("l", &[0.5, 2.0], 8, r).unwrap_err().field,
            "l[1]"
        );
    }
}
