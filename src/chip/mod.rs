//! Chip domain types: electrode coordinates, the electrode grid, directions and actuation frames.

pub mod joint;
pub mod paths;
pub mod rules;

use serde::{Deserialize, Serialize};
use std::fmt;

/// An electrode position: `row` counts down from the top edge, `col` right from the left edge.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct Coord {
    /// Row index, 0 at the top.
    pub row: usize,
    /// Column index, 0 at the left.
    pub col: usize,
}

impl Coord {
    /// A coordinate from a row and a column.
    pub const fn new(row: usize, col: usize) -> Self {
        Self { row, col }
    }

    /// The neighbour one electrode away in `dir`, or `None` when it would fall off the top/left.
    pub fn step(self, dir: Dir) -> Option<Coord> {
        let (dr, dc) = dir.delta();
        let row = self.row.checked_add_signed(dr)?;
        let col = self.col.checked_add_signed(dc)?;
        Some(Coord { row, col })
    }

    /// Manhattan distance between two electrodes.
    pub fn manhattan(self, other: Coord) -> usize {
        self.row.abs_diff(other.row) + self.col.abs_diff(other.col)
    }

    /// Chebyshev distance (the larger of the row and column gaps).
    pub fn chebyshev(self, other: Coord) -> usize {
        self.row.abs_diff(other.row).max(self.col.abs_diff(other.col))
    }

    /// The direction that leads from `self` to the 4-neighbour `to`, if `to` is one.
    pub fn dir_to(self, to: Coord) -> Option<Dir> {
        Dir::ALL.into_iter().find(|d| self.step(*d) == Some(to))
    }
}

impl fmt::Display for Coord {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "({},{})", self.row, self.col)
    }
}

/// Why a `ROW,COL` text is not a coordinate.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum CoordParseError {
    /// No comma between row and column.
    #[error("'{0}' is not ROW,COL")]
    Shape(String),
    /// The row is not a number.
    #[error("'{text}': row '{row}' is not a number")]
    Row {
        /// The whole text.
        text: String,
        /// The row part.
        row: String,
    },
    /// The column is not a number.
    #[error("'{text}': column '{col}' is not a number")]
    Col {
        /// The whole text.
        text: String,
        /// The column part.
        col: String,
    },
}

impl std::str::FromStr for Coord {
    type Err = CoordParseError;

    /// Parses `ROW,COL` (spaces around either number are allowed).
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let (r, c) = s.split_once(',').ok_or_else(|| CoordParseError::Shape(s.into()))?;
        let row = r.trim().parse().map_err(|_| CoordParseError::Row {
            text: s.into(),
            row: r.into(),
        })?;
        let col = c.trim().parse().map_err(|_| CoordParseError::Col {
            text: s.into(),
            col: c.into(),
        })?;
        Ok(Coord::new(row, col))
    }
}

/// One of the four directions a droplet can move in a cycle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Dir {
    /// Up (row − 1).
    N,
    /// Down (row + 1).
    S,
    /// Right (col + 1).
    E,
    /// Left (col − 1).
    W,
}

impl Dir {
    /// The four directions in the action order of the RL policy (N, S, E, W).
    pub const ALL: [Dir; 4] = [Dir::N, Dir::S, Dir::E, Dir::W];

    /// (row delta, column delta).
    pub const fn delta(self) -> (isize, isize) {
        match self {
            Dir::N => (-1, 0),
            Dir::S => (1, 0),
            Dir::E => (0, 1),
            Dir::W => (0, -1),
        }
    }

    /// The action index of this direction (position in [`Dir::ALL`]).
    pub const fn index(self) -> usize {
        match self {
            Dir::N => 0,
            Dir::S => 1,
            Dir::E => 2,
            Dir::W => 3,
        }
    }
}

/// A rectangular electrode region, such as a module (mixer, detector) that routing must avoid.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Rect {
    /// Top-left electrode.
    pub origin: Coord,
    /// Height in rows.
    pub rows: usize,
    /// Width in columns.
    pub cols: usize,
}

