//! OpenDrop firmware `hardware_def.h` files: the fluxel table `FluxelID[width][height]` (C
//! initialiser braces, one inner list per column x, one entry per row y) gives each pad of the
//! array its driver output; `#define FluxlPad_width` / `FluxlPad_heigth` (the firmware's
//! spelling; `_height` is read too) must agree with it. The pads become a full rectangular
//! array (x the column, y the row, from the top left) and their outputs chain bits one to one.
//! The control pins, voltage set-up and feedback-pad tables are reported, not mapped; the file
//! names no reservoirs.

use super::{Draft, ImportError};
use crate::chip::Coord;

/// The largest driver output read (OpenDrop boards drive 128; room for larger chains).
const MAX_OUTPUT: usize = 4095;

pub(super) fn parse(text: &str, file: &str) -> Result<Draft, ImportError> {
    let src = Source::new(text, file);
    let table = src.fluxel_table()?;
    let (width, height) = (table.len(), table[0].len());
    for (name, declared) in [("width", width), ("height", height)] {
        if let Some((line, value)) = src.define(name)?
            && value != declared
        {
            return Err(src.bad_line(line, format!("FluxlPad_{name} is {value} but FluxelID has {declared}")));
        }
    }
    let side = crate::profile::validate::MAX_SIDE;
    if width < 2 || height < 2 || width > side || height > side {
        return Err(ImportError::NotMapped {
            path: file.into(),
            reason: format!("the fluxel table is {width}x{height}; a profile holds 2x2 to {side}x{side}"),
        });
    }
    let mut d = Draft {
        rows: height,
        cols: width,
        ..Draft::default()
    };
    for (x, column) in table.iter().enumerate() {
        for (y, &output) in column.iter().enumerate() {
            d.pins.push((Coord::new(y, x), output));
        }
    }
    src.check_unique(&d.pins)?;
    d.notes.extend(src.unmapped());
    Ok(d)
}

/// The file with its comments blanked (line numbers kept), for finding declarations.
struct Source<'a> {
    code: String,
    file: &'a str,
}

impl<'a> Source<'a> {
    fn new(text: &str, file: &'a str) -> Self {
        Source {
            code: blank_comments(text),
            file,
        }
    }

    fn bad_line(&self, line: usize, reason: String) -> ImportError {
        ImportError::Malformed {
            path: self.file.into(),
            at: format!("line {line}"),
            reason,
        }
    }

    fn bad_at(&self, offset: usize, reason: String) -> ImportError {
        self.bad_line(line_of(&self.code, offset), reason)
    }

    /// `#define FluxlPad_<name> N` (with the firmware's `heigth` for height): its line and N.
    fn define(&self, name: &str) -> Result<Option<(usize, usize)>, ImportError> {
        let spellings: &[&str] = if name == "height" {
            &["FluxlPad_heigth", "FluxlPad_height"]
        } else {
            &["FluxlPad_width"]
        };
        for (i, line) in self.code.lines().enumerate() {
            let mut words = line.split_whitespace();
            if words.next() != Some("#define") || !words.next().is_some_and(|w| spellings.contains(&w)) {
                continue;
            }
            let value = words.next().unwrap_or("");
            return match value.parse::<usize>() {
                Ok(v) => Ok(Some((i + 1, v))),
                Err(_) => Err(self.bad_line(i + 1, format!("{} is `{value}`, not a count", spellings[0]))),
            };
        }
        Ok(None)
    }

    /// The `FluxelID[W][H] = { {…}, … }` table as columns of outputs.
    fn fluxel_table(&self) -> Result<Vec<Vec<usize>>, ImportError> {
        let start = self.code.find("FluxelID").ok_or_else(|| ImportError::Malformed {
            path: self.file.into(),
            at: "FluxelID".into(),
            reason: "no fluxel table: not an OpenDrop hardware_def.h".into(),
        })?;
        let mut scan = Scanner {
            src: self,
            text: &self.code,
            pos: start + "FluxelID".len(),
        };
        let (w, h) = (scan.dimension()?, scan.dimension()?);
        scan.skip_to('=')?;
        let table = scan.braces(w, h)?;
        if table.is_empty() || table[0].is_empty() {
            return Err(self.bad_at(start, "FluxelID is empty".into()));
        }
        Ok(table)
    }

