//! The console's side panel: the cursor's electrode (count, estimate, drive, what the view
//! shades there, the module or reservoir it belongs to), the droplets, the loaded assay, the
//! statistics and the grid's legend, each under its own rule so that all fit at 100×30.

use super::app::App;
use super::grid::{Palette, legend, module_at, scale_line, view_value};
use crate::engine::driver::{DriverStatus, StepState};
use crate::engine::telemetry::Snapshot;
use ratatui::Frame as TermFrame;
use ratatui::layout::{Constraint, Layout, Rect};
use ratatui::style::{Color, Style};
use ratatui::text::{Line, Span};
use ratatui::widgets::{Block, Borders, Paragraph, Sparkline, Wrap};

/// Most droplet lines shown before "… and N more".
const DROPLET_LINES: usize = 6;

/// Draws the side panel into `area`.
pub fn draw_side(f: &mut TermFrame, app: &App, s: &Snapshot, area: Rect) {
    if app.charts {
        return super::charts::draw_charts(f, app, s, area);
    }
    let pal = Palette::new(app.truecolor);
    let width = area.width as usize;
    let cursor = cursor_lines(app, s, pal);
    let drops = droplet_lines(s, matches!(app.mode, super::app::Mode::Replay(_)));
    let key = legend_lines(s, width);
    // Each section's rule and its lines as they wrap at the panel's width.
    let h = |lines: &[Line]| {
        let rows: usize = lines.iter().map(|l| l.width().max(1).div_ceil(width.max(1))).sum();
        Constraint::Length(1 + rows as u16)
    };
    let rows: Vec<Constraint> = match &s.driver {
        Some(_) => vec![
            h(&cursor),
            h(&drops),
            Constraint::Min(4),
            Constraint::Length(4),
            h(&key),
        ],
        None => vec![h(&cursor), Constraint::Min(2), Constraint::Length(5), h(&key)],
    };
    let areas = Layout::vertical(rows).split(area);
    section(f, " cursor ", cursor, areas[0]);
    section(f, " droplets ", drops, areas[1]);
    let rest = match &s.driver {
        Some(d) => {
            draw_assay(f, d, areas[2]);
            &areas[3..]
        }
        None => &areas[2..],
    };
    draw_stats(f, app, s, rest[0]);
    section(f, " legend ", key, rest[1]);
}

/// Lines under a titled rule.
fn section(f: &mut TermFrame, title: &str, lines: Vec<Line<'static>>, area: Rect) {
    let block = Block::default().borders(Borders::TOP).title(title.to_string());
    f.render_widget(Paragraph::new(lines).wrap(Wrap { trim: false }).block(block), area);
}

/// The cursor's electrode: where, its count and failures, its estimate (and true health in
/// the simulator), its drive, what it is part of, and the view's value there with the scale.
fn cursor_lines(app: &App, s: &Snapshot, pal: Palette) -> Vec<Line<'static>> {
    let c = app.cursor;
    let i = c.row * s.size.1 + c.col;
    if i >= s.counts.len() || s.missing[i] {
        return vec![Line::from(format!("{c}: no electrode"))];
    }
    let truth = s.truth.get(i).map_or(String::new(), |t| format!(" true {t:.2}"));
    let drive = if (s.voltages[i] - s.nominal_vpp).abs() > 1e-9 {
        format!("{} Vpp (lowered from {})", s.voltages[i], s.nominal_vpp)
    } else {
        format!("{} Vpp", s.voltages[i])
    };
    let part = if let Some(r) = s.reservoirs.iter().find(|r| r.2 == c) {
        format!("  port of reservoir {} ({})", r.0, r.1)
    } else if let Some(m) = module_at(s, c) {
        let kind = m.kind.map_or("task module", |k| k.name());
        format!("  in {} ({kind})", m.name)
    } else {
        String::new()
    };
    let mut lines = vec![Line::from(Span::styled(
        format!(
            "{c}  fired {}  failed {}  est. {:.2}{truth}  {drive}{part}",
            s.counts[i],
            s.failed.get(i).copied().unwrap_or(0),
            s.health[i]
        ),
        Style::default().fg(Color::Cyan),
    ))];
    let view = app.view;
    match (scale_line(view, s, pal), view_value(view, s, i)) {
        (Some(mut scale), Some(_)) => {
            let here = match view {
                super::app::View::Counts => format!("{}", s.counts[i]),
                super::app::View::Failures => format!("{}", s.failed.get(i).copied().unwrap_or(0)),
                super::app::View::Truth => format!("{:.2}", s.truth[i]),
                _ => format!("{:.2}", s.health[i]),
            };
            scale.spans.insert(0, Span::raw(format!("{}: ", view.name())));
            scale.spans.push(Span::raw(format!("  here {here}")));
            lines.push(scale);
        }
        _ if view == super::app::View::Truth => {
            lines.push(Line::from("true health: the sensor gives none (simulator only)"));
        }
        _ => lines.push(Line::from(format!("view {} (m: next view)", view.name()))),
    }
    lines
}