impl Rect {
    /// Whether `c` lies inside the rectangle.
    pub fn contains(&self, c: Coord) -> bool {
        c.row >= self.origin.row
            && c.row < self.origin.row + self.rows
            && c.col >= self.origin.col
            && c.col < self.origin.col + self.cols
    }

    /// Every electrode in the rectangle, row by row.
    pub fn cells(&self) -> impl Iterator<Item = Coord> + '_ {
        (self.origin.row..self.origin.row + self.rows)
            .flat_map(move |r| (self.origin.col..self.origin.col + self.cols).map(move |c| Coord::new(r, c)))
    }
}

/// The electrode array: its size and the electrodes that are absent from the layout.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Grid {
    rows: usize,
    cols: usize,
    missing: Vec<bool>,
}

impl Grid {
    /// A full `rows` × `cols` array with every electrode present.
    pub fn new(rows: usize, cols: usize) -> Self {
        Self {
            rows,
            cols,
            missing: vec![false; rows * cols],
        }
    }

    /// A `rows` × `cols` array with the listed electrodes absent. Out-of-range entries are ignored
    /// (profiles validate them before this is called).
    pub fn with_missing(rows: usize, cols: usize, missing: &[Coord]) -> Self {
        let mut g = Self::new(rows, cols);
        for &m in missing {
            if g.in_bounds(m) {
                let i = g.index(m);
                g.missing[i] = true;
            }
        }
        g
    }

    /// Number of rows.
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// Number of columns.
    pub fn cols(&self) -> usize {
        self.cols
    }

    /// Number of cells (rows × cols), present or not.
    pub fn len(&self) -> usize {
        self.rows * self.cols
    }

    /// Whether the grid has no cells at all.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Whether `c` lies within the array bounds.
    pub fn in_bounds(&self, c: Coord) -> bool {
        c.row < self.rows && c.col < self.cols
    }

    /// Whether `c` is an electrode that exists (in bounds and not missing).
    pub fn is_electrode(&self, c: Coord) -> bool {
        self.in_bounds(c) && !self.missing[self.index(c)]
    }

    /// Row-major index of an in-bounds coordinate.
    pub fn index(&self, c: Coord) -> usize {
        c.row * self.cols + c.col
    }

    /// The coordinate of a row-major index.
    pub fn coord(&self, i: usize) -> Coord {
        Coord::new(i / self.cols, i % self.cols)
    }

    /// The in-bounds 4-neighbours of `c` that are electrodes, with the direction to each.
    pub fn neighbours(&self, c: Coord) -> impl Iterator<Item = (Dir, Coord)> + '_ {
        Dir::ALL
            .into_iter()
            .filter_map(move |d| c.step(d).filter(|n| self.is_electrode(*n)).map(|n| (d, n)))
    }

    /// Every coordinate of the array, row by row.
    pub fn coords(&self) -> impl Iterator<Item = Coord> + '_ {
        (0..self.len()).map(|i| self.coord(i))
    }

    /// Row-major mask of missing electrodes.
    pub fn missing_mask(&self) -> &[bool] {
        &self.missing
    }
}

/// Identifier of a droplet on the chip, stable for the droplet's life.
pub type DropletId = u32;

/// One actuation frame: the electrodes (and reservoir relays) energised for one cycle.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Frame {
    /// Energised array electrodes, sorted and without duplicates once normalised.
    pub electrodes: Vec<Coord>,
    /// Indices (into the profile's reservoir list) of energised reservoir relays.
    pub reservoirs: Vec<usize>,
}

impl Frame {
    /// An empty frame (everything off).
    pub fn empty() -> Self {
        Self::default()
    }

    /// A frame energising the given electrodes.
    pub fn of(electrodes: impl IntoIterator<Item = Coord>) -> Self {
        let mut f = Self {
            electrodes: electrodes.into_iter().collect(),
            reservoirs: Vec::new(),
        };
        f.electrodes.sort();
        f
    }

    /// Whether nothing is energised.
    pub fn is_empty(&self) -> bool {
        self.electrodes.is_empty() && self.reservoirs.is_empty()
    }

    /// Whether electrode `c` is energised in this frame.
    pub fn contains(&self, c: Coord) -> bool {
        self.electrodes.contains(&c)
    }
}
