//! Reading 2-D grids for contouring: PGM images (`P2` text and `P5` binary, 8- and 16-bit)
//! and CSV files of numbers (one row of the grid per line).
//!
//! This module owns these two small formats only; the contouring is `squares`.

use std::path::Path;

use super::squares::Grid2;
use crate::error::{Error, Result};

/// Reads a grid by extension: `.pgm` as an image (grey levels as values), anything else as
/// CSV.
///
/// # Errors
/// As [`read_pgm`] or [`read_csv`].
pub fn read_grid2(path: &Path) -> Result<Grid2> {
    let is_pgm = path
        .extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| e.eq_ignore_ascii_case("pgm"));
    if is_pgm {
        read_pgm(path)
    } else {
        read_csv(path)
    }
}

/// Reads a PGM image: `P2` (text) or `P5` (binary; 16-bit samples big-endian when the
/// maximum is above 255). Row 0 is the top row of the image.
///
/// # Errors
/// `Error::Io` when the file cannot be read; `Error::Format` for a bad magic, header or
/// maximum, or too few samples; `Error::Element` for a text sample that is not a number or
/// exceeds the maximum.
pub fn read_pgm(path: &Path) -> Result<Grid2> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    parse_pgm(path, &bytes)
}

fn parse_pgm(path: &Path, bytes: &[u8]) -> Result<Grid2> {
    let binary = match bytes.get(..2) {
        Some(b"P2") => false,
        Some(b"P5") => true,
        _ => return Err(Error::format(path, "not a PGM file (expected P2 or P5)")),
    };
    let mut at = 2;
    let mut header = [0usize; 3];
    for (k, field) in header.iter_mut().enumerate() {
        let token = next_token(bytes, &mut at)
            .ok_or_else(|| Error::format(path, "PGM header ends early"))?;
        *field = token
            .parse::<usize>()
            .ok()
            .filter(|&v| v > 0)
            .ok_or_else(|| {
                let what = ["width", "height", "maximum"][k];
                Error::format(path, format!("bad PGM {what} {token:?}"))
            })?;
    }
    let [width, height, max] = header;
    if max > 65535 {
        return Err(Error::format(
            path,
            format!("PGM maximum {max} is above 65535"),
        ));
    }
    let count = width
        .checked_mul(height)
        .ok_or_else(|| Error::format(path, "PGM too large"))?;
    let values = if binary {
        at += 1; // the single whitespace after the maximum
        let size = if max > 255 { 2 } else { 1 };
        let data = bytes.get(at..).unwrap_or(&[]);
        let needed = count
            .checked_mul(size)
            .ok_or_else(|| Error::format(path, "PGM too large"))?;
        if data.len() < needed {
            return Err(Error::format(
                path,
                format!("PGM data is truncated: {count} samples need {needed} bytes"),
            ));
        }
        data.chunks_exact(size)
            .take(count)
            .map(|c| {
                f64::from(if size == 2 {
                    u16::from_be_bytes([c[0], c[1]])
                } else {
                    u16::from(c[0])
                })
            })
            .collect()
    } else {
        // A text sample takes at least two bytes: reserve no more than the file can hold.
        let mut values = Vec::with_capacity(count.min(bytes.len() / 2 + 1));
        for index in 0..count {
            let token = next_token(bytes, &mut at).ok_or_else(|| {
                Error::format(path, format!("PGM has {index} samples, expected {count}"))
            })?;
            let v = token
                .parse::<usize>()
                .ok()
                .filter(|&v| v <= max)
                .ok_or_else(|| {
                    Error::element(
                        path,
                        "sample",
                        index as u64,
                        format!("{token:?} is not in 0..={max}"),
                    )
                })?;
            values.push(v as f64);
        }
        values
    };
    Grid2::new(width, height, values).map_err(|e| Error::format(path, e.to_string()))
}

