//! Drawing the console: reads the app state only, never changes it. A header with the bench's
//! state, the grid beside the side panel, the log (wrapped, scrollable) and a key bar that
//! always keeps ALL OFF and quit on screen; below the smallest size, a message that says so.

use super::app::{App, KEYS, Mode, Prompt};
use super::grid::{GridView, grid_width};
use super::layout::{MIN_SIZE, camera_layout, too_small};
use crate::engine::bench_state::BenchState;
use crate::engine::telemetry::Snapshot;
use ratatui::Frame as TermFrame;
use ratatui::layout::{Constraint, Layout, Rect};
use ratatui::style::{Color, Modifier, Style};
use ratatui::text::{Line, Span};
use ratatui::widgets::{Block, Borders, Clear, Paragraph, Widget, Wrap};

pub use super::grid::Palette;

/// Columns the side panel keeps beside the grid.
const SIDE_MIN: u16 = 24;

/// Draws the whole console.
pub fn draw(f: &mut TermFrame, app: &App) {
    let area = f.area();
    if too_small(area) {
        return draw_too_small(f, area);
    }
    let Some(snap) = app.snap.as_ref() else {
        f.render_widget(Paragraph::new("waiting for the engine…"), area);
        return;
    };
    if let Mode::Camera(corner) = app.mode {
        return draw_camera_screen(f, app, snap, corner);
    }
    // The log gives up lines (down to three) so that the whole grid and the side panel fit
    // when they can.
    let rows = snap.size.0 as u16;
    let grid_rows = if rows + 2 <= area.height.saturating_sub(8) {
        rows
    } else {
        rows.div_ceil(2)
    };
    let side_rows = if snap.driver.is_some() { 20 } else { 14 };
    let log_h = area
        .height
        .saturating_sub(2 + (grid_rows + 2).max(side_rows))
        .clamp(3, 6);
    let [title, body, log, status] = Layout::vertical([
        Constraint::Length(1),
        Constraint::Min(6),
        Constraint::Length(log_h),
        Constraint::Length(1),
    ])
    .areas(area);
    f.render_widget(Paragraph::new(title_line(snap)), title);
    let grid_w = grid_width(snap, body, SIDE_MIN);
    let [grid_area, side] = Layout::horizontal([Constraint::Length(grid_w), Constraint::Min(SIDE_MIN)]).areas(body);
    let named = format!(" {} {}x{} ", snap.chip, snap.size.0, snap.size.1);
    let title = if named.chars().count() + 2 <= grid_w as usize {
        named
    } else {
        format!(" {}x{} ", snap.size.0, snap.size.1)
    };
    let block = Block::default().borders(Borders::ALL).title(title);
    let inner = block.inner(grid_area);
    f.render_widget(block, grid_area);
    let pal = Palette::new(app.truecolor);
    GridView { app, snap, pal }.render(inner, f.buffer_mut());
    super::side::draw_side(f, app, snap, side);
    draw_log(f, app, log);
    f.render_widget(Paragraph::new(key_bar(app, snap, status.width)), status);
    if app.mode == Mode::Help {
        draw_help(f, area);
    }
}

/// Below [`MIN_SIZE`]: what is wrong, and the two keys that still work.
fn draw_too_small(f: &mut TermFrame, area: Rect) {
    let text = format!(
        "terminal {}x{} is too small: the console needs {}x{}. x: ALL OFF  q: quit",
        area.width, area.height, MIN_SIZE.0, MIN_SIZE.1
    );
    f.render_widget(
        Paragraph::new(text)
            .wrap(Wrap { trim: true })
            .style(Style::default().add_modifier(Modifier::BOLD)),
        area,
    );
}

/// `text` broken into lines of at most `width` characters at spaces where it can be (a word
/// longer than a line is cut), continuation lines indented by two. A line that fits is kept
/// as it is.
pub fn wrap_text(text: &str, width: usize) -> Vec<String> {
    let width = width.max(8);
    if text.chars().count() <= width {
        return vec![text.to_string()];
    }
    let (mut out, mut line, mut used) = (Vec::new(), String::new(), 0);
    for word in text.split_whitespace() {
        let mut rest: Vec<char> = word.chars().collect();
        while !rest.is_empty() {
            let fresh = line.trim().is_empty();
            let need = rest.len() + usize::from(!fresh);
            if used + need <= width {
                if !fresh {
                    line.push(' ');
                }
                used += need;
                line.extend(rest.drain(..));
            } else if !fresh {
                out.push(std::mem::replace(&mut line, "  ".into()));
                used = 2;
            } else {
                let room = width - used;
                line.extend(rest.drain(..room.min(rest.len())));
                out.push(std::mem::replace(&mut line, "  ".into()));
                used = 2;
            }
        }
    }
    if !line.trim().is_empty() {
        out.push(line);
    }
    out
}

/// The log lines that fit in `area`, wrapped, ending `app.log_scroll` entries above the newest.
fn draw_log(f: &mut TermFrame, app: &App, area: Rect) {
    let title = if matches!(app.mode, Mode::Replay(_)) {
        // In a replay PgUp and PgDn seek; the log shows the cycles before the current one.
        " log ".to_string()
    } else if app.log_scroll > 0 {
        format!(" log: {} newer below (PgDn, End) ", app.log_scroll)
    } else {
        " log (PgUp: older) ".to_string()
    };
    let block = Block::default().borders(Borders::TOP).title(title);
    let inner = block.inner(area);
    let (shown, width) = (inner.height as usize, inner.width as usize);
    let end = app.log.len().saturating_sub(app.log_scroll);
    let mut lines: Vec<String> = Vec::new();
    for entry in app.log.iter().take(end).rev() {
        if lines.len() >= shown {
            break;
        }
        let mut wrapped = wrap_text(entry, width);
        wrapped.reverse();
        lines.extend(wrapped);
    }
    lines.truncate(shown);
    lines.reverse();
    let lines: Vec<Line> = lines.into_iter().map(Line::from).collect();
    f.render_widget(Paragraph::new(lines).block(block), area);
}

