//! Reading take files (JSON lines of [`StateRecord`]) one state at a time, with the checks
//! an export or a replay needs: every line parses, every line names the same blendshapes in
//! the same order, and `pts_ns`, where present, strictly increases.
//!
//! Errors name the file, the line and what is wrong: a truncated last line, an unknown or
//! missing blendshape, a timestamp that goes back.

use std::fs::File;
use std::io::{BufRead, BufReader};
use std::path::Path;

use crate::state::StateRecord;
use crate::{Error, Result};

/// Streams the states of a take, checking them as it goes (see the module documentation).
pub struct TakeReader<R> {
    reader: R,
    what: String,
    line: String,
    line_no: usize,
    /// Byte offset of the next line, and of the last state's line.
    offset: u64,
    line_offset: u64,
    names: Option<Vec<String>>,
    first_line: usize,
    prev: Option<(usize, Option<u64>)>,
}

impl TakeReader<BufReader<File>> {
    /// Opens a take file.
    pub fn open(path: &Path) -> Result<Self> {
        let f = File::open(path).map_err(|e| Error::io(path, e))?;
        Ok(Self::new(
            BufReader::with_capacity(1 << 16, f),
            &path.display().to_string(),
        ))
    }
}

impl<R: BufRead> TakeReader<R> {
    /// Reads from `reader`; `what` names it in errors (usually the path).
    pub fn new(reader: R, what: &str) -> Self {
        TakeReader {
            reader,
            what: what.to_string(),
            line: String::new(),
            line_no: 0,
            offset: 0,
            line_offset: 0,
            names: None,
            first_line: 0,
            prev: None,
        }
    }

    fn err(&self, msg: impl Into<String>) -> Error {
        Error::invalid(
            format!("take {} line {}", self.what, self.line_no),
            msg.into(),
        )
    }

    /// The blendshape names of the take (known once a state has been read).
    pub fn names(&self) -> Option<&[String]> {
        self.names.as_deref()
    }

    /// The 1-based line number of the last state returned.
    pub fn line_number(&self) -> usize {
        self.line_no
    }

    /// The byte range (offset, length with the newline) of the last state's line.
    pub fn line_span(&self) -> (u64, usize) {
        (self.line_offset, self.line.len())
    }

    /// The next state, `None` at the end of the file. Blank lines are skipped.
    pub fn next_record(&mut self) -> Result<Option<StateRecord>> {
        loop {
            self.line.clear();
            let n = self
                .reader
                .read_line(&mut self.line)
                .map_err(|e| Error::invalid(format!("take {}", self.what), e.to_string()))?;
            if n == 0 {
                return Ok(None);
            }
            self.line_no += 1;
            self.line_offset = self.offset;
            self.offset += n as u64;
            if self.line.trim().is_empty() {
                continue;
            }
            let complete = self.line.ends_with('\n');
            let rec = match StateRecord::from_line(&self.line) {
                Ok(r) => r,
                Err(e) if !complete => {
                    return Err(self.err(format!(
                        "the file ends in the middle of a line (truncated take?): {e}"
                    )));
                }
                Err(e) => return Err(self.err(e.to_string())),
            };
            self.check(&rec)?;
            return Ok(Some(rec));
        }
    }

