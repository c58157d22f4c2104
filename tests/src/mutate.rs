//! A small seeded mutator for fuzz-style tests on stable Rust: it turns a valid input into
//! thousands of broken ones (bit flips, interesting bytes and integers, deleted, duplicated
//! and truncated ranges, and tokens from a dictionary spliced in), reproducibly from a seed.
//!
//! It is not coverage-guided; the seeds are valid files of each format, so most mutants get
//! past the first checks and exercise the parsers and validators behind them.

/// Bytes that often change the meaning of text formats.
const BYTES: &[u8] = b"\x00\x01\x7f\x80\xff09-+.eE\"'{}[],:\n \t\\/&*!%";
/// Integers that often break length and count fields (written little-endian).
const INTEGERS: &[u64] = &[
    0,
    1,
    0x7f,
    0xff,
    0x7fff,
    0xffff,
    0x7fff_ffff,
    0x8000_0000,
    0xffff_ffff,
    0x7fff_ffff_ffff_ffff,
    u64::MAX,
];
/// Tokens spliced into text formats by default.
pub const TEXT_TOKENS: &[&str] = &[
    "NaN",
    "nan",
    "inf",
    "-inf",
    "1e309",
    "-1e309",
    "1e30",
    "-1",
    "0",
    "-0",
    "4294967296",
    "18446744073709551616",
    "99999999999999999999",
    "0.0000001",
    "null",
    "true",
    "[]",
    "{}",
    "\"\"",
    "[[[[[[[[[[",
    "]]]]]]]]]]",
    "\"../../../../etc/passwd\"",
    "\"/dev/zero\"",
    "\"file:///dev/zero\"",
    "\"data:application/octet-stream;base64,AAAA\"",
    "%00",
    "%FF",
    "\\u0000",
    "\\ud800",
    "&a",
    "*a",
    "!!binary",
    "<<: *a",
    "---",
    "\n- ",
    ": ",
];

/// A reproducible source of mutants.
pub struct Mutator {
    state: u64,
    tokens: Vec<Vec<u8>>,
}

impl Mutator {
    /// A mutator seeded with `seed`, splicing `tokens` (besides bytes and integers).
    pub fn new(seed: u64, tokens: &[&str]) -> Self {
        Mutator {
            state: seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1,
            tokens: tokens.iter().map(|t| t.as_bytes().to_vec()).collect(),
        }
    }

    fn next(&mut self) -> u64 {
        // xorshift64*
        let mut x = self.state;
        x ^= x >> 12;
        x ^= x << 25;
        x ^= x >> 27;
        self.state = x;
        x.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }

    /// A number in `0..n` (0 when `n` is 0).
    pub fn below(&mut self, n: usize) -> usize {
        if n == 0 {
            0
        } else {
            (self.next() % n as u64) as usize
        }
    }

    /// A short range inside `len`: (start, end).
    fn range(&mut self, len: usize) -> (usize, usize) {
        let start = self.below(len);
        let max = if self.below(8) == 0 { len / 2 + 1 } else { 16 };
        let end = (start + 1 + self.below(max)).min(len);
        (start, end)
    }

    /// `input` with one to four random mutations.
    pub fn mutate(&mut self, input: &[u8]) -> Vec<u8> {
        let mut v = input.to_vec();
        for _ in 0..1 + self.below(4) {
            self.mutate_once(&mut v);
        }
        v
    }

    fn mutate_once(&mut self, v: &mut Vec<u8>) {
        if v.is_empty() {
            let b = BYTES[self.below(BYTES.len())];
            v.push(b);
            return;
        }
        let len = v.len();
        match self.below(10) {
            0 => {
                let i = self.below(len);
                let bit = self.below(8);
                v[i] ^= 1 << bit;
            }
            1 => {
                let i = self.below(len);
                let b = BYTES[self.below(BYTES.len())];
                v[i] = b;
            }
            2 => {
                let (a, b) = self.range(len);
                v.drain(a..b);
            }
            3 | 4 if !self.tokens.is_empty() => {
                let k = self.below(self.tokens.len());
                let t = self.tokens[k].clone();
                let i = self.below(len + 1);
                if self.below(2) == 0 {
                    v.splice(i..i, t);
                } else {
                    let end = (i + t.len()).min(len);
                    v.splice(i..end, t);
                }
            }
            5 => {
                let (a, b) = self.range(len);
                let chunk = v[a..b].to_vec();
                let i = self.below(len + 1);
                v.splice(i..i, chunk);
            }
            6 => {
                let k = self.below(INTEGERS.len());
                let n = INTEGERS[k];
                let w = self.below(4);
                let width = [1usize, 2, 4, 8][w];
                let i = self.below(len);
                for (k, b) in n.to_le_bytes().iter().take(width).enumerate() {
                    if let Some(slot) = v.get_mut(i + k) {
                        *slot = *b;
                    }
                }
            }
            7 => v.truncate(self.below(len)),
            8 => {
                // a run of digits replaced by an extreme number
                let i = self.below(len);
                if let Some(s) = (i..len).find(|&k| v[k].is_ascii_digit()) {
                    let e = (s..len).find(|&k| !v[k].is_ascii_digit()).unwrap_or(len);
                    let k = self.below(6);
                    let t = ["NaN", "1e309", "-1", "4294967297", "0", "1e30"][k];
                    v.splice(s..e, t.bytes());
                }
            }
            _ => {
                let i = self.below(len);
                let j = self.below(len);
                v.swap(i, j);
            }
        }
    }
}

