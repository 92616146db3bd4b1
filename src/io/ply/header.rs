//! The PLY header: its data model (encoding, elements, properties) and its parser.
//!
//! This file owns turning the text between `ply` and `end_header` into a [`Header`], with a
//! clear error naming the line and what was expected. It does not read the body (see
//! `reader.rs`) and does not decide which elements are vertices or faces.
//!
//! Accepted quirks: `comment` and `obj_info` lines anywhere; CRLF line ends (`\r` before `\n`
//! is dropped, so a binary body starts right after `end_header\r\n`); blank header lines;
//! trailing spaces; the type aliases `int8` … `float64`.
//!
//! # References
//! Greg Turk, "The PLY Polygon File Format", 1994 (the format description shipped with the
//! original ply library).

use std::io::BufRead;
use std::path::Path;

use crate::core::ScalarType;
use crate::error::{Error, Result};

/// Longest header line accepted, in bytes (a guard against binary garbage without newlines).
const MAX_HEADER_LINE: usize = 1 << 20;

/// Largest header accepted, in bytes.
const MAX_HEADER_BYTES: u64 = 64 << 20;

/// How the body is encoded.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Encoding {
    /// `ascii`: one element instance per line, values separated by whitespace.
    Ascii,
    /// `binary_little_endian`.
    BinaryLittleEndian,
    /// `binary_big_endian`.
    BinaryBigEndian,
}

impl Encoding {
    /// The name used on the `format` line.
    pub fn name(self) -> &'static str {
        match self {
            Encoding::Ascii => "ascii",
            Encoding::BinaryLittleEndian => "binary_little_endian",
            Encoding::BinaryBigEndian => "binary_big_endian",
        }
    }

    fn from_name(name: &str) -> Option<Encoding> {
        Some(match name {
            "ascii" => Encoding::Ascii,
            "binary_little_endian" => Encoding::BinaryLittleEndian,
            "binary_big_endian" => Encoding::BinaryBigEndian,
            _ => return None,
        })
    }
}

/// What one property holds: a scalar, or a list with a count type and an item type.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PropertyKind {
    /// One value of this type.
    Scalar(ScalarType),
    /// A count of type `count` (an integer type), then that many values of type `item`.
    List {
        /// The count's type.
        count: ScalarType,
        /// The items' type.
        item: ScalarType,
    },
}

/// One `property` line.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Property {
    /// The property's name, e.g. `x` or `vertex_indices`.
    pub name: String,
    /// Scalar or list, with types.
    pub kind: PropertyKind,
}

impl Property {
    /// The declaration as the header spells it, without the keyword: `float x`,
    /// `list uchar int vertex_indices`.
    pub fn declaration(&self) -> String {
        match self.kind {
            PropertyKind::Scalar(t) => format!("{} {}", t.ply_name(), self.name),
            PropertyKind::List { count, item } => {
                format!(
                    "list {} {} {}",
                    count.ply_name(),
                    item.ply_name(),
                    self.name
                )
            }
        }
    }
}

/// One `element` line with its properties.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Element {
    /// The element's name, e.g. `vertex` or `face`.
    pub name: String,
    /// Number of instances in the body.
    pub count: u64,
    /// Properties in file order (the order of values in each instance).
    pub properties: Vec<Property>,
}

impl Element {
    /// Bytes per instance in a binary body when every property is a scalar, else `None`.
    pub fn fixed_size(&self) -> Option<usize> {
        self.properties
            .iter()
            .map(|p| match p.kind {
                PropertyKind::Scalar(t) => Some(t.size()),
                PropertyKind::List { .. } => None,
            })
            .sum()
    }

    /// The position of the property called `name`.
    pub fn property_index(&self, name: &str) -> Option<usize> {
        self.properties.iter().position(|p| p.name == name)
    }
}

/// A parsed header.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Header {
    /// How the body is encoded.
    pub encoding: Encoding,
    /// The version on the `format` line (normally `1.0`).
    pub version: String,
    /// Elements in file order (the order of their bodies).
    pub elements: Vec<Element>,
    /// `comment …` and `obj_info …` lines, keyword included, in file order.
    pub comments: Vec<String>,
    /// Byte offset of the first body byte.
    pub body_offset: u64,
    /// Number of header lines, so that ASCII body line `k` (0-based) is file line
    /// `header_lines + 1 + k`.
    pub header_lines: u64,
}

impl Header {
    /// The first element called `name`, with its position.
    pub fn element(&self, name: &str) -> Option<(usize, &Element)> {
        self.elements
            .iter()
            .enumerate()
            .find(|(_, e)| e.name == name)
    }
}

