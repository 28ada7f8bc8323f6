//! The SVG geometry a device file's electrodes need: the points of a path, polygon or rect
//! (curves by their end points, enough for a bounding box) and the enclosing transforms.

use roxmltree::Node;

/// What is wrong with an SVG attribute, in words.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{0}")]
pub(crate) struct SvgError(pub(crate) String);

impl From<String> for SvgError {
    fn from(reason: String) -> Self {
        Self(reason)
    }
}

/// An axis-aligned bounding box.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Box2 {
    min: [f64; 2],
    max: [f64; 2],
}

impl Box2 {
    /// The box around `points` (none when there are no points or one is not finite).
    pub(super) fn around(points: impl Iterator<Item = [f64; 2]>) -> Option<Self> {
        let mut b: Option<Box2> = None;
        for p in points {
            if !p.iter().all(|v| v.is_finite()) {
                return None;
            }
            let e = b.get_or_insert(Box2 { min: p, max: p });
            e.min = [e.min[0].min(p[0]), e.min[1].min(p[1])];
            e.max = [e.max[0].max(p[0]), e.max[1].max(p[1])];
        }
        b
    }

    /// Width and height.
    pub(super) fn size(&self) -> [f64; 2] {
        [self.max[0] - self.min[0], self.max[1] - self.min[1]]
    }

    /// The centre.
    pub(super) fn centre(&self) -> [f64; 2] {
        [(self.min[0] + self.max[0]) / 2.0, (self.min[1] + self.max[1]) / 2.0]
    }
}

/// An SVG transform `matrix(a b c d e f)`: (x, y) → (a·x + c·y + e, b·x + d·y + f).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Affine([f64; 6]);

impl Affine {
    const IDENTITY: Affine = Affine([1.0, 0.0, 0.0, 1.0, 0.0, 0.0]);

    /// `self` after `inner` (inner applied first).
    fn then_outer(inner: Affine, outer: Affine) -> Affine {
        let [a, b, c, d, e, f] = outer.0;
        let [p, q, r, s, t, u] = inner.0;
        Affine([
            a * p + c * q,
            b * p + d * q,
            a * r + c * s,
            b * r + d * s,
            a * t + c * u + e,
            b * t + d * u + f,
        ])
    }

    /// The point mapped.
    pub(super) fn apply(&self, [x, y]: [f64; 2]) -> [f64; 2] {
        let [a, b, c, d, e, f] = self.0;
        [a * x + c * y + e, b * x + d * y + f]
    }

    /// The transform from `node`'s coordinates to the document's (its own `transform` and
    /// every ancestor's).
    pub(super) fn of_ancestors(node: Node) -> Result<Affine, SvgError> {
        let mut total = Affine::IDENTITY;
        for n in node.ancestors().filter(|n| n.is_element()) {
            if let Some(t) = n.attribute("transform") {
                total = Affine::then_outer(total, parse_transform(t)?);
            }
        }
        Ok(total)
    }
}

/// A `transform` attribute: a list of translate, scale, rotate and matrix (applied right to left).
fn parse_transform(text: &str) -> Result<Affine, SvgError> {
    let mut total = Affine::IDENTITY;
    let mut rest = text.trim();
    while !rest.is_empty() {
        let open = rest
            .find('(')
            .ok_or_else(|| format!("transform `{text}` is not a list of functions"))?;
        let close = rest
            .find(')')
            .filter(|c| *c > open)
            .ok_or_else(|| format!("transform `{text}` has an unclosed `(`"))?;
        let name = rest[..open].trim().trim_start_matches(',').trim();
        let args = numbers(&rest[open + 1..close])?;
        total = Affine::then_outer(
            function(name, &args).ok_or_else(|| {
                format!(
                    "transform `{name}({})` is not supported (translate, scale, rotate, matrix)",
                    &rest[open + 1..close]
                )
            })?,
            total,
        );
        rest = rest[close + 1..].trim_start_matches([',', ' ', '\t', '\n', '\r']);
    }
    Ok(total)
}

