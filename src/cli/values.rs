//! Parsers and bounds for option values: numbers that must be finite, positive or a
//! fraction, memory sizes (negative ones included, so `--memory -5G` gets a message rather
//! than "unexpected argument"), and the largest counts this machine can take (threads: eight
//! per core available to the process, grid resolutions, subdivision levels). Each message says what was expected.
//!
//! Small integer options with fixed bounds (`u8`, `u32`) use clap's ranged parsers, which
//! already say "-3 is not in 1..=1000"; 64-bit counts use [`whole`], which says the same
//! for negative values (clap's own 64-bit parser only says "invalid digit found in string").

/// Worker threads per available core at most: enough to cover threads waiting on the disk,
/// beyond which more threads only add memory and switching (results never depend on them).
pub const THREADS_PER_CORE: usize = 8;

/// The cores this process may run on (`available_parallelism`: its CPU affinity and its
/// cgroup's CPU quota, e.g. a Slurm allocation), at least 1.
pub fn available_cores() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

/// Worker threads at most on `cores` available cores: [`THREADS_PER_CORE`] per core.
pub fn max_threads(cores: usize) -> usize {
    THREADS_PER_CORE * cores.max(1)
}

/// Parses `--threads N`: 1 to `max_threads` of the cores available to this process.
pub fn threads(text: &str) -> Result<usize, String> {
    threads_within(text, available_cores())
}

/// Parses a thread count for a process with `cores` available cores.
fn threads_within(text: &str, cores: usize) -> Result<usize, String> {
    let max = max_threads(cores);
    match text.trim().parse::<i64>() {
        Ok(n) if (1..=max as i64).contains(&n) => Ok(n as usize),
        Ok(n) if n < 1 => Err(format!("{n} threads: expected at least 1")),
        Ok(n) => Err(format!(
            "{n} threads: at most {max} here ({THREADS_PER_CORE} per core, {cores} cores \
             available to this process); more only add overhead, and the results do not \
             depend on the count"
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

/// A whole number from `min` to `max` (`u64::MAX`: no upper bound) for a 64-bit count:
/// a negative or fractional value is refused saying what was expected.
pub fn whole(
    min: u64,
    max: u64,
) -> impl Fn(&str) -> Result<u64, String> + Clone + Send + Sync + 'static {
    move |text: &str| {
        let range = if max == u64::MAX {
            format!("{min}..")
        } else {
            format!("{min}..={max}")
        };
        match text.trim().parse::<i128>() {
            Ok(n) if (i128::from(min)..=i128::from(max)).contains(&n) => Ok(n as u64),
            Ok(n) => Err(format!("{n} is not in {range}")),
            Err(_) => Err(format!("expected a whole number in {range}, got {text:?}")),
        }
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
        assert!(threads("-2").unwrap_err().contains("expected at least 1"));
        assert!(threads("many").unwrap_err().contains("whole number"));
        let count = whole(1, u64::MAX);
        assert_eq!(count("7"), Ok(7));
        assert_eq!(count("-5").unwrap_err(), "-5 is not in 1..");
        assert!(count("2.5").unwrap_err().contains("whole number in 1.."));
        assert_eq!(whole(3, 1024)("2").unwrap_err(), "2 is not in 3..=1024");
        assert_eq!(whole(0, u64::MAX)(&u64::MAX.to_string()), Ok(u64::MAX));
    }

    /// The bound follows the cores this process may use: eight per core, whatever else.
    #[test]
    fn the_thread_bound_is_eight_per_available_core() {
        assert_eq!(threads_within("16", 2), Ok(16));
        let refused = threads_within("17", 2).unwrap_err();
        assert!(
            refused.contains("at most 16 here") && refused.contains("2 cores available"),
            "{refused}"
        );
        assert_eq!(threads_within("256", 32), Ok(256));
        assert!(threads_within("257", 32).is_err());
        assert!(threads_within("100000", 1)
            .unwrap_err()
            .contains("at most 8 here"));
        let cores = available_cores();
        assert_eq!(threads(&max_threads(cores).to_string()), Ok(8 * cores));
        assert!(threads(&(max_threads(cores) + 1).to_string()).is_err());
    }
}
