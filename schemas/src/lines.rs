//! Line framing for JSON Lines input, from a stream service's stdin or a file.
//!
//! A reader must outlive its worst input line. [`BoundedLines`] therefore reads bytes, not
//! `String`s: a line that is not UTF-8 is handed back as [`Line::NotUtf8`] instead of ending the
//! stream, and a line longer than the cap is skipped as [`Line::TooLong`] without ever being held
//! in memory whole (its bytes are discarded as they arrive, up to the next newline), so one
//! endless line cannot exhaust memory.

use std::io::{self, BufRead, ErrorKind, Read};

/// Longest line a stream service accepts, in bytes, not counting its `\n` (a `\r` before it does
/// count): 1 MiB. An episode spec is a few kilobytes (its reference path dominates), so this
/// leaves room for paths of thousands of points.
pub const MAX_LINE_BYTES: usize = 1 << 20;

/// Longest line of a JSON Lines file: 64 MiB. A result line of a 10,000-step episode (trajectory
/// and hints) is about 1.5 MB; anything far beyond that is not ours.
pub const MAX_FILE_LINE_BYTES: usize = 64 << 20;

/// One input line, classified.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Line {
    /// A UTF-8 line without its line terminator (`\n` or `\r\n`).
    Text(String),
    /// Bytes that are not UTF-8; `valid_up_to` is the offset of the first bad byte.
    NotUtf8 { valid_up_to: usize },
    /// A line longer than the cap; `bytes` is its full length (newline excluded).
    TooLong { bytes: u64 },
}

/// Iterates over the lines of a reader as `(1-based line number, Line)`, holding at most
/// `max + 1` bytes of a line at a time. Only real read errors are errors.
pub struct BoundedLines<R> {
    reader: R,
    max: usize,
    number: usize,
    buf: Vec<u8>,
}

impl<R: BufRead> BoundedLines<R> {
    pub fn new(reader: R, max: usize) -> Self {
        Self {
            reader,
            max,
            number: 0,
            buf: Vec::new(),
        }
    }

    fn read_line(&mut self) -> io::Result<Option<(usize, Line)>> {
        self.buf.clear();
        // One byte past the cap tells "exactly at the cap" from "over it".
        let limit = self.max as u64 + 1;
        let n = (&mut self.reader)
            .take(limit)
            .read_until(b'\n', &mut self.buf)?;
        if n == 0 {
            return Ok(None);
        }
        self.number += 1;
        let ended = self.buf.last() == Some(&b'\n');
        if ended {
            self.buf.pop();
        } else if self.buf.len() > self.max {
            let rest = self.discard_line()?;
            return Ok(Some((
                self.number,
                Line::TooLong {
                    bytes: self.buf.len() as u64 + rest,
                },
            )));
        }
        if self.buf.last() == Some(&b'\r') {
            self.buf.pop();
        }
        let line = match std::str::from_utf8(&self.buf) {
            Ok(text) => Line::Text(text.to_owned()),
            Err(e) => Line::NotUtf8 {
                valid_up_to: e.valid_up_to(),
            },
        };
        Ok(Some((self.number, line)))
    }

    /// Skips the rest of the current line (through its newline) in the reader's own buffer, so
    /// memory stays constant however long the line is. Returns the bytes skipped before the newline.
    fn discard_line(&mut self) -> io::Result<u64> {
        let mut skipped = 0u64;
        loop {
            let chunk = match self.reader.fill_buf() {
                Ok(chunk) => chunk,
                Err(e) if e.kind() == ErrorKind::Interrupted => continue,
                Err(e) => return Err(e),
            };
            if chunk.is_empty() {
                return Ok(skipped);
            }
            if let Some(i) = chunk.iter().position(|&b| b == b'\n') {
                self.reader.consume(i + 1);
                return Ok(skipped + i as u64);
            }
            let n = chunk.len();
            self.reader.consume(n);
            skipped += n as u64;
        }
    }
}

impl<R: BufRead> Iterator for BoundedLines<R> {
    type Item = io::Result<(usize, Line)>;

    fn next(&mut self) -> Option<Self::Item> {
        self.read_line().transpose()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lines(input: &[u8], max: usize) -> Vec<(usize, Line)> {
        // A tiny buffer makes the over-long path cross many fill_buf calls.
        let reader = io::BufReader::with_capacity(3, input);
        BoundedLines::new(reader, max)
            .collect::<io::Result<_>>()
            .unwrap()
    }

    #[test]
    fn classifies_lines_and_counts_them() {
        let text = |s: &str| Line::Text(s.to_string());
        let got = lines(b"abc\r\n\xff\xfe\n0123456789xyz\nabcde\n\nlast", 5);
        assert_eq!(
            got,
            vec![
                (1, text("abc")),
                (2, Line::NotUtf8 { valid_up_to: 0 }),
                (3, Line::TooLong { bytes: 13 }),
                (4, text("abcde")),
                (5, text("")),
                (6, text("last")),
            ]
        );
    }

    #[test]
    fn a_line_one_over_the_cap_is_too_long_even_at_the_end() {
        assert_eq!(lines(b"abcdef", 5), vec![(1, Line::TooLong { bytes: 6 })]);
        assert_eq!(
            lines(b"abcdef\nok\n", 5),
            vec![
                (1, Line::TooLong { bytes: 6 }),
                (2, Line::Text("ok".into()))
            ]
        );
        assert!(lines(b"", 5).is_empty());
    }
}
