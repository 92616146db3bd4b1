//! Parsers and bounds for option values: numbers that must be finite, positive or a
//! fraction, memory sizes (negative ones included, so `--memory -5G` gets a message rather
//! than "unexpected argument"), and the largest counts this machine can take (threads,
//! grid resolutions, subdivision levels). Each message says what was expected.
//!
//! Integer options with fixed bounds use clap's ranged parsers in the verbs' definitions;
//! this file holds the rest.

/// Worker threads at most: eight per core, and at least 64.
pub fn max_threads() -> usize {
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    (8 * cores).max(64)
}

/// Parses `--threads N`: 1 to `max_threads()`.
pub fn threads(text: &str) -> Result<usize, String> {
    let max = max_threads();
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    match text.trim().parse::<i64>() {
        Ok(n) if (1..=max as i64).contains(&n) => Ok(n as usize),
        Ok(n) => Err(format!(
            "{n} threads: expected 1 to {max} (this machine has {cores} cores)"
        )),
        Err(_) => Err(format!("expected a whole number of threads, got {text:?}")),
    }
}

fn number(text: &str) -> Result<f64, String> {
    text.trim()
        .parse::<f64>()
        .map_err(|_| format!("expected a number, got {text:?}"))
}

/// A finite number (NaN and infinities refused).
pub fn finite(text: &str) -> Result<f64, String> {
    let v = number(text)?;
    if v.is_finite() {
        Ok(v)
    } else {
        Err(format!("expected a finite number, got {text:?}"))
    }
}

/// A finite number above 0.
pub fn positive(text: &str) -> Result<f64, String> {
    let v = finite(text)?;
    if v > 0.0 {
        Ok(v)
    } else {
        Err(format!("expected a number above 0, got {v}"))
    }
}

/// A finite number of at least 0.
pub fn non_negative(text: &str) -> Result<f64, String> {
    let v = finite(text)?;
    if v >= 0.0 {
        Ok(v)
    } else {
        Err(format!("expected a number of at least 0, got {v}"))
    }
}

/// A fraction: a number from 0 to 1.
pub fn fraction(text: &str) -> Result<f64, String> {
    let v = finite(text)?;
    if (0.0..=1.0).contains(&v) {
        Ok(v)
    } else {
        Err(format!("expected a fraction from 0 to 1, got {v}"))
    }
}

/// A memory size (`512M`, `4G`); negative or zero sizes are refused with the parser's
/// message. Options using it take values starting with `-`.
pub fn memory(text: &str) -> Result<u64, String> {
    octosurf::memory::parse_size(text).map_err(|e| match e {
        octosurf::Error::InvalidArgument(message) => message,
        other => other.to_string(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn values_out_of_their_range_are_refused_with_what_was_expected() {
        assert_eq!(fraction("0.25"), Ok(0.25));
        assert!(fraction("2").unwrap_err().contains("from 0 to 1"));
        assert!(finite("nan").unwrap_err().contains("finite"));
        assert!(positive("0").unwrap_err().contains("above 0"));
        assert!(non_negative("-1").unwrap_err().contains("at least 0"));
        assert!(memory("-5G").unwrap_err().contains("-5G"));
        assert_eq!(memory("2K"), Ok(2048));
        assert_eq!(threads("1"), Ok(1));
        assert!(threads("100000").unwrap_err().contains("expected 1 to"));
        assert!(threads("-2").unwrap_err().contains("expected 1 to"));
    }
}