    /// An output named by two pads is refused, naming both.
    fn check_unique(&self, pins: &[(Coord, usize)]) -> Result<(), ImportError> {
        let mut seen = std::collections::HashMap::new();
        for &(at, out) in pins {
            if let Some(first) = seen.insert(out, at) {
                return Err(ImportError::Malformed {
                    path: self.file.into(),
                    at: format!("FluxelID[{}][{}]", at.col, at.row),
                    reason: format!(
                        "output {out} is also FluxelID[{}][{}]: two pads on one output",
                        first.col, first.row
                    ),
                });
            }
        }
        Ok(())
    }

    /// What the file declares that a profile does not hold.
    fn unmapped(&self) -> Vec<String> {
        let pins: Vec<&str> = self
            .code
            .lines()
            .filter_map(|l| l.trim().strip_prefix("#define "))
            .filter_map(|l| l.split_whitespace().next())
            .filter(|n| n.ends_with("_pin"))
            .collect();
        let mut notes = Vec::new();
        if !pins.is_empty() {
            notes.push(format!(
                "{} control pins ({}): not mapped (the fluxel outputs are the chain's bits)",
                pins.len(),
                pins.iter().take(6).copied().collect::<Vec<_>>().join(", ")
            ));
        }
        if self.code.contains("pad_lookup_x") || self.code.contains("pad_lookup_y") {
            notes.push("pad_lookup_x/pad_lookup_y (the feedback pads): not mapped".into());
        }
        notes.push("the file names no reservoirs: add [[reservoirs]] for the cartridge's ports".into());
        notes
    }
}

/// A cursor over the comment-free text.
struct Scanner<'s, 'a> {
    src: &'s Source<'a>,
    text: &'s str,
    pos: usize,
}

impl Scanner<'_, '_> {
    fn skip_space(&mut self) {
        let rest = &self.text[self.pos..];
        self.pos += rest.len() - rest.trim_start().len();
    }

    fn peek(&mut self) -> Option<char> {
        self.skip_space();
        self.text[self.pos..].chars().next()
    }

    fn expect(&mut self, c: char, what: &str) -> Result<(), ImportError> {
        match self.peek() {
            Some(got) if got == c => {
                self.pos += c.len_utf8();
                Ok(())
            }
            got => Err(self
                .src
                .bad_at(self.pos, format!("expected `{c}` {what}, found {}", shown(got)))),
        }
    }

    /// `[N]` after the table's name.
    fn dimension(&mut self) -> Result<usize, ImportError> {
        self.expect('[', "for FluxelID's dimensions")?;
        let n = self.number("a dimension")?;
        self.expect(']', "closing a dimension")?;
        Ok(n)
    }

    fn skip_to(&mut self, c: char) -> Result<(), ImportError> {
        match self.text[self.pos..].find(c) {
            Some(i) => {
                self.pos += i + 1;
                Ok(())
            }
            None => Err(self.src.bad_at(self.pos, format!("FluxelID has no `{c}`"))),
        }
    }

    fn number(&mut self, what: &str) -> Result<usize, ImportError> {
        self.skip_space();
        let rest = &self.text[self.pos..];
        let len = rest
            .find(|c: char| c.is_whitespace() || matches!(c, ',' | '{' | '}' | '[' | ']' | ';'))
            .unwrap_or(rest.len());
        let word = &rest[..len];
        let value = parse_c_integer(word).filter(|v| *v <= MAX_OUTPUT).ok_or_else(|| {
            self.src
                .bad_at(self.pos, format!("{what} is `{word}`, not an integer 0..={MAX_OUTPUT}"))
        })?;
        self.pos += len;
        Ok(value)
    }