/// Parses a header from the start of `input`, leaving `input` positioned at the first byte of
/// the body. `path` is used in errors only.
///
/// # Errors
/// `Error::Io` on a read failure; `Error::Syntax` naming the line for a missing `ply` magic, a
/// bad `format` line, an unknown keyword or type, a `property` before any `element`, a
/// malformed count, or a file that ends before `end_header`.
pub fn parse_header(input: &mut impl BufRead, path: &Path) -> Result<Header> {
    let mut parser = HeaderParser::default();
    let mut line = Vec::new();
    let mut offset = 0u64;
    let mut line_number = 0u64;
    loop {
        line.clear();
        let read = read_header_line(input, &mut line, path, line_number + 1)?;
        if read == 0 {
            return Err(Error::syntax(
                path,
                line_number + 1,
                if line_number == 0 {
                    "empty file; expected the `ply` magic line".to_string()
                } else {
                    "file ends before `end_header`".to_string()
                },
            ));
        }
        offset += read as u64;
        line_number += 1;
        if offset > MAX_HEADER_BYTES {
            return Err(Error::syntax(
                path,
                line_number,
                format!("header is longer than {MAX_HEADER_BYTES} bytes without `end_header`"),
            ));
        }
        let text = String::from_utf8_lossy(&line);
        let step = parser
            .line(text.trim_end_matches(['\n', '\r']))
            .map_err(|message| Error::syntax(path, line_number, message))?;
        if step == Step::Done {
            let encoding = parser.encoding.ok_or_else(|| {
                Error::syntax(
                    path,
                    line_number,
                    "`end_header` before any `format` line; expected `format ascii 1.0` or a \
                     binary format",
                )
            })?;
            return Ok(Header {
                encoding,
                version: parser.version,
                elements: parser.elements,
                comments: parser.comments,
                body_offset: offset,
                header_lines: line_number,
            });
        }
    }
}

/// Reads one line (through `\n`) of at most `MAX_HEADER_LINE` bytes; returns bytes read.
fn read_header_line(
    input: &mut impl BufRead,
    line: &mut Vec<u8>,
    path: &Path,
    line_number: u64,
) -> Result<usize> {
    let mut limited = std::io::Read::take(&mut *input, MAX_HEADER_LINE as u64 + 1);
    let read = limited
        .read_until(b'\n', line)
        .map_err(|e| Error::io(path, e))?;
    if read > MAX_HEADER_LINE {
        return Err(Error::syntax(
            path,
            line_number,
            format!("header line longer than {MAX_HEADER_LINE} bytes; is this a PLY file?"),
        ));
    }
    Ok(read)
}

#[derive(Debug, PartialEq, Eq)]
enum Step {
    More,
    Done,
}

/// The header state between lines.
#[derive(Default)]
struct HeaderParser {
    seen_magic: bool,
    encoding: Option<Encoding>,
    version: String,
    elements: Vec<Element>,
    comments: Vec<String>,
}

const TYPE_NAMES: &str = "char, uchar, short, ushort, int, uint, float, double \
                          (or int8, uint8, int16, uint16, int32, uint32, float32, float64)";

impl HeaderParser {
    /// Handles one line (without its line end); an error is the message for that line.
    fn line(&mut self, text: &str) -> Result<Step, String> {
        let trimmed = text.trim();
        if !self.seen_magic {
            return match trimmed {
                "" => Ok(Step::More),
                "ply" => {
                    self.seen_magic = true;
                    Ok(Step::More)
                }
                _ => Err(format!(
                    "expected the `ply` magic line, found {:?}",
                    shorten(trimmed)
                )),
            };
        }
        let mut words = trimmed.split_ascii_whitespace();
        let Some(keyword) = words.next() else {
            return Ok(Step::More);
        };
        match keyword {
            "comment" | "obj_info" => {
                self.comments.push(trimmed.to_string());
                Ok(Step::More)
            }
            "format" => self.format_line(words.collect()),
            "element" => self.element_line(words.collect()),
            "property" => self.property_line(words.collect()),
            "end_header" => Ok(Step::Done),
            other => Err(format!(
                "unknown header keyword {:?}; expected comment, obj_info, format, element, \
                 property or end_header",
                shorten(other)
            )),
        }
    }

    fn format_line(&mut self, words: Vec<&str>) -> Result<Step, String> {
        const EXPECTED: &str = "expected `format ascii|binary_little_endian|binary_big_endian 1.0`";
        if self.encoding.is_some() {
            return Err("a second `format` line; a header has exactly one".into());
        }
        let [name, version] = words[..] else {
            return Err(format!(
                "{EXPECTED}, found {} words after `format`",
                words.len()
            ));
        };
        let encoding = Encoding::from_name(name)
            .ok_or_else(|| format!("{EXPECTED}, found format {:?}", shorten(name)))?;
        if !version.starts_with('1') || version.parse::<f64>().is_err() {
            return Err(format!(
                "{EXPECTED}, found version {:?} (only 1.x exists)",
                shorten(version)
            ));
        }
        self.encoding = Some(encoding);
        self.version = version.to_string();
        Ok(Step::More)
    }

