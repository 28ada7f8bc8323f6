//! Drawing the console: reads the app state only, never changes it. The grid uses two terminal
//! columns per electrode when it fits, else half-block cells (two electrodes per character),
//! else a half-block window that follows the cursor.

use super::app::{App, KEYS, Mode, Prompt, View};
use super::layout::camera_layout;
use crate::chip::Coord;
use crate::engine::driver::{DriverStatus, StepState};
use crate::engine::telemetry::Snapshot;
use ratatui::Frame as TermFrame;
use ratatui::buffer::Buffer;
use ratatui::layout::{Constraint, Layout, Rect};
use ratatui::style::{Color, Modifier, Style};
use ratatui::text::{Line, Span};
use ratatui::widgets::{Block, Borders, Clear, Paragraph, Sparkline, Widget, Wrap};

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
    /// A module cell.
    pub module: Color,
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

/// Draws the whole console.
pub fn draw(f: &mut TermFrame, app: &App) {
    let area = f.area();
    let Some(snap) = app.snap.as_ref() else {
        f.render_widget(Paragraph::new("waiting for the engine…"), area);
        return;
    };
    // The log gives up lines (down to one) so that the whole grid fits when it can.
    let rows = snap.size.0 as u16;
    let grid_rows = if rows + 2 <= area.height.saturating_sub(8) {
        rows
    } else {
        rows.div_ceil(2)
    };
    let log_h = area.height.saturating_sub(2 + grid_rows + 2).clamp(2, 6);
    let [title, body, log, status] = Layout::vertical([
        Constraint::Length(1),
        Constraint::Min(6),
        Constraint::Length(log_h),
        Constraint::Length(1),
    ])
    .areas(area);
    f.render_widget(Paragraph::new(title_line(app, snap)), title);
    if let Mode::Camera(corner) = app.mode {
        return draw_camera_screen(f, app, snap, corner);
    }
    let grid_w = grid_width(snap, body);
    let [grid_area, side] = Layout::horizontal([Constraint::Length(grid_w), Constraint::Min(20)]).areas(body);
    let pal = Palette::new(app.truecolor);
    let block = Block::default()
        .borders(Borders::ALL)
        .title(format!(" {} {}x{} ", snap.chip, snap.size.0, snap.size.1));
    let inner = block.inner(grid_area);
    f.render_widget(block, grid_area);
    GridView { app, snap, pal }.render(inner, f.buffer_mut());
    draw_side(f, app, snap, side);
    draw_log(f, app, log);
    f.render_widget(Paragraph::new(status_line(app, snap)), status);
    if app.mode == Mode::Help {
        draw_help(f, area);
    }
}

/// The newest log lines that fit in `area`, under a " log " rule.
fn draw_log(f: &mut TermFrame, app: &App, area: Rect) {
    let block = Block::default().borders(Borders::TOP).title(" log ");
    let shown = block.inner(area).height as usize;
    let lines: Vec<Line> = app
        .log
        .iter()
        .rev()
        .take(shown)
        .rev()
        .map(|l| Line::from(l.as_str()))
        .collect();
    f.render_widget(Paragraph::new(lines).block(block), area);
}

/// The camera screen: the last frame with the registered grid, the corners numbered (the one
/// being moved highlighted), the log and the camera keys.
fn draw_camera_screen(f: &mut TermFrame, app: &App, s: &Snapshot, corner: usize) {
    let [_, pane, log, status] = camera_layout(f.area());
    let title = match &s.camera {
        Some(c) => format!(
            " camera {}x{}: corners {} ",
            c.resolution[0],
            c.resolution[1],
            c.corners.map(|p| format!("({:.0},{:.0})", p[0], p[1])).join(" ")
        ),
        None => " camera: none ".to_string(),
    };
    let block = Block::default().borders(Borders::ALL).title(title);
    let inner = block.inner(pane);
    f.render_widget(block, pane);
    // The picture asked for at the screen's size, else the corners alone.
    if let Some(view) = app.picture.as_ref().or(s.camera.as_ref()) {
        CameraPicture {
            view,
            corner,
            truecolor: app.truecolor,
        }
        .render(inner, f.buffer_mut());
    }
    draw_log(f, app, log);
    f.render_widget(Paragraph::new(status_line(app, s)), status);
}

/// The camera's thumbnail in half-block characters, with the four corners marked 1-4.
struct CameraPicture<'a> {
    view: &'a crate::board::CameraView,
    corner: usize,
    truecolor: bool,
}

impl CameraPicture<'_> {
    fn colour(&self, rgb: [u8; 3]) -> Color {
        if self.truecolor {
            Color::Rgb(rgb[0], rgb[1], rgb[2])
        } else {
            let level = |v: u8| (u16::from(v) * 6 / 256) as u8;
            Color::Indexed(16 + 36 * level(rgb[0]) + 6 * level(rgb[1]) + level(rgb[2]))
        }
    }
}

