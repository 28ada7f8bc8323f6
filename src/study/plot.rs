//! A study's plot as PNG (plotters' bitmap backend, encoded by `image`): the measured points,
//! one colour per electrode, the fitted curve with the fit's 95 % band and the fitted rate
//! written on the figure. It is drawn at [`SUPERSAMPLE`] times the size and scaled down, so
//! lines and text are antialiased. Text needs a TrueType font, looked for at run time
//! (`DMFB_FONT`, then common system paths); without one the plot is drawn without text and the
//! caller is told.

use plotters::prelude::*;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// Fonts tried in order when `DMFB_FONT` is not set (Debian/Raspberry Pi OS, Fedora, macOS).
const FONT_PATHS: [&str; 5] = [
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
    "/usr/share/fonts/truetype/freefont/FreeSans.ttf",
    "/System/Library/Fonts/Supplemental/Arial.ttf",
];

/// The plot is drawn this many times larger, then scaled down (antialiasing).
pub const SUPERSAMPLE: u32 = 3;

/// One set of measured points, drawn in its own colour.
#[derive(Debug, Clone, Default)]
pub struct Points {
    /// What they are, for the legend (e.g. an electrode).
    pub label: String,
    /// The points (x, y).
    pub points: Vec<(f64, f64)>,
}

/// What a study plot shows.
#[derive(Debug, Clone, Default)]
pub struct Plot {
    /// The caption.
    pub title: String,
    /// The x axis.
    pub x_label: String,
    /// The y axis.
    pub y_label: String,
    /// The measured points, a colour per set.
    pub series: Vec<Points>,
    /// The fitted curve: x with the fitted y and its band's two ends.
    pub curve: Vec<(f64, [f64; 3])>,
    /// The fit as written on the figure (the rate and its interval).
    pub fit_note: String,
}

/// Colours of the point sets, in order (distinct on white, and from the fit's blue).
const SERIES_COLOURS: [RGBColor; 6] = [
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
];

/// The colour of point set `i`.
pub fn series_colour(i: usize) -> RGBColor {
    SERIES_COLOURS[i % SERIES_COLOURS.len()]
}

impl Plot {
    fn points(&self) -> impl Iterator<Item = (f64, f64)> + '_ {
        self.series.iter().flat_map(|s| s.points.iter().copied())
    }
}

/// Why a plot could not be written.
#[derive(Debug, thiserror::Error)]
#[error("cannot draw the plot {path}: {reason}")]
pub struct PlotError {
    /// The PNG's path.
    pub path: PathBuf,
    /// What went wrong.
    pub reason: String,
}

/// How the plot was drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Drawn {
    /// With its caption, axes' labels and legend.
    WithText,
    /// Without text: no font was found.
    WithoutText,
}

/// Draws `plot` into a `width`×`height` picture (for the PNG at `path`, named in errors).
pub fn draw_picture(
    plot: &Plot,
    path: &Path,
    (width, height): (u32, u32),
) -> Result<(image::RgbImage, Drawn), PlotError> {
    let fail = |reason: String| PlotError {
        path: path.to_path_buf(),
        reason,
    };
    let text = font_registered();
    let (big_w, big_h) = (width * SUPERSAMPLE, height * SUPERSAMPLE);
    let mut buf = vec![0u8; big_w as usize * big_h as usize * 3];
    draw(plot, &mut buf, (big_w, big_h), text).map_err(|e| fail(e.0))?;
    let big = image::RgbImage::from_raw(big_w, big_h, buf).ok_or_else(|| fail("buffer size".into()))?;
    let image = image::imageops::resize(&big, width, height, image::imageops::FilterType::Triangle);
    Ok((image, if text { Drawn::WithText } else { Drawn::WithoutText }))
}

/// What plotters said when it could not draw.
#[derive(Debug)]
struct DrawError(String);

