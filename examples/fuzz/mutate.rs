//! The fuzz runner's mutations: byte-level edits for any file (bit flips, interesting bytes
//! and integers, deleted, repeated and cut ranges) and token-level edits for text files
//! (numbers replaced by counts that are negative, huge or not numbers; tokens inserted; lines
//! repeated or dropped), with a small seeded generator so a run is repeatable from its seed.

/// A splitmix64 generator: small, seedable, good enough to pick mutations.
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Rng {
        Rng(seed ^ 0x9e37_79b9_7f4a_7c15)
    }

    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    /// A number in `0..n` (`n` > 0).
    pub fn below(&mut self, n: usize) -> usize {
        (self.next_u64() % n.max(1) as u64) as usize
    }

    pub fn chance(&mut self, one_in: usize) -> bool {
        self.below(one_in) == 0
    }
}

/// Counts and values that readers get wrong: negative, zero, at and past integer limits,
/// larger than any file, and not numbers at all.
const NUMBERS: &[&str] = &[
    "0",
    "-1",
    "-3",
    "1",
    "2",
    "3",
    "255",
    "256",
    "65535",
    "65536",
    "2147483647",
    "2147483648",
    "4294967295",
    "4294967296",
    "1000000000000",
    "18446744073709551615",
    "18446744073709551616",
    "-9223372036854775808",
    "1e308",
    "-1e308",
    "1e-320",
    "nan",
    "inf",
    "-inf",
    "0.5",
    "-0",
    "",
];

/// Tokens to insert between others.
const TOKENS: &[&str] = &[
    "junk",
    "-3",
    "7",
    "nan",
    "#",
    "\n",
    "\r\n",
    " ",
    "\t",
    "\0",
    "=",
    ":",
    "(",
    ")",
    ",",
    "//",
    "end_header\n",
    "element vertex 1\n",
    "property list int int vertex_indices\n",
];

const BYTES: &[u8] = &[0, 1, 0x7f, 0x80, 0xff, b'-', b'9', b' ', b'\n', b'.', b'e'];

const WORDS: &[u64] = &[
    0,
    1,
    0x7f,
    0xff,
    0xffff,
    0x7fff_ffff,
    0x8000_0000,
    0xffff_ffff,
    0x1_0000_0000,
    1_000_000_000_000, // 10^12
    u64::MAX,
];

/// Applies one to four random edits to `data`.
pub fn mutate(rng: &mut Rng, data: &mut Vec<u8>, text: bool) {
    for _ in 0..1 + rng.below(4) {
        let op = if text { rng.below(11) } else { rng.below(7) };
        match op {
            0 => flip_bit(rng, data),
            1 => set_byte(rng, data),
            2 => delete_range(rng, data),
            3 => repeat_range(rng, data),
            4 => truncate(rng, data),
            5 | 6 => {
                if text {
                    replace_number(rng, data)
                } else {
                    set_word(rng, data)
                }
            }
            7 | 8 => replace_number(rng, data),
            9 => insert_token(rng, data),
            _ => edit_line(rng, data),
        }
    }
}

fn flip_bit(rng: &mut Rng, data: &mut [u8]) {
    if !data.is_empty() {
        let at = rng.below(data.len());
        data[at] ^= 1 << rng.below(8);
    }
}

fn set_byte(rng: &mut Rng, data: &mut [u8]) {
    if !data.is_empty() {
        let at = rng.below(data.len());
        data[at] = if rng.chance(2) {
            BYTES[rng.below(BYTES.len())]
        } else {
            rng.next_u64() as u8
        };
    }
}

/// Overwrites 1, 2, 4 or 8 bytes (either endianness) with an interesting integer.
fn set_word(rng: &mut Rng, data: &mut [u8]) {
    let width = 1 << rng.below(4);
    if data.len() < width {
        return;
    }
    let at = rng.below(data.len() - width + 1);
    let value = WORDS[rng.below(WORDS.len())];
    let bytes = if rng.chance(2) {
        value.to_le_bytes()
    } else {
        value.to_be_bytes()
    };
    let from = if rng.chance(2) { 0 } else { 8 - width };
    data[at..at + width].copy_from_slice(&bytes[from..from + width]);
}

fn delete_range(rng: &mut Rng, data: &mut Vec<u8>) {
    if !data.is_empty() {
        let at = rng.below(data.len());
        let len = (1 + rng.below(16)).min(data.len() - at);
        data.drain(at..at + len);
    }
}

fn repeat_range(rng: &mut Rng, data: &mut Vec<u8>) {
    if data.is_empty() || data.len() > 1 << 20 {
        return;
    }
    let from = rng.below(data.len());
    let len = (1 + rng.below(64)).min(data.len() - from);
    let piece = data[from..from + len].to_vec();
    let to = rng.below(data.len() + 1);
    data.splice(to..to, piece);
}

fn truncate(rng: &mut Rng, data: &mut Vec<u8>) {
    let keep = rng.below(data.len() + 1);
    data.truncate(keep);
}

/// The byte ranges of the numbers in `data` (digits with a sign, point or exponent).
fn number_spans(data: &[u8]) -> Vec<(usize, usize)> {
    let mut spans = Vec::new();
    let mut i = 0;
    while i < data.len() {
        if data[i].is_ascii_digit() {
            let mut start = i;
            if start > 0 && data[start - 1] == b'-' {
                start -= 1;
            }
            while i < data.len() && (data[i].is_ascii_digit() || b".eE+-".contains(&data[i])) {
                i += 1;
            }
            spans.push((start, i));
        } else {
            i += 1;
        }
    }
    spans
}

fn replace_number(rng: &mut Rng, data: &mut Vec<u8>) {
    let spans = number_spans(data);
    if spans.is_empty() {
        return insert_token(rng, data);
    }
    // Header counts come first: favour the early numbers half the time.
    let pick = if rng.chance(2) {
        rng.below(spans.len().min(12))
    } else {
        rng.below(spans.len())
    };
    let (start, end) = spans[pick];
    let number = NUMBERS[rng.below(NUMBERS.len())];
    data.splice(start..end, number.bytes());
}

fn insert_token(rng: &mut Rng, data: &mut Vec<u8>) {
    let spaces: Vec<usize> = data
        .iter()
        .enumerate()
        .filter(|(_, b)| b.is_ascii_whitespace())
        .map(|(i, _)| i)
        .collect();
    let at = if spaces.is_empty() {
        rng.below(data.len() + 1)
    } else {
        spaces[rng.below(spaces.len())]
    };
    let token = format!(" {}", TOKENS[rng.below(TOKENS.len())]);
    data.splice(at..at, token.bytes());
}

/// Repeats or drops a whole line.
fn edit_line(rng: &mut Rng, data: &mut Vec<u8>) {
    let starts: Vec<usize> = std::iter::once(0)
        .chain(
            data.iter()
                .enumerate()
                .filter(|(_, b)| **b == b'\n')
                .map(|(i, _)| i + 1),
        )
        .filter(|&i| i < data.len())
        .collect();
    if starts.is_empty() {
        return;
    }
    let k = rng.below(starts.len());
    let start = starts[k];
    let end = starts.get(k + 1).copied().unwrap_or(data.len());
    if rng.chance(2) {
        let line = data[start..end].to_vec();
        data.splice(end..end, line);
    } else {
        data.drain(start..end);
    }
}