/// One transform function, when its name and argument count are known.
fn function(name: &str, a: &[f64]) -> Option<Affine> {
    Some(match (name, a.len()) {
        ("matrix", 6) => Affine([a[0], a[1], a[2], a[3], a[4], a[5]]),
        ("translate", 1) => Affine([1.0, 0.0, 0.0, 1.0, a[0], 0.0]),
        ("translate", 2) => Affine([1.0, 0.0, 0.0, 1.0, a[0], a[1]]),
        ("scale", 1) => Affine([a[0], 0.0, 0.0, a[0], 0.0, 0.0]),
        ("scale", 2) => Affine([a[0], 0.0, 0.0, a[1], 0.0, 0.0]),
        ("rotate", 1) => rotation(a[0]),
        ("rotate", 3) => {
            let to = Affine([1.0, 0.0, 0.0, 1.0, a[1], a[2]]);
            let back = Affine([1.0, 0.0, 0.0, 1.0, -a[1], -a[2]]);
            Affine::then_outer(Affine::then_outer(back, rotation(a[0])), to)
        }
        _ => return None,
    })
}

fn rotation(degrees: f64) -> Affine {
    let (s, c) = degrees.to_radians().sin_cos();
    Affine([c, s, -s, c, 0.0, 0.0])
}

/// The numbers of a list (commas or white space between, signs and exponents as SVG writes them).
fn numbers(text: &str) -> Result<Vec<f64>, SvgError> {
    let mut out = Vec::new();
    let mut s = Lexer::new(text);
    while s.skip_separators() {
        out.push(s.number().ok_or_else(|| format!("`{text}` is not a list of numbers"))?);
    }
    Ok(out)
}

/// `points` of a polygon: pairs of numbers.
pub(super) fn point_list(text: &str) -> Result<Vec<[f64; 2]>, SvgError> {
    let v = numbers(text)?;
    if v.len() % 2 == 1 {
        return Err(format!("points `{text}` has an odd count of numbers").into());
    }
    Ok(v.chunks(2).map(|p| [p[0], p[1]]).collect())
}

/// A rect's four corners.
pub(super) fn rect_points(node: Node) -> Result<Vec<[f64; 2]>, SvgError> {
    let get = |k: &str| -> Result<f64, SvgError> {
        let v = node.attribute(k).unwrap_or("0").trim();
        let num = v.strip_suffix("px").unwrap_or(v);
        num.parse::<f64>().map_err(|_| {
            SvgError(format!(
                "rect {k}=`{v}` is not a number (units other than px are not read)"
            ))
        })
    };
    let (x, y, w, h) = (get("x")?, get("y")?, get("width")?, get("height")?);
    Ok(vec![[x, y], [x + w, y], [x + w, y + h], [x, y + h]])
}

/// The end points of every segment of path data `d` (a curve's control points left out).
pub(super) fn path_points(d: &str) -> Result<Vec<[f64; 2]>, SvgError> {
    let mut lex = Lexer::new(d);
    let mut pen = Pen::default();
    let mut command = None;
    while lex.skip_separators() {
        if let Some(c) = lex.command() {
            command = Some(c);
            if c.eq_ignore_ascii_case(&'z') {
                pen.close();
                continue;
            }
        }
        let c = command.ok_or_else(|| format!("path `{}` does not start with a command", short(d)))?;
        let argc = arguments(c).ok_or_else(|| format!("path command `{c}` is not SVG"))?;
        let args: Vec<f64> = (0..argc)
            .map(|_| lex.skip_separators().then(|| lex.number()).flatten())
            .collect::<Option<_>>()
            .ok_or_else(|| format!("path command `{c}` in `{}` needs {argc} numbers", short(d)))?;
        pen.segment(c, &args);
        if c == 'M' || c == 'm' {
            command = Some(if c == 'M' { 'L' } else { 'l' });
        }
    }
    Ok(pen.points)
}

fn short(d: &str) -> String {
    d.chars().take(40).collect::<String>() + if d.chars().count() > 40 { "…" } else { "" }
}

/// How many numbers one segment of a command takes.
fn arguments(c: char) -> Option<usize> {
    Some(match c.to_ascii_lowercase() {
        'm' | 'l' | 't' => 2,
        'h' | 'v' => 1,
        'c' => 6,
        's' | 'q' => 4,
        'a' => 7,
        _ => return None,
    })
}