impl Widget for CameraPicture<'_> {
    fn render(self, area: Rect, buf: &mut Buffer) {
        let Some(t) = &self.view.thumbnail else {
            Paragraph::new("waiting for a camera frame…").render(area, buf);
            return;
        };
        let (w, h) = (
            (t.width as u16).min(area.width),
            (t.height.div_ceil(2) as u16).min(area.height),
        );
        let (x0, y0) = (area.x + (area.width - w) / 2, area.y + (area.height - h) / 2);
        for y in 0..h {
            for x in 0..w {
                let (top, bottom) = (
                    t.pixel(x.into(), 2 * u32::from(y)),
                    t.pixel(x.into(), 2 * u32::from(y) + 1),
                );
                if let Some(cell) = buf.cell_mut((x0 + x, y0 + y)) {
                    cell.set_char('▀').set_fg(self.colour(top)).set_bg(self.colour(bottom));
                }
            }
        }
        if w == 0 || h == 0 {
            return;
        }
        let scale = t.width as f64 / f64::from(self.view.resolution[0].max(1));
        for (i, p) in self.view.corners.iter().enumerate() {
            let cx = ((p[0] * scale).max(0.0) as u16).min(w.saturating_sub(1));
            let cy = ((p[1] * scale / 2.0).max(0.0) as u16).min(h.saturating_sub(1));
            let style = if i == self.corner {
                Style::default()
                    .fg(Color::Black)
                    .bg(Color::Yellow)
                    .add_modifier(Modifier::BOLD)
            } else {
                Style::default().fg(Color::White).bg(Color::Black)
            };
            if let Some(cell) = buf.cell_mut((x0 + cx, y0 + cy)) {
                cell.set_symbol(&(i + 1).to_string()).set_style(style);
            }
        }
    }
}

fn title_line(app: &App, s: &Snapshot) -> Line<'static> {
    let state = if s.running {
        Span::styled(" RUNNING ", Style::default().fg(Color::Black).bg(Color::Green))
    } else {
        Span::styled(" PAUSED ", Style::default().fg(Color::Black).bg(Color::Yellow))
    };
    Line::from(vec![
        Span::styled(
            " dmfb ",
            Style::default().add_modifier(Modifier::BOLD | Modifier::REVERSED),
        ),
        Span::raw(format!(
            " {} | {} | {} | cycle {} | {} ms ",
            s.chip, s.backend, s.router, s.stats.cycles, s.period_ms
        )),
        state,
        Span::raw(format!(" {}", app.view.name())),
    ])
}

fn status_line(app: &App, s: &Snapshot) -> Line<'static> {
    let text = match &app.mode {
        Mode::Normal | Mode::Help => format!(
            "({},{}) ?:help d:dispense r:route t:task a/f/F:frame v:volt spc:run s:step R:router x:ALL OFF q:quit",
            app.cursor.row, app.cursor.col
        ),
        Mode::PickReservoir => {
            let list: Vec<String> = s
                .reservoirs
                .iter()
                .enumerate()
                .map(|(i, (id, reagent, _))| format!("{}:{id} {reagent}", i + 1))
                .collect();
            format!("dispense from? {}  (Esc cancels)", list.join("  "))
        }
        Mode::RouteDest(id) => format!(
            "route droplet #{id}: move the cursor to the destination, Enter to go, Tab next droplet, Esc cancel"
        ),
        Mode::Typing(Prompt::Repeat, t) => format!(
            "fire the {}-electrode frame how many times? {t}_  (Enter, Esc)",
            app.manual.len()
        ),
        Mode::Typing(Prompt::Voltage(c), t) => format!(
            "drive voltage for {c} in Vpp (nominal {}): {t}_  (Enter, Esc)",
            s.nominal_vpp
        ),
        Mode::Replay(text) => text.clone(),
        Mode::Camera(i) => {
            let at = s.camera.as_ref().map_or(String::new(), |c| {
                let p = c.corners[(*i).min(3)];
                format!(" at ({:.1}, {:.1})", p[0], p[1])
            });
            format!(
                "camera corner {}{at}: 1-4/Tab corner, arrows/hjkl 1 px, HJKL 10 px, w write to profile, Esc back",
                i + 1
            )
        }
    };
    Line::from(Span::styled(text, Style::default().add_modifier(Modifier::REVERSED)))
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

fn grid_width(s: &Snapshot, body: Rect) -> u16 {
    let (rows, cols) = (s.size.0 as u16, s.size.1 as u16);
    let inner_h = body.height.saturating_sub(2);
    let want = if rows <= inner_h && cols * 2 + 2 <= body.width.saturating_sub(24) {
        cols * 2
    } else {
        cols
    };
    (want + 2).min(body.width.saturating_sub(24)).max(8)
}