fn draw(plot: &Plot, buf: &mut [u8], size: (u32, u32), text: bool) -> Result<(), DrawError> {
    let err = |e: &dyn std::fmt::Display| DrawError(e.to_string());
    let k = SUPERSAMPLE;
    let px = |v: u32| v * k;
    let root = BitMapBackend::with_buffer(buf, size).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let (x_max, y_max) = extent(plot);
    let mut builder = ChartBuilder::on(&root);
    builder
        .margin(px(16))
        .x_label_area_size(px(48))
        .y_label_area_size(px(64));
    if text {
        builder.caption(&plot.title, ("sans-serif", px(22)));
    }
    let mut chart = builder
        .build_cartesian_2d(0f64..x_max, 0f64..y_max)
        .map_err(|e| err(&e))?;
    let mut mesh = chart.configure_mesh();
    mesh.bold_line_style(BLACK.mix(0.12).stroke_width(k))
        .light_line_style(BLACK.mix(0.05).stroke_width(k))
        .axis_style(BLACK.stroke_width(k));
    if text {
        mesh.x_desc(&plot.x_label)
            .y_desc(&plot.y_label)
            .label_style(("sans-serif", px(15)))
            .axis_desc_style(("sans-serif", px(17)))
            .x_label_formatter(&|v| format!("{v:.0}"));
    } else {
        mesh.x_labels(0).y_labels(0);
    }
    mesh.draw().map_err(|e| err(&e))?;
    draw_fit(&mut chart, plot, k).map_err(|e| err(&e))?;
    draw_points(&mut chart, plot, k).map_err(|e| err(&e))?;
    if text {
        chart
            .configure_series_labels()
            .position(legend_corner(plot, x_max, y_max))
            .label_font(("sans-serif", px(15)))
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK.stroke_width(k))
            .draw()
            .map_err(|e| err(&e))?;
        // Bottom left: a decay leaves it empty.
        let note = ("sans-serif", px(16)).into_font().color(&BLUE);
        root.draw(&Text::new(
            plot.fit_note.clone(),
            (px(90) as i32, (size.1 - px(96)) as i32),
            note,
        ))
        .map_err(|e| err(&e))?;
    }
    root.present().map_err(|e| err(&e))
}

type Chart<'a, 'b> = ChartContext<
    'a,
    BitMapBackend<'b>,
    Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
>;
type Drawing<'b> = DrawingAreaErrorKind<<BitMapBackend<'b> as DrawingBackend>::ErrorType>;

/// The fitted curve and the fit's 95 % band (shaded between its ends).
fn draw_fit<'b>(chart: &mut Chart<'_, 'b>, plot: &Plot, k: u32) -> Result<(), Drawing<'b>> {
    let band = RGBColor(120, 160, 230);
    let mut outline: Vec<(f64, f64)> = plot.curve.iter().map(|&(x, y)| (x, y[2])).collect();
    outline.extend(plot.curve.iter().rev().map(|&(x, y)| (x, y[1])));
    chart
        .draw_series(std::iter::once(Polygon::new(outline, band.mix(0.3).filled())))?
        .label("fit's 95% band")
        .legend(move |(x, y)| Rectangle::new([(x, y - 6), (x + 20 * k as i32 / 3, y + 6)], band.mix(0.3).filled()));
    let fitted = plot.curve.iter().map(|&(x, y)| (x, y[0]));
    chart
        .draw_series(LineSeries::new(fitted, BLUE.stroke_width(2 * k)))?
        .label("fit")
        .legend(move |(x, y)| PathElement::new([(x, y), (x + 20 * k as i32 / 3, y)], BLUE.stroke_width(2 * k)));
    Ok(())
}

/// Each point set in its colour.
fn draw_points<'b>(chart: &mut Chart<'_, 'b>, plot: &Plot, k: u32) -> Result<(), Drawing<'b>> {
    let r = 3 * k as i32;
    for (i, set) in plot.series.iter().enumerate() {
        let colour = series_colour(i);
        let dots = set.points.iter().map(move |&p| Circle::new(p, r, colour.filled()));
        chart
            .draw_series(dots)?
            .label(set.label.as_str())
            .legend(move |(x, y)| Circle::new((x + 10, y), r, colour.filled()));
    }
    Ok(())
}

/// Where the legend covers least: of the right-hand top, bottom and middle (the legend is
/// about a fifth of the width and an eighth of the height), the one with the fewest points and
/// curve vertices. A decay from the top left leaves the top right free; a slight one, the
/// bottom right.
fn legend_corner(plot: &Plot, x_max: f64, y_max: f64) -> SeriesLabelPosition {
    let marks: Vec<(f64, f64)> = plot
        .points()
        .chain(plot.curve.iter().flat_map(|&(x, y)| y.map(|v| (x, v))))
        .filter(|&(x, _)| x >= 0.72 * x_max)
        .collect();
    let inside = |lo: f64, hi: f64| {
        marks
            .iter()
            .filter(|&&(_, y)| y >= lo * y_max && y <= hi * y_max)
            .count()
    };
    [
        (SeriesLabelPosition::UpperRight, inside(0.78, 1.0)),
        (SeriesLabelPosition::LowerRight, inside(0.0, 0.22)),
        (SeriesLabelPosition::MiddleRight, inside(0.39, 0.61)),
    ]
    .into_iter()
    .min_by_key(|&(_, n)| n)
    .map_or(SeriesLabelPosition::UpperRight, |(corner, _)| corner)
}