    fn check(&mut self, rec: &StateRecord) -> Result<()> {
        match &self.names {
            None => {
                let names = rec.names();
                if let Some(dup) = names
                    .iter()
                    .enumerate()
                    .find(|(i, n)| names[..*i].contains(n))
                {
                    return Err(self.err(format!("blendshape {:?} appears twice", dup.1)));
                }
                self.names = Some(names);
                self.first_line = self.line_no;
            }
            Some(names) => {
                let same = names.len() == rec.weights.len()
                    && names.iter().zip(&rec.weights).all(|(a, (b, _))| a == b);
                if !same {
                    let extra: Vec<&str> = rec
                        .weights
                        .iter()
                        .map(|(n, _)| n.as_str())
                        .filter(|n| !names.iter().any(|m| m == n))
                        .collect();
                    let missing: Vec<&str> = names
                        .iter()
                        .map(String::as_str)
                        .filter(|n| !rec.weights.iter().any(|(m, _)| m == n))
                        .collect();
                    let msg = if !extra.is_empty() {
                        format!(
                            "unknown blendshape {:?} (not on line {})",
                            extra[0], self.first_line
                        )
                    } else if !missing.is_empty() {
                        format!(
                            "blendshape {:?} of line {} is missing",
                            missing[0], self.first_line
                        )
                    } else {
                        format!(
                            "the blendshapes are in another order than on line {}",
                            self.first_line
                        )
                    };
                    return Err(self.err(msg));
                }
            }
        }
        if let Some((line, prev)) = self.prev {
            match (prev, rec.pts_ns) {
                (Some(p), Some(q)) if q <= p => {
                    return Err(self.err(format!(
                        "pts_ns {q} is not after line {line}'s {p} (timestamps must increase)"
                    )));
                }
                (Some(_), None) => {
                    return Err(self.err(format!("has no pts_ns, but line {line} has one")));
                }
                (None, Some(_)) => {
                    return Err(self.err(format!(
                        "has a pts_ns, but line {line} has none (a take has timestamps on \
                         every line or on none)"
                    )));
                }
                _ => {}
            }
        }
        self.prev = Some((self.line_no, rec.pts_ns));
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn line(frame: u64, pts: Option<u64>, names: &[&str]) -> String {
        let r = StateRecord {
            frame,
            pts_ns: pts,
            timecode: None,
            weights: names.iter().map(|n| (n.to_string(), 0.5)).collect(),
            rotation: [0.0, 0.0, 0.0, 1.0],
            translation_mm: [0.0; 3],
            confidence: 1.0,
            tracking: true,
        };
        r.to_line()
    }

    fn read_all(text: &str) -> Result<Vec<StateRecord>> {
        let mut r = TakeReader::new(text.as_bytes(), "t.jsonl");
        let mut out = Vec::new();
        while let Some(rec) = r.next_record()? {
            out.push(rec);
        }
        Ok(out)
    }

    #[test]
    fn reads_a_good_take_and_skips_blank_lines() {
        let text = format!(
            "{}\n{}{}",
            line(0, Some(0), &["a", "b"]),
            line(1, Some(10), &["a", "b"]),
            line(2, Some(20), &["a", "b"])
        );
        let recs = read_all(&text).unwrap();
        assert_eq!(recs.len(), 3);
        let mut r = TakeReader::new(text.as_bytes(), "t");
        r.next_record().unwrap();
        r.next_record().unwrap();
        let (off, len) = r.line_span();
        let second = &text[off as usize..off as usize + len];
        assert_eq!(StateRecord::from_line(second).unwrap().frame, 1);
        assert_eq!(recs[2].pts_ns, Some(20));
    }

    #[test]
    fn bad_takes_say_which_line_and_why() {
        let ab = ["a", "b"];
        let cases: Vec<(String, &[&str])> = vec![
            (
                format!("{}{}", line(0, Some(0), &ab), &line(1, Some(5), &ab)[..30]),
                &["line 2", "truncated"],
            ),
            (
                format!("{}{}", line(0, Some(0), &ab), line(1, Some(5), &["a", "c"])),
                &["line 2", "unknown blendshape \"c\""],
            ),
            (
                format!("{}{}", line(0, Some(0), &ab), line(1, Some(5), &["a"])),
                &["line 2", "\"b\"", "missing"],
            ),
            (
                format!("{}{}", line(0, Some(0), &ab), line(1, Some(5), &["b", "a"])),
                &["line 2", "order"],
            ),
            (
                format!("{}{}", line(0, Some(10), &ab), line(1, Some(10), &ab)),
                &["line 2", "pts_ns 10 is not after line 1's 10"],
            ),
            (
                format!("{}{}", line(0, Some(10), &ab), line(1, None, &ab)),
                &["line 2", "no pts_ns"],
            ),
            (line(0, None, &["a", "a"]), &["line 1", "twice"]),
            ("{\"frame\": 1}\n".to_string(), &["line 1", "missing field"]),
        ];
        for (text, needles) in cases {
            let e = read_all(&text).unwrap_err().to_string();
            for n in needles {
                assert!(e.contains(n), "{e:?} lacks {n:?}");
            }
            assert!(e.contains("t.jsonl"), "{e}");
        }
    }
}
