//! The console's charts (key `C`, in the side panel): cycles per task over the chip's life
//! (earlier runs from the store, then this run), the learning router's reward per episode, and
//! the health estimate of the cursor electrode against its count.

use super::app::App;
use crate::engine::telemetry::Snapshot;
use ratatui::Frame as TermFrame;
use ratatui::layout::{Constraint, Layout, Rect};
use ratatui::style::{Color, Style};
use ratatui::symbols::Marker;
use ratatui::text::Line;
use ratatui::widgets::{Axis, Block, Borders, Chart, Dataset, GraphType, Paragraph, Wrap};

/// Tasks the running mean of the life chart averages.
const MEAN_OVER: usize = 20;

/// Draws the three charts into `area`.
pub fn draw_charts(f: &mut TermFrame, app: &App, s: &Snapshot, area: Rect) {
    let [life, learning, cursor] = Layout::vertical([Constraint::Ratio(1, 3); 3]).areas(area);
    draw_life(f, app, life);
    draw_learning(f, app, s, learning);
    draw_cursor(f, app, s, cursor);
}

/// Cycles per task: the earlier runs' tasks grey, this run's cyan, a running mean yellow.
fn draw_life(f: &mut TermFrame, app: &App, area: Rect) {
    let earlier: Vec<(f64, f64)> = app
        .history
        .iter()
        .enumerate()
        .map(|(i, &c)| (i as f64, c as f64))
        .collect();
    let base = earlier.len();
    let now: Vec<(f64, f64)> = app
        .run_tasks
        .iter()
        .enumerate()
        .map(|(i, &c)| ((base + i) as f64, c as f64))
        .collect();
    let title = format!(" cycles per task: chip's life, {base} earlier + {} now ", now.len());
    if earlier.is_empty() && now.is_empty() {
        return note(f, area, &title, "no task finished on this chip yet ('t' gives one)");
    }
    let all: Vec<f64> = earlier.iter().chain(&now).map(|p| p.1).collect();
    let mean = running_mean(&all);
    let top = all.iter().copied().fold(1.0, f64::max);
    let datasets = vec![
        scatter("earlier runs", &earlier, Color::DarkGray),
        scatter("this run", &now, Color::Cyan),
        line(&format!("mean of {MEAN_OVER}"), &mean, Color::Yellow),
    ];
    let x_top = (all.len().max(2) - 1) as f64;
    f.render_widget(
        chart(
            datasets,
            &title,
            ("task", [0.0, x_top]),
            ("cycles", [0.0, (top * 1.1).ceil()]),
        ),
        area,
    );
}

/// Reward per episode of the learning router (rl-online, rl-twin).
fn draw_learning(f: &mut TermFrame, app: &App, s: &Snapshot, area: Rect) {
    let Some(l) = s.learning else {
        return note(
            f,
            area,
            " learning curve ",
            "no learning router: rl-online and rl-twin learn ('R' switches)",
        );
    };
    let title = format!(" learning: reward per episode, {} updates ", l.updates);
    let curve = &app.learning_curve;
    if curve.len() < 2 {
        return note(f, area, &title, "waiting for finished episodes");
    }
    let (lo, hi) = curve
        .iter()
        .fold((f64::MAX, f64::MIN), |(lo, hi), p| (lo.min(p.1), hi.max(p.1)));
    let pad = ((hi - lo) * 0.1).max(0.1);
    let x = [curve[0].0, curve[curve.len() - 1].0];
    let datasets = vec![line("recent mean reward", curve, Color::Green)];
    f.render_widget(
        chart(datasets, &title, ("episode", x), ("reward", [lo - pad, hi + pad])),
        area,
    );
}

/// What the estimate expects of the cursor electrode at each count, with where it stands now.
fn draw_cursor(f: &mut TermFrame, app: &App, s: &Snapshot, area: Rect) {
    let i = app.cursor.row * s.size.1 + app.cursor.col;
    let title = format!(" {}: health estimate vs count ", app.cursor);
    if i >= s.counts.len() || s.missing.get(i).copied().unwrap_or(true) {
        return note(f, area, &title, "the cursor is not on an electrode");
    }
    let n = s.counts[i];
    let top = (2 * n).max(1000);
    let forecast: Vec<(f64, f64)> = (0..=100)
        .map(|k| top * k / 100)
        .map(|c| (c as f64, s.estimate.forecast(i, c)))
        .collect();
    let here = [(n as f64, s.health[i])];
    let truth: Vec<(f64, f64)> = s.truth.get(i).map(|&t| (n as f64, t)).into_iter().collect();
    let mut datasets = vec![
        line("expected", &forecast, Color::Blue),
        scatter("now", &here, Color::Cyan),
    ];
    if !truth.is_empty() {
        datasets.push(scatter("true", &truth, Color::Red));
    }
    f.render_widget(
        chart(datasets, &title, ("count", [0.0, top as f64]), ("success", [0.0, 1.0])),
        area,
    );
}

fn note(f: &mut TermFrame, area: Rect, title: &str, text: &str) {
    let block = Block::default().borders(Borders::ALL).title(title.to_string());
    f.render_widget(
        Paragraph::new(Line::from(text.to_string()))
            .wrap(Wrap { trim: true })
            .block(block),
        area,
    );
}

fn scatter<'a>(name: &str, data: &'a [(f64, f64)], color: Color) -> Dataset<'a> {
    Dataset::default()
        .name(name.to_string())
        .marker(Marker::Braille)
        .graph_type(GraphType::Scatter)
        .style(Style::default().fg(color))
        .data(data)
}

fn line<'a>(name: &str, data: &'a [(f64, f64)], color: Color) -> Dataset<'a> {
    Dataset::default()
        .name(name.to_string())
        .marker(Marker::Braille)
        .graph_type(GraphType::Line)
        .style(Style::default().fg(color))
        .data(data)
}

/// A chart with its two axes, each named and labelled at its ends.
fn chart<'a>(datasets: Vec<Dataset<'a>>, title: &str, x: (&str, [f64; 2]), y: (&str, [f64; 2])) -> Chart<'a> {
    let axis = |(name, [lo, hi]): (&str, [f64; 2])| {
        Axis::default()
            .title(name.to_string())
            .bounds([lo, hi])
            .labels([label(lo), label(hi)])
            .style(Style::default().fg(Color::Gray))
    };
    Chart::new(datasets)
        .block(Block::default().borders(Borders::ALL).title(title.to_string()))
        .x_axis(axis(x))
        .y_axis(axis(y))
}

fn label(v: f64) -> String {
    if v.abs() >= 100.0 || v.fract() == 0.0 {
        format!("{v:.0}")
    } else {
        format!("{v:.2}")
    }
}

/// The mean of the last [`MEAN_OVER`] values at each index.
fn running_mean(values: &[f64]) -> Vec<(f64, f64)> {
    let mut sum = 0.0;
    values
        .iter()
        .enumerate()
        .map(|(i, &v)| {
            sum += v;
            if i >= MEAN_OVER {
                sum -= values[i - MEAN_OVER];
            }
            (i as f64, sum / (i + 1).min(MEAN_OVER) as f64)
        })
        .collect()
}