    /// `{ {a, b, …}, … }`: `w` lists of `h` outputs (a trailing comma allowed).
    fn braces(&mut self, w: usize, h: usize) -> Result<Vec<Vec<usize>>, ImportError> {
        self.expect('{', "opening FluxelID's initialiser")?;
        let mut table = Vec::new();
        while self.peek() != Some('}') {
            let x = table.len();
            self.expect('{', &format!("opening FluxelID[{x}]"))?;
            let mut column = Vec::new();
            while self.peek() != Some('}') {
                column.push(self.number(&format!("FluxelID[{x}][{}]", column.len()))?);
                self.comma()?;
            }
            self.expect('}', "")?;
            self.comma()?;
            if column.len() != h {
                return Err(self
                    .src
                    .bad_at(self.pos, format!("FluxelID[{x}] has {} entries, not {h}", column.len())));
            }
            table.push(column);
        }
        self.expect('}', "")?;
        if table.len() != w {
            return Err(self
                .src
                .bad_at(self.pos, format!("FluxelID has {} columns, not {w}", table.len())));
        }
        Ok(table)
    }

    fn comma(&mut self) -> Result<(), ImportError> {
        match self.peek() {
            Some(',') => {
                self.pos += 1;
                Ok(())
            }
            Some('}') => Ok(()),
            got => Err(self
                .src
                .bad_at(self.pos, format!("expected `,` or `}}`, found {}", shown(got)))),
        }
    }
}

fn shown(c: Option<char>) -> String {
    c.map_or("the end of the file".into(), |c| format!("`{c}`"))
}

/// A C integer literal: decimal, `0x` hex, `0b` binary or leading-zero octal, with an optional
/// `u`/`U` suffix.
fn parse_c_integer(word: &str) -> Option<usize> {
    let w = word.trim_end_matches(['u', 'U']);
    let lower = w.to_ascii_lowercase();
    if let Some(hex) = lower.strip_prefix("0x") {
        usize::from_str_radix(hex, 16).ok()
    } else if let Some(bin) = lower.strip_prefix("0b") {
        usize::from_str_radix(bin, 2).ok()
    } else if w.len() > 1 && w.starts_with('0') {
        usize::from_str_radix(&w[1..], 8).ok()
    } else {
        w.parse().ok()
    }
}

/// `text` with `//` and `/* */` comments replaced by spaces (newlines kept).
fn blank_comments(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    let mut chars = text.chars().peekable();
    while let Some(c) = chars.next() {
        match (c, chars.peek()) {
            ('/', Some('/')) => {
                while chars.peek().is_some_and(|&n| n != '\n') {
                    chars.next();
                }
            }
            ('/', Some('*')) => {
                chars.next();
                let mut prev = ' ';
                for n in chars.by_ref() {
                    out.push(if n == '\n' { '\n' } else { ' ' });
                    if prev == '*' && n == '/' {
                        break;
                    }
                    prev = n;
                }
            }
            _ => out.push(c),
        }
    }
    out
}

/// The 1-based line of byte `offset`.
fn line_of(text: &str, offset: usize) -> usize {
    text[..offset.min(text.len())].matches('\n').count() + 1
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn c_integers_and_comments_are_read_as_a_compiler_would() {
        assert_eq!(parse_c_integer("0x1F"), Some(31));
        assert_eq!(parse_c_integer("017"), Some(15));
        assert_eq!(parse_c_integer("0b101"), Some(5));
        assert_eq!(parse_c_integer("12u"), Some(12));
        assert_eq!(parse_c_integer("0"), Some(0));
        assert_eq!(parse_c_integer("1.5"), None);
        let code = blank_comments("a // x {\n/* {1,\n2} */ b");
        assert_eq!(code.lines().count(), 3);
        assert!(!code.contains('{') && code.contains('a') && code.contains('b'));
    }
}
