//! Value parsers for numeric options: every number is checked against its range when the
//! command line is parsed, so a bad value is a clap error naming the option, the value and
//! the range (`invalid value 'NaN' for '--st-mm <ST_MM>': must be a number in [0, 100]`),
//! never a panic deep inside a run. Options whose values may be negative take them as
//! written in `--help` (`--rotation-deg -3,0,0`, `--light-rotation -30`).
//!
//! The ranges of options that become element properties are those of the properties
//! (ferntrain's and rigrender's), checked by a test.

use std::fmt::Display;
use std::str::FromStr;

/// A whole number in `min..=max`.
pub fn count<T>(min: T, max: T) -> impl Fn(&str) -> Result<T, String> + Clone + Send + Sync
where
    T: FromStr + PartialOrd + Display + Copy + Send + Sync + 'static,
{
    move |s: &str| {
        let v: T = s
            .trim()
            .parse()
            .map_err(|_| format!("must be a whole number in {min}..={max}"))?;
        if v < min || v > max {
            return Err(format!("{v} is out of range: must be in {min}..={max}"));
        }
        Ok(v)
    }
}

/// A finite number in `[min, max]`.
pub fn number(min: f32, max: f32) -> impl Fn(&str) -> Result<f32, String> + Clone + Send + Sync {
    move |s: &str| {
        let v: f32 = s
            .trim()
            .parse()
            .map_err(|_| format!("must be a number in [{min}, {max}]"))?;
        if !(v.is_finite() && v >= min && v <= max) {
            return Err(format!(
                "{v} is out of range: must be a number in [{min}, {max}]"
            ));
        }
        Ok(v)
    }
}

/// Three finite numbers `x,y,z`, each in `[min, max]`.
pub fn triple(
    min: f32,
    max: f32,
) -> impl Fn(&str) -> Result<[f32; 3], String> + Clone + Send + Sync {
    move |s: &str| {
        let one = number(min, max);
        let parts: Vec<&str> = s.split(',').collect();
        if parts.len() != 3 {
            return Err(format!(
                "must be three numbers x,y,z (each in [{min}, {max}]), got {} value{}",
                parts.len(),
                if parts.len() == 1 { "" } else { "s" }
            ));
        }
        let mut out = [0f32; 3];
        for (o, p) in out.iter_mut().zip(&parts) {
            *o = one(p).map_err(|e| format!("{p:?}: {e}"))?;
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parsers_check_ranges_and_finiteness() {
        let c = count(1usize, 64);
        assert_eq!(c("7"), Ok(7));
        assert!(c("0").unwrap_err().contains("1..=64"));
        assert!(c("65").is_err() && c("-1").is_err() && c("x").is_err() && c("2.5").is_err());
        let n = number(0.0, 100.0);
        assert_eq!(n("1.5"), Ok(1.5));
        for bad in ["NaN", "nan", "inf", "-inf", "-0.1", "100.5", "1e40", ""] {
            assert!(n(bad).unwrap_err().contains("[0, 100]"), "{bad}");
        }
        let t = triple(-360.0, 360.0);
        assert_eq!(t("-3,0,2.5"), Ok([-3.0, 0.0, 2.5]));
        assert!(t("1,2").unwrap_err().contains("three numbers"));
        assert!(t("1,NaN,2").unwrap_err().contains("NaN"));
        assert!(t("1,2,3,4").is_err());
    }
}