struct GridView<'a> {
    app: &'a App,
    snap: &'a Snapshot,
    pal: Palette,
}

impl GridView<'_> {
    /// Background colour and two-character label of one electrode.
    fn cell(&self, c: Coord) -> (Color, Color, [char; 2], bool) {
        let s = self.snap;
        let cols = s.size.1;
        let i = c.row * cols + c.col;
        let p = &self.pal;
        if s.missing[i] {
            return (Color::Reset, Color::Reset, [' ', ' '], false);
        }
        let mut bg = match self.app.view {
            View::Live => p.electrode,
            View::Health => p.heat(s.health[i]),
            View::Truth => s.truth.get(i).map_or(p.electrode, |t| p.heat(*t)),
            View::Counts => {
                let max = s.counts.iter().copied().max().unwrap_or(0).max(1) as f64;
                p.heat(1.0 - s.counts[i] as f64 / max)
            }
            View::Failures => {
                let max = s.failed.iter().copied().max().unwrap_or(0).max(1) as f64;
                p.heat(1.0 - s.failed.get(i).copied().unwrap_or(0) as f64 / max)
            }
        };
        let mut fg = Color::Gray;
        let mut label = ['·', ' '];
        if s.blocked[i] {
            bg = p.module;
            label = ['▒', '▒'];
        }
        if (s.voltages[i] - s.nominal_vpp).abs() > 1e-9 {
            fg = p.lowered;
            label = ['v', ' '];
            if self.app.view == View::Live {
                bg = p.lowered;
                fg = Color::Black;
            }
        }
        if let Some((_, _, _)) = s.reservoirs.iter().find(|r| r.2 == c) {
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
            if self.app.view == View::Live {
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
            // With an assay loaded, a droplet shows its reagents' initials instead of its id.
            let mix = s
                .driver
                .as_ref()
                .and_then(|a| a.labels.iter().find(|(at, _)| *at == c))
                .map(|(_, m)| m.clone());
            let text = mix.unwrap_or_else(|| format!("{:>2}", d.id % 100));
            let mut ch = text.chars();
            label = [ch.next().unwrap_or(' '), ch.next().unwrap_or(' ')];
        }
        let cursor = self.app.cursor == c;
        (bg, fg, label, cursor)
    }
}