/// The next whitespace-separated token from `at`, skipping `#` comments to the end of line.
fn next_token<'a>(bytes: &'a [u8], at: &mut usize) -> Option<&'a str> {
    loop {
        while *at < bytes.len() && bytes[*at].is_ascii_whitespace() {
            *at += 1;
        }
        if *at < bytes.len() && bytes[*at] == b'#' {
            while *at < bytes.len() && bytes[*at] != b'\n' {
                *at += 1;
            }
            continue;
        }
        break;
    }
    let start = *at;
    while *at < bytes.len() && !bytes[*at].is_ascii_whitespace() {
        *at += 1;
    }
    (start < *at)
        .then(|| std::str::from_utf8(&bytes[start..*at]).ok())
        .flatten()
}

/// Reads a CSV grid: numbers separated by commas (or semicolons, tabs or spaces), one grid
/// row per non-empty line, every row of the same length. Lines starting with `#` are skipped.
///
/// # Errors
/// `Error::Io` when the file cannot be read; `Error::Syntax` (with the line) for a field that
/// is not a number or a row of the wrong length; `Error::Format` for an empty file.
pub fn read_csv(path: &Path) -> Result<Grid2> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    parse_csv(path, &text)
}

fn parse_csv(path: &Path, text: &str) -> Result<Grid2> {
    let mut values = Vec::new();
    let mut width = None;
    let mut height = 0;
    for (n, line) in text.lines().enumerate() {
        let line_no = n as u64 + 1;
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let row: Vec<f64> = line
            .split(|c: char| c == ',' || c == ';' || c.is_whitespace())
            .filter(|f| !f.is_empty())
            .map(|f| {
                f.parse::<f64>()
                    .map_err(|_| Error::syntax(path, line_no, format!("{f:?} is not a number")))
            })
            .collect::<Result<_>>()?;
        if row.is_empty() {
            return Err(Error::syntax(path, line_no, "a row without numbers"));
        }
        match width {
            None => width = Some(row.len()),
            Some(w) if w != row.len() => {
                return Err(Error::syntax(
                    path,
                    line_no,
                    format!("row has {} values, the first row has {w}", row.len()),
                ))
            }
            Some(_) => {}
        }
        values.extend(row);
        height += 1;
    }
    let width = width.ok_or_else(|| Error::format(path, "no numbers in the file"))?;
    Grid2::new(width, height, values).map_err(|e| Error::format(path, e.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pgm_text_and_binary_agree() {
        let p = Path::new("t.pgm");
        let text = parse_pgm(p, b"P2\n# comment\n3 2\n65535\n0 1 2\n300 65535 7\n").expect("P2");
        let mut binary = b"P5 3 2 65535\n".to_vec();
        for v in [0u16, 1, 2, 300, 65535, 7] {
            binary.extend(v.to_be_bytes());
        }
        assert_eq!(parse_pgm(p, &binary).expect("P5"), text);
        assert_eq!(text.at(1, 1), 65535.0);
        let eight = parse_pgm(p, b"P5\n2 1\n255\n\x05\xff").expect("8-bit");
        assert_eq!(eight.values(), &[5.0, 255.0]);
    }

    #[test]
    fn bad_pgm_and_csv_are_reported() {
        let p = Path::new("t.pgm");
        assert!(parse_pgm(p, b"P5 3 2 255\n\x01\x02").is_err());
        assert!(matches!(
            parse_pgm(p, b"P2 2 1 9 3 10"),
            Err(Error::Element { index: 1, .. })
        ));
        let c = Path::new("t.csv");
        assert!(matches!(
            parse_csv(c, "1,2\n3,x\n"),
            Err(Error::Syntax { line: 2, .. })
        ));
        assert!(matches!(
            parse_csv(c, "1,2\n\n3\n"),
            Err(Error::Syntax { line: 3, .. })
        ));
        let g = parse_csv(c, "# header\n1, 2, 3\n4;5;6\n").expect("valid");
        assert_eq!((g.width(), g.height(), g.at(2, 1)), (3, 2, 6.0));
    }
}
