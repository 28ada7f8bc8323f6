//! The camera's picture on the console: the thumbnail in half-block characters, with the four
//! registration corners numbered and the one being moved highlighted.

use ratatui::buffer::Buffer;
use ratatui::layout::Rect;
use ratatui::style::{Color, Modifier, Style};
use ratatui::widgets::{Paragraph, Widget};

/// The camera's thumbnail in half-block characters, with the four corners marked 1-4.
pub struct CameraPicture<'a> {
    /// The camera's view.
    pub view: &'a crate::board::CameraView,
    /// The corner being moved (0-3).
    pub corner: usize,
    /// Whether the terminal renders 24-bit colour.
    pub truecolor: bool,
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
