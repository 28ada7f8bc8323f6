//! The console screen's layouts that the key handling needs as well as the drawing: the
//! smallest terminal the console draws in, the camera screen's areas, and the picture box the
//! engine is asked to fit the camera's frame into.

use ratatui::layout::{Constraint, Layout, Rect};
use ratatui::widgets::{Block, Borders};

/// The smallest terminal (columns, rows) the console draws in; below it, it says so (and
/// still obeys ALL OFF and quit).
pub const MIN_SIZE: (u16, u16) = (60, 16);

/// Log lines shown under the camera view.
pub const CAMERA_LOG_LINES: u16 = 3;

/// Columns the assay panel takes beside the camera picture.
pub const CAMERA_SIDE: u16 = 36;

/// The camera screen's areas for a terminal of `area`: the title, the picture pane, the
/// assay panel beside it (`beside`; zero-wide otherwise), the log, the key bar.
pub fn camera_layout(area: Rect, beside: bool) -> [Rect; 5] {
    let [title, body, log, status] = Layout::vertical([
        Constraint::Length(1),
        Constraint::Min(3),
        Constraint::Length(CAMERA_LOG_LINES + 1),
        Constraint::Length(1),
    ])
    .areas(area);
    let side = if beside { CAMERA_SIDE.min(body.width / 2) } else { 0 };
    let [pane, panel] = Layout::horizontal([Constraint::Min(1), Constraint::Length(side)]).areas(body);
    [title, pane, panel, log, status]
}

/// The box (width, height in pixels, two per character row) the camera picture must fit in on
/// a terminal of `size` (columns, rows), with or without the assay panel beside it.
pub fn camera_box(size: (u16, u16), beside: bool) -> (u32, u32) {
    let [_, pane, _, _, _] = camera_layout(Rect::new(0, 0, size.0, size.1), beside);
    let inner = Block::default().borders(Borders::ALL).inner(pane);
    (u32::from(inner.width.max(1)), 2 * u32::from(inner.height.max(1)))
}

/// Whether a terminal of `area` is below [`MIN_SIZE`].
pub fn too_small(area: Rect) -> bool {
    area.width < MIN_SIZE.0 || area.height < MIN_SIZE.1
}