impl Widget for GridView<'_> {
    fn render(self, area: Rect, buf: &mut Buffer) {
        let (rows, cols) = self.snap.size;
        let scale = scale_for(self.snap, area.width, area.height);
        match scale {
            Scale::Wide => {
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
            Scale::Half => {
                // Pan: keep the cursor inside the visible window.
                let vis_cols = (area.width as usize).min(cols);
                let vis_rows = (area.height as usize * 2).min(rows);
                let c0 = self
                    .app
                    .cursor
                    .col
                    .saturating_sub(vis_cols.saturating_sub(1))
                    .min(cols - vis_cols);
                let r0 = (self.app.cursor.row.saturating_sub(vis_rows.saturating_sub(1)) & !1).min(rows - vis_rows);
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
    }
}

/// The loaded assay: its steps with their states (a window round the first unfinished one),
/// the summary and each droplet's reagent mix.
fn draw_assay(f: &mut TermFrame, d: &DriverStatus, area: Rect) {
    let rows = area.height.saturating_sub(4).max(1) as usize;
    let first = d
        .lines
        .iter()
        .position(|(st, _)| *st != StepState::Done)
        .unwrap_or(d.lines.len());
    let start = first.saturating_sub(rows / 3).min(d.lines.len().saturating_sub(rows));
    let mut lines: Vec<Line> = d.lines[start..]
        .iter()
        .take(rows)
        .map(|(state, label)| {
            let color = match state {
                StepState::Done => Color::Green,
                StepState::Running => Color::Yellow,
                StepState::Failed => Color::Red,
                StepState::Waiting => Color::Gray,
            };
            Line::from(vec![
                Span::styled(format!("{:<8}", state.name()), Style::default().fg(color)),
                Span::raw(label.clone()),
            ])
        })
        .collect();
    lines.push(Line::from(Span::styled(
        d.summary.clone(),
        Style::default().fg(Color::Cyan),
    )));
    let mixes: Vec<String> = d.labels.iter().map(|(c, m)| format!("{c} {m}")).collect();
    lines.push(Line::from(format!("droplets: {}", mixes.join("  "))));
    let title = format!(" assay {} — A run, X abort ", d.title);
    f.render_widget(
        Paragraph::new(lines)
            .wrap(Wrap { trim: true })
            .block(Block::default().borders(Borders::ALL).title(title)),
        area,
    );
}

fn draw_side(f: &mut TermFrame, app: &App, s: &Snapshot, area: Rect) {
    if app.charts {
        return super::charts::draw_charts(f, app, s, area);
    }
    let [drops, stats] = Layout::vertical([Constraint::Percentage(45), Constraint::Percentage(55)]).areas(area);
    if let Some(d) = &s.driver {
        let [assay, stats] = Layout::vertical([Constraint::Percentage(70), Constraint::Percentage(30)]).areas(area);
        draw_assay(f, d, assay);
        draw_stats(f, app, s, stats);
        return;
    }
    let mut lines: Vec<Line> = s
        .droplets
        .iter()
        .map(|d| match d.dest {
            Some(g) => Line::from(format!("#{} {} -> {} ({} cyc)", d.id, d.pos, g, d.cycles)),
            None => Line::from(format!("#{} {} idle", d.id, d.pos)),
        })
        .collect();
    if lines.is_empty() {
        lines.push(Line::from("no droplets: 'd' dispenses, 't' a random task"));
    }
    let i = app.cursor.row * s.size.1 + app.cursor.col;
    if i < s.counts.len() {
        let truth = s.truth.get(i).map_or(String::new(), |t| format!(" true {t:.2}"));
        lines.push(Line::from(Span::styled(
            format!(
                "cursor {}: n={} failed {} d^={:.2}{} {} Vpp",
                app.cursor,
                s.counts[i],
                s.failed.get(i).copied().unwrap_or(0),
                s.health[i],
                truth,
                s.voltages[i]
            ),
            Style::default().fg(Color::Cyan),
        )));
    }
    f.render_widget(
        Paragraph::new(lines)
            .wrap(Wrap { trim: true })
            .block(Block::default().borders(Borders::ALL).title(" droplets ")),
        drops,
    );
    draw_stats(f, app, s, stats);
}

/// Moves, failures, refusals, stalls, tasks, the manual frame and learning, with a sparkline of
/// recent task cycles.
fn draw_stats(f: &mut TermFrame, app: &App, s: &Snapshot, stats: Rect) {
    let st = &s.stats;
    let recent: Vec<u64> = st.recent_task_cycles.iter().rev().take(10).copied().collect();
    let mean = if recent.is_empty() {
        0.0
    } else {
        recent.iter().sum::<u64>() as f64 / recent.len() as f64
    };
    let block = Block::default().borders(Borders::ALL).title(" statistics ");
    let inner = block.inner(stats);
    f.render_widget(block, stats);
    let [text, spark] = Layout::vertical([Constraint::Min(3), Constraint::Length(1)]).areas(inner);
    let repeats = if s.repeats_left > 0 {
        format!("  manual x{} left", s.repeats_left)
    } else {
        String::new()
    };
    let info = vec![
        Line::from(format!(
            "moves {}  failed {}  refusals {}  stalls {}  given up {}",
            st.moves, st.failed_moves, st.refusals, st.stalls, st.abandoned
        )),
        Line::from(format!(
            "tasks {}  cycles/task (last 10) {:.1}",
            st.tasks_completed, mean
        )),
        Line::from(format!(
            "frame {} sel{}  {}",
            app.manual.len(),
            repeats,
            learning_line(s)
        )),
    ];
    f.render_widget(Paragraph::new(info).wrap(Wrap { trim: true }), text);
    let data: Vec<u64> = st
        .recent_task_cycles
        .iter()
        .rev()
        .take(spark.width as usize)
        .rev()
        .copied()
        .collect();
    f.render_widget(
        Sparkline::default().data(&data).style(Style::default().fg(Color::Cyan)),
        spark,
    );
}

fn draw_help(f: &mut TermFrame, area: Rect) {
    let h = (KEYS.len() as u16 + 2).min(area.height);
    let w = 78.min(area.width);
    let popup = Rect {
        x: area.x + (area.width - w) / 2,
        y: area.y + (area.height - h) / 2,
        width: w,
        height: h,
    };
    let lines: Vec<Line> = KEYS
        .iter()
        .map(|row| {
            Line::from(vec![
                Span::styled(
                    format!("{:<16}", row.keys),
                    Style::default().add_modifier(Modifier::BOLD),
                ),
                Span::raw(row.help),
            ])
        })
        .collect();
    f.render_widget(Clear, popup);
    f.render_widget(
        Paragraph::new(lines).block(Block::default().borders(Borders::ALL).title(" keys (any key closes) ")),
        popup,
    );
}

/// The online-learning summary: updates swapped in and the recent reward per episode.
fn learning_line(s: &crate::engine::telemetry::Snapshot) -> String {
    match s.learning {
        None => "learning: off".into(),
        Some(l) => format!(
            "learning: {} upd {} ep {} r/ep {:.2}{}",
            if l.enabled { "on" } else { "paused" },
            l.updates,
            l.episodes,
            l.recent_reward,
            if l.discarded > 0 {
                format!(" discarded {}", l.discarded)
            } else {
                String::new()
            }
        ),
    }
}
