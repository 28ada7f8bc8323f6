//! The chip's grid as the console draws it: each electrode's colour and two-character label
//! (droplets, destinations, reservoirs, modules by kind, lowered drives, the manual frame), the
//! palette that carries the meaning, and the legend and view scale that explain it.

use super::app::{App, View};
use crate::chip::Coord;
use crate::engine::telemetry::{ModuleView, Snapshot};
use crate::profile::ModuleKind;
use ratatui::buffer::Buffer;
use ratatui::layout::Rect;
use ratatui::style::{Color, Modifier, Style};
use ratatui::text::{Line, Span};
use ratatui::widgets::Widget;

/// The colours that carry meaning, in 24-bit or 16-colour form.
#[derive(Debug, Clone, Copy)]
pub struct Palette {
    /// A droplet.
    pub droplet: Color,
    /// A destination.
    pub dest: Color,
    /// An electrode energised this cycle.
    pub energised: Color,
    /// An electrode on lowered voltage.
    pub lowered: Color,
    /// An obstacle module's cell (routing never enters).
    pub module: Color,
    /// A cell of an assay area (mixer, detector, magnet, heater, storage).
    pub area: Color,
    /// A plain electrode.
    pub electrode: Color,
    /// A reservoir port.
    pub reservoir: Color,
    /// The cursor.
    pub cursor: Color,
    /// An electrode in the manual frame.
    pub manual: Color,
    truecolor: bool,
}

impl Palette {
    /// The palette for a terminal with or without true colour.
    pub fn new(truecolor: bool) -> Self {
        if truecolor {
            Self {
                droplet: Color::Rgb(40, 120, 255),
                dest: Color::Rgb(40, 200, 90),
                energised: Color::Rgb(250, 210, 40),
                lowered: Color::Rgb(210, 60, 220),
                module: Color::Rgb(90, 90, 90),
                area: Color::Rgb(80, 60, 125),
                electrode: Color::Rgb(45, 45, 50),
                reservoir: Color::Rgb(40, 200, 210),
                cursor: Color::Rgb(255, 255, 255),
                manual: Color::Rgb(255, 140, 0),
                truecolor,
            }
        } else {
            Self {
                droplet: Color::Blue,
                dest: Color::Green,
                energised: Color::Yellow,
                lowered: Color::Magenta,
                module: Color::Gray,
                area: Color::LightBlue,
                electrode: Color::DarkGray,
                reservoir: Color::Cyan,
                cursor: Color::White,
                manual: Color::LightRed,
                truecolor,
            }
        }
    }

    /// Heat colour for a value in [0, 1] (1 = healthy/cold, 0 = worn/hot).
    pub fn heat(&self, v: f64) -> Color {
        let v = v.clamp(0.0, 1.0);
        if self.truecolor {
            let r = (255.0 * (1.0 - v)) as u8;
            let g = (200.0 * v) as u8;
            Color::Rgb(r, g, 40)
        } else if v > 0.9 {
            Color::Green
        } else if v > 0.6 {
            Color::Yellow
        } else if v > 0.3 {
            Color::LightRed
        } else {
            Color::Red
        }
    }
}

/// A module's two-character label on the grid.
pub fn module_label(kind: Option<ModuleKind>) -> [char; 2] {
    match kind {
        None | Some(ModuleKind::Obstacle) => ['▒', '▒'],
        Some(ModuleKind::Mixer) => ['m', 'x'],
        Some(ModuleKind::Detector) => ['d', 't'],
        Some(ModuleKind::Magnet) => ['m', 'g'],
        Some(ModuleKind::Heater) => ['h', 't'],
        Some(ModuleKind::Storage) => ['s', 't'],
    }
}

/// The module covering `c`, if any.
pub fn module_at(s: &Snapshot, c: Coord) -> Option<&ModuleView> {
    s.modules.iter().find(|m| m.rect.contains(c))
}

/// What a view shades, on a 0..1 scale where 1 is cold (healthy, unused): the value at
/// electrode `i` and the value the scale's hot end stands for.
pub fn view_value(view: View, s: &Snapshot, i: usize) -> Option<(f64, f64)> {
    match view {
        View::Live => None,
        View::Health => Some((s.health[i], 0.0)),
        View::Truth => s.truth.get(i).map(|t| (*t, 0.0)),
        View::Counts => {
            let max = s.counts.iter().copied().max().unwrap_or(0).max(1) as f64;
            Some((1.0 - s.counts[i] as f64 / max, max))
        }
        View::Failures => {
            let max = s.failed.iter().copied().max().unwrap_or(0).max(1) as f64;
            Some((1.0 - s.failed.get(i).copied().unwrap_or(0) as f64 / max, max))
        }
    }
}