/// The axes' ends: a little past the data.
fn extent(plot: &Plot) -> (f64, f64) {
    let xs = plot.points().map(|p| p.0).chain(plot.curve.iter().map(|c| c.0));
    let ys = plot.points().map(|p| p.1).chain(plot.curve.iter().flat_map(|c| c.1));
    let x = xs.filter(|v| v.is_finite()).fold(1.0, f64::max);
    let y = ys.filter(|v| v.is_finite()).fold(1.0, f64::max);
    (x * 1.02, y * 1.05)
}

/// Registers the first font found as "sans-serif", once; whether one was.
fn font_registered() -> bool {
    static FOUND: OnceLock<bool> = OnceLock::new();
    *FOUND.get_or_init(|| {
        let chosen = std::env::var_os("DMFB_FONT").map(PathBuf::from);
        let candidates = chosen.into_iter().chain(FONT_PATHS.iter().map(PathBuf::from));
        for path in candidates {
            let Ok(bytes) = std::fs::read(&path) else { continue };
            let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
            if plotters::style::register_font("sans-serif", FontStyle::Normal, bytes).is_ok() {
                return true;
            }
        }
        false
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_plot_is_a_png_of_the_asked_size_with_the_curve_drawn() {
        let plot = Plot {
            title: "t".into(),
            x_label: "x".into(),
            y_label: "y".into(),
            series: vec![
                Points {
                    label: "a".into(),
                    points: vec![(0.0, 1.0), (50.0, 0.6), (100.0, 0.35)],
                },
                Points {
                    label: "b".into(),
                    points: vec![(20.0, 0.9), (70.0, 0.5)],
                },
            ],
            curve: (0..=100)
                .map(|x| (x as f64, [(-0.01 * x as f64).exp(), 0.3, 1.0]))
                .collect(),
            fit_note: "k = 0.01".into(),
        };
        let (img, _) = draw_picture(&plot, Path::new("plot.png"), (400, 300)).expect("plot");
        assert_eq!(img.dimensions(), (400, 300));
        let near = |c: [u8; 3], p: &image::Rgb<u8>| p.0.iter().zip(c).all(|(a, b)| a.abs_diff(b) <= 12);
        let blue = img.pixels().filter(|p| near([0, 0, 255], p)).count();
        let [a, b] =
            [series_colour(0), series_colour(1)].map(|c| img.pixels().filter(|p| near([c.0, c.1, c.2], p)).count());
        assert!(
            blue > 100 && a > 10 && b > 10,
            "blue {blue}, first set {a}, second set {b}"
        );
        // Antialiased: the fit's edge has shades between blue and the white or the band.
        let shades = img
            .pixels()
            .filter(|p| p.0[2] > 200 && p.0[0] > 40 && p.0[0] < 100)
            .count();
        assert!(shades > 20, "{shades} blended pixels");
    }

    /// Found looking at `study measurements --out`'s fit.png: the legend sat mid-right, over the
    /// last reading and the fitted curve's end.
    #[test]
    fn the_legend_goes_where_the_data_is_not() {
        let decay = |k: f64| Plot {
            series: vec![Points {
                label: "p".into(),
                points: (0..=10)
                    .map(|i| (i as f64 * 300.0, (-k * i as f64 * 300.0).exp()))
                    .collect(),
            }],
            curve: (0..=30)
                .map(|i| {
                    let (x, y) = (i as f64 * 100.0, (-k * i as f64 * 100.0).exp());
                    (x, [y, y * 0.9, (y * 1.1).min(1.0)])
                })
                .collect(),
            ..Plot::default()
        };
        let corner = |plot: &Plot| {
            let (x, y) = extent(plot);
            legend_corner(plot, x, y)
        };
        // The measurement study's shape: from 1.0 down to about 0.55 at the right.
        assert!(matches!(corner(&decay(0.0002)), SeriesLabelPosition::UpperRight));
        // Worn fast: down to the floor well before the right edge.
        assert!(matches!(corner(&decay(0.003)), SeriesLabelPosition::UpperRight));
        // Hardly worn: the data stays near the top, so the legend goes to the bottom.
        assert!(matches!(corner(&decay(0.00001)), SeriesLabelPosition::LowerRight));
    }
}