    fn element_line(&mut self, words: Vec<&str>) -> Result<Step, String> {
        let [name, count] = words[..] else {
            return Err(format!(
                "expected `element NAME COUNT`, found {} words after `element`",
                words.len()
            ));
        };
        let count = count.parse::<u64>().map_err(|_| {
            format!(
                "expected a non-negative element count for {name:?}, found {:?}",
                shorten(count)
            )
        })?;
        self.elements.push(Element {
            name: name.to_string(),
            count,
            properties: Vec::new(),
        });
        Ok(Step::More)
    }

    fn property_line(&mut self, words: Vec<&str>) -> Result<Step, String> {
        let Some(element) = self.elements.last_mut() else {
            return Err(
                "`property` before any `element` line; expected `element NAME COUNT` \
                        first"
                    .into(),
            );
        };
        let property = match words[..] {
            ["list", count, item, name] => {
                let count = scalar_type(count)?;
                if count.is_float() {
                    return Err(format!(
                        "list count type must be an integer type, found {:?}",
                        count.ply_name()
                    ));
                }
                Property {
                    name: name.to_string(),
                    kind: PropertyKind::List {
                        count,
                        item: scalar_type(item)?,
                    },
                }
            }
            ["list", ..] => {
                return Err("expected `property list COUNT_TYPE ITEM_TYPE NAME`".into());
            }
            [ty, name] => Property {
                name: name.to_string(),
                kind: PropertyKind::Scalar(scalar_type(ty)?),
            },
            _ => {
                return Err(format!(
                    "expected `property TYPE NAME` or `property list COUNT_TYPE ITEM_TYPE \
                     NAME`, found {} words after `property`",
                    words.len()
                ));
            }
        };
        element.properties.push(property);
        Ok(Step::More)
    }
}

fn scalar_type(name: &str) -> Result<ScalarType, String> {
    ScalarType::from_ply_name(name).ok_or_else(|| {
        format!(
            "unknown type {:?}; expected one of {TYPE_NAMES}",
            shorten(name)
        )
    })
}

/// A header word cut to a readable length for error messages.
fn shorten(text: &str) -> String {
    const MAX: usize = 60;
    if text.chars().count() <= MAX {
        text.to_string()
    } else {
        let cut: String = text.chars().take(MAX).collect();
        format!("{cut}…")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<Header> {
        parse_header(&mut text.as_bytes(), Path::new("t.ply"))
    }

    fn syntax_line(text: &str) -> (u64, String) {
        match parse(text) {
            Err(Error::Syntax { line, message, .. }) => (line, message),
            other => panic!("expected a syntax error, got {other:?}"),
        }
    }

    #[test]
    fn parses_elements_properties_and_body_offset() {
        let text = "ply\r\nformat binary_big_endian 1.0\r\ncomment hi\r\nelement vertex 3\r\n\
                    property float32 x\r\nobj_info x\r\nelement face 1\r\n\
                    property list uint8 int32 vertex_index\r\nend_header\r\nBODY";
        let header = parse(text).expect("valid header");
        assert_eq!(header.encoding, Encoding::BinaryBigEndian);
        assert_eq!(header.elements.len(), 2);
        assert_eq!(header.elements[0].count, 3);
        assert_eq!(header.elements[0].fixed_size(), Some(4));
        assert_eq!(
            header.elements[1].properties[0].declaration(),
            "list uchar int vertex_index"
        );
        assert_eq!(header.elements[1].fixed_size(), None);
        assert_eq!(header.comments, ["comment hi", "obj_info x"]);
        assert_eq!(&text[header.body_offset as usize..], "BODY");
        assert_eq!(header.header_lines, 9);
    }

    #[test]
    fn errors_name_the_line() {
        let (line, message) = syntax_line("ply\nformat ascii 1.0\nelement v 1\nproperty int64 x\n");
        assert_eq!(line, 4);
        assert!(message.contains("unknown type \"int64\""), "{message}");

        let (line, message) = syntax_line("ply\nformat ascii 1.0\nproperty float x\n");
        assert_eq!(line, 3);
        assert!(message.contains("before any `element`"), "{message}");

        let (line, message) = syntax_line("ply\nformat ascii 1.0\nelement v 1\n");
        assert_eq!(line, 4);
        assert!(message.contains("end_header"), "{message}");

        let (line, message) = syntax_line("ply\nformat text 1.0\nend_header\n");
        assert_eq!(line, 2);
        assert!(message.contains("format \"text\""), "{message}");

        let (line, _) = syntax_line("plx\n");
        assert_eq!(line, 1);
    }
}