/// The view's scale as a line: its low end, the colours in order, its high end.
pub fn scale_line(view: View, s: &Snapshot, pal: Palette) -> Option<Line<'static>> {
    let (_, most) = view_value(view, s, 0)?;
    let (left, right, colours): (String, String, Vec<f64>) = match view {
        View::Counts => (
            "0".into(),
            format!("{most:.0} firings"),
            (0..=8).rev().map(eighth).collect(),
        ),
        View::Failures => (
            "0".into(),
            format!("{most:.0} failed"),
            (0..=8).rev().map(eighth).collect(),
        ),
        _ => ("worn 0".into(), "1 healthy".into(), (0..=8).map(eighth).collect()),
    };
    let mut spans = vec![Span::raw(format!("{left} "))];
    spans.extend(
        colours
            .into_iter()
            .map(|v| Span::styled("█", Style::default().fg(pal.heat(v)))),
    );
    spans.push(Span::raw(format!(" {right}")));
    Some(Line::from(spans))
}

fn eighth(k: u8) -> f64 {
    f64::from(k) / 8.0
}

/// The legend of what the grid shows, as short entries (symbol, meaning).
pub fn legend(s: &Snapshot) -> Vec<(String, String)> {
    let mut out = vec![("R".to_string(), "reservoir".to_string())];
    let mut seen = Vec::new();
    for m in &s.modules {
        let key = m.kind;
        if seen.contains(&key) {
            continue;
        }
        seen.push(key);
        let label: String = module_label(m.kind).iter().collect();
        let what = match m.kind {
            None => "task module".to_string(),
            Some(ModuleKind::Obstacle) => "obstacle".to_string(),
            Some(k) => {
                let names: Vec<&str> = s
                    .modules
                    .iter()
                    .filter(|o| o.kind == Some(k))
                    .map(|o| o.name.as_str())
                    .collect();
                if names.iter().all(|n| *n == k.name()) {
                    k.name().to_string()
                } else {
                    format!("{} ({})", k.name(), names.join(", "))
                }
            }
        };
        out.push((label, what));
    }
    out.extend([
        ("v".to_string(), "lowered drive".to_string()),
        ("*".to_string(), "manual frame".to_string()),
        ("<>".to_string(), "destination".to_string()),
    ]);
    out
}

/// How the grid is laid out in its area.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Scale {
    /// Two columns and one row per electrode.
    Wide,
    /// One column per electrode, two electrodes per row (▀).
    Half,
}

fn scale_for(s: &Snapshot, w: u16, h: u16) -> Scale {
    let (rows, cols) = (s.size.0 as u16, s.size.1 as u16);
    if cols * 2 <= w && rows <= h {
        Scale::Wide
    } else {
        Scale::Half
    }
}

/// The grid's width in `body`, its border included, leaving `side` columns for the panels.
pub fn grid_width(s: &Snapshot, body: Rect, side: u16) -> u16 {
    let (rows, cols) = (s.size.0 as u16, s.size.1 as u16);
    let inner_h = body.height.saturating_sub(2);
    let room = body.width.saturating_sub(side);
    let want = if rows <= inner_h && cols * 2 + 2 <= room {
        cols * 2
    } else {
        cols
    };
    (want + 2).min(room).max(8)
}

/// The grid widget.
pub struct GridView<'a> {
    /// The console's state (cursor, view, manual frame).
    pub app: &'a App,
    /// What the engine reported.
    pub snap: &'a Snapshot,
    /// The colours.
    pub pal: Palette,
}

