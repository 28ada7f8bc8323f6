//! The console screen's layouts that the key handling needs as well as the drawing: the camera
//! screen's areas, and the picture box the engine is asked to fit the camera's frame into.

use ratatui::layout::{Constraint, Layout, Rect};
use ratatui::widgets::{Block, Borders};

/// Log lines shown under the camera view.
pub const CAMERA_LOG_LINES: u16 = 3;

/// The camera screen's areas for a terminal of `area`: the picture pane, the log, the status.
pub fn camera_layout(area: Rect) -> [Rect; 4] {
    Layout::vertical([
        Constraint::Length(1),
        Constraint::Min(3),
        Constraint::Length(CAMERA_LOG_LINES + 1),
        Constraint::Length(1),
    ])
    .areas(area)
}

/// The box (width, height in pixels, two per character row) the camera picture must fit in on
/// a terminal of `size` (columns, rows).
pub fn camera_box(size: (u16, u16)) -> (u32, u32) {
    let [_, pane, _, _] = camera_layout(Rect::new(0, 0, size.0, size.1));
    let inner = Block::default().borders(Borders::ALL).inner(pane);
    (u32::from(inner.width.max(1)), 2 * u32::from(inner.height.max(1)))
}