/// The current point of a path as its segments are drawn.
#[derive(Debug, Default)]
struct Pen {
    at: [f64; 2],
    start: [f64; 2],
    points: Vec<[f64; 2]>,
}

impl Pen {
    fn segment(&mut self, c: char, a: &[f64]) {
        let rel = c.is_ascii_lowercase();
        let base = if rel { self.at } else { [0.0, 0.0] };
        let end = match c.to_ascii_lowercase() {
            'h' => [base[0] + a[0], self.at[1]],
            'v' => [self.at[0], base[1] + a[0]],
            _ => {
                let n = a.len();
                [base[0] + a[n - 2], base[1] + a[n - 1]]
            }
        };
        if c.eq_ignore_ascii_case(&'m') {
            self.start = end;
        }
        self.at = end;
        self.points.push(end);
    }

    fn close(&mut self) {
        self.at = self.start;
    }
}

/// A cursor over path or list text.
struct Lexer<'a> {
    s: &'a [u8],
    i: usize,
}

impl<'a> Lexer<'a> {
    fn new(text: &'a str) -> Self {
        Lexer {
            s: text.as_bytes(),
            i: 0,
        }
    }

    /// Skips white space and commas; whether anything is left.
    fn skip_separators(&mut self) -> bool {
        while self.i < self.s.len() && (self.s[self.i].is_ascii_whitespace() || self.s[self.i] == b',') {
            self.i += 1;
        }
        self.i < self.s.len()
    }

    fn command(&mut self) -> Option<char> {
        let c = *self.s.get(self.i)?;
        (c.is_ascii_alphabetic() && c != b'e' && c != b'E').then(|| {
            self.i += 1;
            c as char
        })
    }

    /// A number: sign, digits, a point and digits, an exponent.
    fn number(&mut self) -> Option<f64> {
        let start = self.i;
        let digits = |l: &mut Self| {
            let from = l.i;
            while l.i < l.s.len() && l.s[l.i].is_ascii_digit() {
                l.i += 1;
            }
            l.i > from
        };
        if matches!(self.s.get(self.i), Some(b'+' | b'-')) {
            self.i += 1;
        }
        let whole = digits(self);
        let frac = self.s.get(self.i) == Some(&b'.') && {
            self.i += 1;
            digits(self)
        };
        if !whole && !frac {
            self.i = start;
            return None;
        }
        if matches!(self.s.get(self.i), Some(b'e' | b'E')) {
            let mark = self.i;
            self.i += 1;
            if matches!(self.s.get(self.i), Some(b'+' | b'-')) {
                self.i += 1;
            }
            if !digits(self) {
                self.i = mark;
            }
        }
        std::str::from_utf8(&self.s[start..self.i]).ok()?.parse().ok()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paths_with_relative_and_compact_numbers_give_their_corners() {
        let p = path_points("m 10,20 h 5 v 5 h-5 z M0 0L1-1.5e1 .5.5").expect("path");
        assert_eq!(p[..4], [[10.0, 20.0], [15.0, 20.0], [15.0, 25.0], [10.0, 25.0]]);
        assert_eq!(p[4..], [[0.0, 0.0], [1.0, -15.0], [0.5, 0.5]]);
        let c = path_points("M 0 0 c 1 1 2 2 3 3 a 1 1 0 0 1 2 0").expect("curves");
        assert_eq!(c, vec![[0.0, 0.0], [3.0, 3.0], [5.0, 3.0]]);
        assert!(path_points("10 10").is_err() && path_points("M 1").is_err() && path_points("M 1 1 X 2").is_err());
    }

    #[test]
    fn transforms_compose_right_to_left() {
        let t = parse_transform("translate(10, 0) scale(2)").expect("t");
        assert_eq!(t.apply([1.0, 1.0]), [12.0, 2.0]);
        let r = parse_transform("rotate(90 1 1)").expect("r");
        let p = r.apply([2.0, 1.0]);
        assert!((p[0] - 1.0).abs() < 1e-9 && (p[1] - 2.0).abs() < 1e-9, "{p:?}");
        assert!(parse_transform("skewX(3)").is_err() && parse_transform("translate(1").is_err());
    }
}