/// Numbers that JSON can carry and that break ranges, counts and indices.
const JSON_NUMBERS: &[f64] = &[
    0.0,
    -0.0,
    -1.0,
    0.5,
    1.0,
    2.0,
    255.0,
    65536.0,
    4294967296.0,
    1e20,
    -1e20,
    1e30,
    1e38,
    1e308,
    -1e308,
    5e-324,
];
/// Strings that break names, paths and URIs.
const JSON_STRINGS: &[&str] = &[
    "",
    "../../../../etc/passwd",
    "/dev/zero",
    "/etc/hostname",
    "file:///dev/zero",
    "data:application/octet-stream;base64,AAAA",
    "data:,x",
    "%FF%FE",
    "*",
    "VEC3",
    "MAT4",
    "SCALAR",
];

impl Mutator {
    /// `input` parsed as JSON with one to three values changed (numbers to extreme values,
    /// strings to paths and tokens, arrays and objects shortened, grown or emptied), written
    /// back as JSON; a structure-aware mutant that gets past the syntax check. Falls back to
    /// [`Self::mutate`] when `input` is not JSON.
    pub fn mutate_json(&mut self, input: &[u8]) -> Vec<u8> {
        let Ok(mut v) = serde_json::from_slice::<serde_json::Value>(input) else {
            return self.mutate(input);
        };
        for _ in 0..1 + self.below(3) {
            let n = count_nodes(&v);
            let k = self.below(n);
            self.mutate_node(&mut v, k);
        }
        serde_json::to_vec(&v).unwrap_or_default()
    }

    /// Mutates the `k`-th node of `v` in pre-order; returns the nodes left to skip.
    fn mutate_node(&mut self, v: &mut serde_json::Value, k: usize) -> usize {
        use serde_json::Value;
        if k == 0 {
            let new = match (&*v, self.below(6)) {
                (_, 0) => [
                    Value::Null,
                    Value::Bool(true),
                    Value::Array(vec![]),
                    serde_json::json!({}),
                ][self.below(4)]
                .clone(),
                (Value::Number(_), _) | (_, 1) => {
                    let x = JSON_NUMBERS[self.below(JSON_NUMBERS.len())];
                    serde_json::Number::from_f64(x).map_or(Value::Null, Value::Number)
                }
                (Value::String(_), _) | (_, 2) => {
                    let long = "a".repeat(10_000);
                    let s = if self.below(8) == 0 {
                        long
                    } else {
                        JSON_STRINGS[self.below(JSON_STRINGS.len())].to_string()
                    };
                    Value::String(s)
                }
                (Value::Array(a), _) if !a.is_empty() => {
                    let mut a = a.clone();
                    match self.below(3) {
                        0 => {
                            let i = self.below(a.len());
                            a.remove(i);
                        }
                        1 => {
                            let i = self.below(a.len());
                            let x = a[i].clone();
                            for _ in 0..1 + self.below(4) {
                                a.push(x.clone());
                            }
                        }
                        _ => a.truncate(self.below(a.len())),
                    }
                    Value::Array(a)
                }
                (Value::Object(o), _) if !o.is_empty() => {
                    let mut o = o.clone();
                    let keys: Vec<String> = o.keys().cloned().collect();
                    let key = &keys[self.below(keys.len())];
                    if self.below(2) == 0 {
                        o.remove(key);
                    } else {
                        let other = &keys[self.below(keys.len())];
                        let x = o[other].clone();
                        o.insert(key.clone(), x);
                    }
                    Value::Object(o)
                }
                (other, _) => other.clone(),
            };
            *v = new;
            return 0;
        }
        let mut left = k - 1;
        match v {
            serde_json::Value::Array(a) => {
                for x in a {
                    let n = count_nodes(x);
                    if left < n {
                        return self.mutate_node(x, left);
                    }
                    left -= n;
                }
            }
            serde_json::Value::Object(o) => {
                for (_, x) in o.iter_mut() {
                    let n = count_nodes(x);
                    if left < n {
                        return self.mutate_node(x, left);
                    }
                    left -= n;
                }
            }
            _ => {}
        }
        left
    }
}

fn count_nodes(v: &serde_json::Value) -> usize {
    1 + match v {
        serde_json::Value::Array(a) => a.iter().map(count_nodes).sum(),
        serde_json::Value::Object(o) => o.values().map(count_nodes).sum(),
        _ => 0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mutants_are_reproducible_and_varied() {
        let seed = b"{\"a\": [1, 2, 3], \"b\": \"text\"}";
        let run = |s| {
            let mut m = Mutator::new(s, TEXT_TOKENS);
            (0..200).map(|_| m.mutate(seed)).collect::<Vec<_>>()
        };
        assert_eq!(run(7), run(7));
        let a = run(7);
        assert_ne!(a, run(8));
        let distinct: std::collections::HashSet<_> = a.iter().collect();
        assert!(distinct.len() > 150);
        assert!(a.iter().any(|m| m.len() < seed.len()));
        assert!(a.iter().any(|m| m.len() > seed.len()));
        // structure-aware mutants stay JSON
        let mut m = Mutator::new(3, TEXT_TOKENS);
        let js: Vec<_> = (0..100).map(|_| m.mutate_json(seed)).collect();
        assert!(
            js.iter()
                .all(|j| serde_json::from_slice::<serde_json::Value>(j).is_ok())
        );
        assert!(js.iter().collect::<std::collections::HashSet<_>>().len() > 50);
    }
}