/// One line per droplet (at most [`DROPLET_LINES`]), or on an empty chip a hint (in a replay,
/// which has no keys that dispense, only that there is none).
fn droplet_lines(s: &Snapshot, replay: bool) -> Vec<Line<'static>> {
    if s.droplets.is_empty() {
        let hint = if replay {
            "none on the chip at this cycle"
        } else {
            "none on the chip: 'd' dispenses, 't' a random task"
        };
        return vec![Line::from(hint)];
    }
    let mut lines: Vec<Line> = s
        .droplets
        .iter()
        .take(DROPLET_LINES)
        .map(|d| match d.dest {
            Some(g) => Line::from(format!("#{} {} -> {} ({} cyc)", d.id, d.pos, g, d.cycles)),
            None => Line::from(format!("#{} {} idle", d.id, d.pos)),
        })
        .collect();
    if s.droplets.len() > DROPLET_LINES {
        lines.push(Line::from(format!("… and {} more", s.droplets.len() - DROPLET_LINES)));
    }
    lines
}

/// The legend's entries packed into lines of `width`.
fn legend_lines(s: &Snapshot, width: usize) -> Vec<Line<'static>> {
    let mut lines = Vec::new();
    let mut line = String::new();
    for (symbol, what) in legend(s) {
        let entry = format!("{symbol} {what}");
        if !line.is_empty() && line.chars().count() + 2 + entry.chars().count() > width {
            lines.push(Line::from(std::mem::take(&mut line)));
        }
        if !line.is_empty() {
            line.push_str("  ");
        }
        line.push_str(&entry);
    }
    if !line.is_empty() {
        lines.push(Line::from(line));
    }
    lines
}

/// The loaded assay: its steps with their states (a window round the first unfinished one)
/// and the summary.
pub(super) fn draw_assay(f: &mut TermFrame, d: &DriverStatus, area: Rect) {
    let rows = area.height.saturating_sub(2).max(1) as usize;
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
    let title = format!(" assay {} — A run, X abort ", d.title);
    f.render_widget(
        Paragraph::new(lines)
            .wrap(Wrap { trim: true })
            .block(Block::default().borders(Borders::TOP).title(title)),
        area,
    );
}

/// Moves, failures, refusals, stalls, tasks, the manual frame and learning, with a sparkline of
/// recent task cycles.
fn draw_stats(f: &mut TermFrame, app: &App, s: &Snapshot, area: Rect) {
    let st = &s.stats;
    let recent: Vec<u64> = st.recent_task_cycles.iter().rev().take(10).copied().collect();
    let mean = if recent.is_empty() {
        0.0
    } else {
        recent.iter().sum::<u64>() as f64 / recent.len() as f64
    };
    let block = Block::default().borders(Borders::TOP).title(" statistics ");
    let inner = block.inner(area);
    f.render_widget(block, area);
    let spark_h = u16::from(inner.height > 3);
    let [text, spark] = Layout::vertical([Constraint::Min(1), Constraint::Length(spark_h)]).areas(inner);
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
            "tasks {}  cycles/task (last 10) {:.1}  frame {} sel{repeats}  {}",
            st.tasks_completed,
            mean,
            app.manual.len(),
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

/// The online-learning summary: updates swapped in and the recent reward per episode.
fn learning_line(s: &Snapshot) -> String {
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