/// The camera screen: the last frame with the registered grid, the corners numbered (the one
/// being moved highlighted), the assay beside it when one is loaded, the log and the keys.
fn draw_camera_screen(f: &mut TermFrame, app: &App, s: &Snapshot, corner: usize) {
    let [title, pane, side, log, status] = camera_layout(f.area(), s.driver.is_some());
    f.render_widget(Paragraph::new(title_line(s)), title);
    let name = match &s.camera {
        Some(c) => format!(
            " camera {}x{}: corners {} ",
            c.resolution[0],
            c.resolution[1],
            c.corners.map(|p| format!("({:.0},{:.0})", p[0], p[1])).join(" ")
        ),
        None => " camera: none ".to_string(),
    };
    let block = Block::default().borders(Borders::ALL).title(name);
    let inner = block.inner(pane);
    f.render_widget(block, pane);
    // The picture asked for at the screen's size, else the corners alone.
    if let Some(view) = app.picture.as_ref().or(s.camera.as_ref()) {
        super::camera::CameraPicture {
            view,
            corner,
            truecolor: app.truecolor,
        }
        .render(inner, f.buffer_mut());
    }
    if let Some(d) = &s.driver {
        super::side::draw_assay(f, d, side);
    }
    draw_log(f, app, log);
    f.render_widget(Paragraph::new(key_bar(app, s, status.width)), status);
}

/// The header: the chip, the board, the router, the cycle, the period and the bench's state.
fn title_line(s: &Snapshot) -> Line<'static> {
    let colour = match s.state {
        BenchState::Idle => Color::Gray,
        BenchState::Running | BenchState::AssayRunning => Color::Green,
        BenchState::Paused => Color::Yellow,
        BenchState::AssayDone => Color::Cyan,
        BenchState::AssayFailed | BenchState::Aborted | BenchState::AllOff => Color::Red,
    };
    let state = Span::styled(
        format!(" {} ", s.state.label()),
        Style::default().fg(Color::Black).bg(colour),
    );
    Line::from(vec![
        Span::styled(
            " dmfb ",
            Style::default().add_modifier(Modifier::BOLD | Modifier::REVERSED),
        ),
        state,
        Span::raw(format!(
            " {} | {} | {} | cycle {} | {} ms",
            s.chip, s.backend, s.router, s.stats.cycles, s.period_ms
        )),
    ])
}

/// The key bar: what the mode asks or offers on the left, ALL OFF and quit always on the
/// right (the left side is cut to make room).
fn key_bar(app: &App, s: &Snapshot, width: u16) -> Line<'static> {
    let (left, right) = match &app.mode {
        Mode::Normal | Mode::Help => (normal_keys(s, width), "x:ALL OFF q:quit"),
        Mode::Replay(text) => (text.clone(), "q:quit"),
        other => (mode_prompt(app, s, other), "x:ALL OFF ^C:quit"),
    };
    let width = width as usize;
    let room = width.saturating_sub(right.len() + 1);
    let mut left: String = left.chars().take(room).collect();
    if left.chars().count() == room && room > 0 {
        left.pop();
        left.push('…');
    }
    let pad = width.saturating_sub(left.chars().count() + right.len());
    let bar = Style::default().add_modifier(Modifier::REVERSED);
    Line::from(vec![
        Span::styled(format!("{left}{}", " ".repeat(pad)), bar),
        Span::styled(right.to_string(), bar.add_modifier(Modifier::BOLD).fg(Color::Red)),
    ])
}

/// Normal mode's keys, as many as fit in `width` beside the stop and quit keys, most used first.
fn normal_keys(s: &Snapshot, width: u16) -> String {
    let assay = s.driver.is_some();
    let keys: &[&str] = &[
        "?:help",
        if assay { "A:assay X:abort" } else { "" },
        "d:dispense",
        "r:route",
        "t:task",
        "spc:run",
        "s:step",
        "a/f/F:frame",
        "v:volt",
        "m:view",
        "R:router",
        "PgUp:log",
    ];
    let room = (width as usize).saturating_sub("x:ALL OFF q:quit".len() + 2);
    let mut text = String::new();
    for k in keys.iter().filter(|k| !k.is_empty()) {
        if text.len() + 1 + k.len() > room {
            break;
        }
        text.push(' ');
        text.push_str(k);
    }
    text
}

/// What a mode other than normal asks of the operator.
fn mode_prompt(app: &App, s: &Snapshot, mode: &Mode) -> String {
    match mode {
        Mode::PickReservoir => {
            let list: Vec<String> = s
                .reservoirs
                .iter()
                .enumerate()
                .map(|(i, (id, reagent, _))| format!("{}:{id} {reagent}", i + 1))
                .collect();
            format!("dispense from? {}  (Esc cancels)", list.join("  "))
        }
        Mode::RouteDest(id) => {
            format!("route droplet #{id}: cursor to the destination, Enter go, Tab next droplet, Esc cancel")
        }
        Mode::Typing(Prompt::Repeat, t) => format!(
            "fire the {}-electrode frame how many times? {t}_  (Enter, Esc)",
            app.manual.len()
        ),
        Mode::Typing(Prompt::Voltage(c), t) => format!(
            "drive voltage for {c} in Vpp (nominal {}): {t}_  (Enter, Esc)",
            s.nominal_vpp
        ),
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
        Mode::Normal | Mode::Help | Mode::Replay(_) => String::new(),
    }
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