impl GridView<'_> {
    /// The base colour of electrode `i` in the current view.
    fn shade(&self, i: usize) -> Color {
        view_value(self.app.view, self.snap, i).map_or(self.pal.electrode, |(v, _)| self.pal.heat(v))
    }

    /// Background, foreground, two-character label and whether the cursor is on it.
    fn cell(&self, c: Coord) -> (Color, Color, [char; 2], bool) {
        let s = self.snap;
        let i = c.row * s.size.1 + c.col;
        let p = &self.pal;
        if s.missing[i] {
            return (Color::Reset, Color::Reset, [' ', ' '], false);
        }
        let live = self.app.view == View::Live;
        let mut bg = self.shade(i);
        let mut fg = Color::Gray;
        let mut label = ['·', ' '];
        if let Some(m) = module_at(s, c) {
            label = module_label(m.kind);
            let area = !s.blocked[i] && m.kind.is_some_and(|k| k != ModuleKind::Obstacle);
            if live || s.blocked[i] {
                bg = if area { p.area } else { p.module };
                fg = Color::White;
            }
        } else if s.blocked[i] {
            bg = p.module;
            label = ['▒', '▒'];
        }
        if (s.voltages[i] - s.nominal_vpp).abs() > 1e-9 {
            fg = p.lowered;
            label = ['v', ' '];
            if live {
                bg = p.lowered;
                fg = Color::Black;
            }
        }
        if s.reservoirs.iter().any(|r| r.2 == c) {
            fg = p.reservoir;
            label = ['R', ' '];
        }
        if self.app.manual.contains(&c) {
            fg = p.manual;
            label = ['*', ' '];
        }
        if s.droplets.iter().any(|d| d.dest == Some(c)) {
            fg = p.dest;
            label = ['<', '>'];
            if live {
                bg = p.dest;
                fg = Color::Black;
            }
        }
        if s.energised.contains(&c) {
            bg = p.energised;
            fg = Color::Black;
        }
        if let Some(d) = s.droplets.iter().find(|d| d.pos == c) {
            bg = p.droplet;
            fg = Color::White;
            label = droplet_label(s, c, d.id);
        }
        (bg, fg, label, self.app.cursor == c)
    }
}

/// A droplet's label: its reagents' initials with an assay loaded, else its id.
fn droplet_label(s: &Snapshot, c: Coord, id: crate::chip::DropletId) -> [char; 2] {
    let mix = s
        .driver
        .as_ref()
        .and_then(|a| a.labels.iter().find(|(at, _)| *at == c))
        .map(|(_, m)| m.clone());
    let text = mix.unwrap_or_else(|| format!("{:>2}", id % 100));
    let mut ch = text.chars();
    [ch.next().unwrap_or(' '), ch.next().unwrap_or(' ')]
}

impl Widget for GridView<'_> {
    fn render(self, area: Rect, buf: &mut Buffer) {
        match scale_for(self.snap, area.width, area.height) {
            Scale::Wide => self.render_wide(area, buf),
            Scale::Half => self.render_half(area, buf),
        }
    }
}

impl GridView<'_> {
    fn render_wide(&self, area: Rect, buf: &mut Buffer) {
        let (rows, cols) = self.snap.size;
        for r in 0..rows {
            for c in 0..cols {
                let (bg, fg, label, cursor) = self.cell(Coord::new(r, c));
                let mut style = Style::default().bg(bg).fg(fg);
                if cursor {
                    style = style.add_modifier(Modifier::REVERSED | Modifier::BOLD);
                }
                for (k, ch) in label.iter().enumerate() {
                    let (x, y) = (area.x + (c * 2 + k) as u16, area.y + r as u16);
                    if let Some(cell) = buf.cell_mut((x, y)) {
                        cell.set_char(*ch).set_style(style);
                    }
                }
            }
        }
    }

    /// Two electrodes per character (▀), panned to keep the cursor inside the window.
    fn render_half(&self, area: Rect, buf: &mut Buffer) {
        let (rows, cols) = self.snap.size;
        let vis_cols = (area.width as usize).min(cols);
        let vis_rows = (area.height as usize * 2).min(rows);
        let cur = self.app.cursor;
        let c0 = cur.col.saturating_sub(vis_cols.saturating_sub(1)).min(cols - vis_cols);
        let r0 = (cur.row.saturating_sub(vis_rows.saturating_sub(1)) & !1).min(rows - vis_rows);
        for ty in 0..vis_rows.div_ceil(2) {
            for tx in 0..vis_cols {
                let col = c0 + tx;
                let top_r = r0 + ty * 2;
                let colour = |r: usize| -> Color {
                    if r >= rows {
                        return Color::Reset;
                    }
                    let (bg, _, _, cursor) = self.cell(Coord::new(r, col));
                    if cursor { self.pal.cursor } else { bg }
                };
                let (top, bottom) = (colour(top_r), colour(top_r + 1));
                if let Some(cell) = buf.cell_mut((area.x + tx as u16, area.y + ty as u16)) {
                    cell.set_char('▀').set_style(Style::default().fg(top).bg(bottom));
                }
            }
        }
    }
}
