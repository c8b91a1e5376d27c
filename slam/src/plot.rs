//! Pictures, as SVG or PNG: trajectories before and after optimisation, line charts (with
//! bands), paths coloured by a value and bundle adjustment scenes ([`plot_bal`]).

use std::path::{Path, PathBuf};
use std::sync::Once;

use plotters::coord::Shift;
use plotters::prelude::*;

mod ba;
pub use ba::{BalPlot, camera_centre_and_direction, plot_bal};

/// What to draw: positions in pose order, and the loop closures as index pairs.
#[derive(Clone, Debug, Default)]
pub struct PlotData {
    /// A title naming the run.
    pub title: String,
    /// Positions of the initial guess.
    pub before: Vec<[f64; 3]>,
    /// Positions after optimisation.
    pub after: Vec<[f64; 3]>,
    /// Ground-truth positions (aligned), if known.
    pub truth: Option<Vec<[f64; 3]>>,
    /// Loop closures: indices into the position lists.
    pub loops: Vec<(usize, usize)>,
    /// Draw x-y and x-z views (3D) or x-y alone (2D).
    pub three_d: bool,
}

const FONT: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");

fn register_font() {
    static ONCE: Once = Once::new();
    // The bitmap backend draws text only with a registered font; an embedded one needs no
    // system fonts (notes/dependencies.md §5). Registration fails only on a corrupt font,
    // which the plot test would catch.
    ONCE.call_once(|| {
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT);
    });
}

/// Axis ranges covering all `series` on axes (a, b), padded and widened to the aspect ratio
/// `aspect` = width / height so that metres are square.
fn ranges(
    series: &[&[[f64; 3]]],
    a: usize,
    b: usize,
    aspect: f64,
) -> (std::ops::Range<f64>, std::ops::Range<f64>) {
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for p in series.iter().flat_map(|s| s.iter()) {
        for (k, axis) in [a, b].into_iter().enumerate() {
            lo[k] = lo[k].min(p[axis]);
            hi[k] = hi[k].max(p[axis]);
        }
    }
    if !lo[0].is_finite() {
        return (-1.0..1.0, -1.0..1.0);
    }
    let mut w = (hi[0] - lo[0]).max(1e-3) * 1.08;
    let mut h = (hi[1] - lo[1]).max(1e-3) * 1.08;
    if w / h < aspect {
        w = h * aspect;
    } else {
        h = w / aspect;
    }
    let (cx, cy) = (0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1]));
    (cx - 0.5 * w..cx + 0.5 * w, cy - 0.5 * h..cy + 0.5 * h)
}

fn panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    title: &str,
    points: &[[f64; 3]],
    all: &[&[[f64; 3]]],
    data: &PlotData,
    axes: (usize, usize),
) -> Result<(), String> {
    let (wpx, hpx) = area.dim_in_pixel();
    let aspect = (wpx as f64 - 70.0).max(1.0) / (hpx as f64 - 80.0).max(1.0);
    let (xr, yr) = ranges(all, axes.0, axes.1, aspect);
    let names = ["x [m]", "y [m]", "z [m]"];
    let mut chart = ChartBuilder::on(area)
        .caption(title, ("sans-serif", 18))
        .margin(12)
        .x_label_area_size(35)
        .y_label_area_size(50)
        .build_cartesian_2d(xr, yr)
        .map_err(|e| e.to_string())?;
    chart
        .configure_mesh()
        .x_desc(names[axes.0])
        .y_desc(names[axes.1])
        .light_line_style(WHITE.mix(0.0))
        .draw()
        .map_err(|e| e.to_string())?;
    let xy = |p: &[f64; 3]| (p[axes.0], p[axes.1]);
    let loop_color = RGBColor(214, 39, 40).mix(0.35);
    let lines = data.loops.iter().filter_map(|&(i, j)| {
        Some(PathElement::new(
            vec![xy(points.get(i)?), xy(points.get(j)?)],
            loop_color.stroke_width(1),
        ))
    });
    chart
        .draw_series(lines)
        .map_err(|e| e.to_string())?
        .label(format!("loop closures ({})", data.loops.len()))
        .legend(move |(x, y)| {
            PathElement::new(vec![(x, y), (x + 20, y)], loop_color.stroke_width(2))
        });
    if let Some(truth) = &data.truth {
        let green = RGBColor(44, 160, 44);
        chart
            .draw_series(LineSeries::new(truth.iter().map(xy), green.stroke_width(1)))
            .map_err(|e| e.to_string())?
            .label("ground truth")
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], green.stroke_width(2))
            });
    }
    let blue = RGBColor(31, 119, 180);
    chart
        .draw_series(LineSeries::new(points.iter().map(xy), blue.stroke_width(1)))
        .map_err(|e| e.to_string())?
        .label("trajectory")
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], blue.stroke_width(2)));
    draw_legend(&mut chart, SeriesLabelPosition::UpperRight)
}

/// The legend box every plot here draws, at `position`.
fn draw_legend<'a, DB: DrawingBackend + 'a, CT: CoordTranslate>(
    chart: &mut ChartContext<'a, DB, CT>,
    position: SeriesLabelPosition,
) -> Result<(), String> {
    chart
        .configure_series_labels()
        .position(position)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 13))
        .draw()
        .map_err(|e| e.to_string())
}

fn draw<DB: DrawingBackend>(root: DrawingArea<DB, Shift>, data: &PlotData) -> Result<(), String> {
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let root = root
        .titled(&data.title, ("sans-serif", 22))
        .map_err(|e| e.to_string())?;
    let views: &[(usize, usize)] = if data.three_d {
        &[(0, 1), (0, 2)]
    } else {
        &[(0, 1)]
    };
    let areas = root.split_evenly((views.len(), 2));
    let mut all: Vec<&[[f64; 3]]> = vec![&data.before, &data.after];
    if let Some(t) = &data.truth {
        all.push(t);
    }
    for (row, &axes) in views.iter().enumerate() {
        let view = if axes.1 == 1 { "x-y" } else { "x-z" };
        panel(
            &areas[2 * row],
            &format!("initial ({view})"),
            &data.before,
            &all[..1],
            data,
            axes,
        )?;
        panel(
            &areas[2 * row + 1],
            &format!("optimised ({view})"),
            &data.after,
            &all[1..],
            data,
            axes,
        )?;
    }
    root.present().map_err(|e| e.to_string())
}

/// Something drawn onto any plotters backend.
trait Drawable {
    fn draw_on<DB: DrawingBackend>(&self, root: DrawingArea<DB, Shift>) -> Result<(), String>;
}

impl Drawable for PlotData {
    fn draw_on<DB: DrawingBackend>(&self, root: DrawingArea<DB, Shift>) -> Result<(), String> {
        draw(root, self)
    }
}

/// Why a picture could not be drawn into a file.
///
/// Displays as `path: cannot draw the plot: reason`.
#[derive(Debug, thiserror::Error)]
#[error("{}: cannot draw the plot: {reason}", path.display())]
pub struct PlotError {
    /// The picture's file.
    pub path: PathBuf,
    /// What went wrong.
    pub reason: PlotFailure,
}

/// What went wrong in drawing a picture ([`PlotError`]).
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PlotFailure {
    /// The extension is neither `.svg` nor `.png` (the extension, lower case).
    #[error("unknown picture format `.{0}` (use .svg or .png)")]
    UnknownFormat(String),
    /// The temporary file beside the target could not be created.
    #[error("{0}")]
    TemporaryFile(std::io::Error),
    /// The drawing library failed (its message).
    #[error("{0}")]
    Draw(String),
    /// The finished picture could not replace the target.
    #[error("{0}")]
    Replace(tempfile::PersistError),
}

/// Draws into `path` (SVG or PNG by its extension), through a temporary file renamed at the
/// end so a failure leaves no partial picture.
fn render(what: &impl Drawable, path: &Path, size: (u32, u32)) -> Result<(), PlotError> {
    register_font();
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase)
        .unwrap_or_default();
    let fail = |reason: PlotFailure| PlotError {
        path: path.to_path_buf(),
        reason,
    };
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let tmp = tempfile::Builder::new()
        .suffix(&format!(".{ext}"))
        .tempfile_in(dir)
        .map_err(|e| fail(PlotFailure::TemporaryFile(e)))?;
    match ext.as_str() {
        "svg" => what.draw_on(SVGBackend::new(tmp.path(), size).into_drawing_area()),
        "png" => what.draw_on(BitMapBackend::new(tmp.path(), size).into_drawing_area()),
        other => return Err(fail(PlotFailure::UnknownFormat(other.to_owned()))),
    }
    .map_err(|message| fail(PlotFailure::Draw(message)))?;
    tmp.persist(path)
        .map_err(|e| fail(PlotFailure::Replace(e)))?;
    Ok(())
}

/// Draws `data` into `path` (SVG or PNG by its extension), atomically.
pub fn plot_trajectories(data: &PlotData, path: &Path) -> Result<(), PlotError> {
    render(data, path, (1400, if data.three_d { 1300 } else { 700 }))
}

/// One line of a [`LineChart`], with an optional band around it (e.g. ±3σ).
#[derive(Clone, Debug, Default)]
pub struct Series {
    /// The legend entry.
    pub name: String,
    /// The (x, y) points in order.
    pub points: Vec<(f64, f64)>,
    /// (x, lower, upper) of the band, if any.
    pub band: Option<Vec<(f64, f64, f64)>>,
}

/// A chart of lines against a common x axis.
#[derive(Clone, Debug, Default)]
pub struct LineChart {
    /// The title.
    pub title: String,
    /// The x axis' label.
    pub x_label: String,
    /// The y axis' label.
    pub y_label: String,
    /// The lines.
    pub series: Vec<Series>,
    /// A logarithmic x axis (values ≤ 0 are drawn at the smallest positive one).
    pub log_x: bool,
}

const PALETTE: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(23, 190, 207),
];

impl LineChart {
    fn bounds(&self) -> ((f64, f64), (f64, f64)) {
        let (mut x, mut y) = (
            (f64::INFINITY, f64::NEG_INFINITY),
            (f64::INFINITY, f64::NEG_INFINITY),
        );
        let mut add = |px: f64, py: f64| {
            if px.is_finite() && py.is_finite() && (!self.log_x || px > 0.0) {
                x = (x.0.min(px), x.1.max(px));
                y = (y.0.min(py), y.1.max(py));
            }
        };
        for s in &self.series {
            s.points.iter().for_each(|&(a, b)| add(a, b));
            for &(a, lo, hi) in s.band.iter().flatten() {
                add(a, lo);
                add(a, hi);
            }
        }
        if !x.0.is_finite() {
            return ((1.0, 10.0), (0.0, 1.0));
        }
        let pad = |(lo, hi): (f64, f64)| {
            let d = (hi - lo).abs().max(1e-9 * hi.abs().max(1.0));
            (lo - 0.05 * d, hi + 0.05 * d)
        };
        let x = if self.log_x {
            (x.0, x.1.max(x.0 * 1.0001))
        } else {
            pad(x)
        };
        (x, pad(y))
    }
}

impl Drawable for LineChart {
    fn draw_on<DB: DrawingBackend>(&self, root: DrawingArea<DB, Shift>) -> Result<(), String> {
        root.fill(&WHITE).map_err(|e| e.to_string())?;
        let ((x0, x1), (y0, y1)) = self.bounds();
        let mut builder = ChartBuilder::on(&root);
        builder
            .caption(&self.title, ("sans-serif", 20))
            .margin(14)
            .x_label_area_size(40)
            .y_label_area_size(60);
        let floor = x0;
        let fix = |x: f64| if self.log_x { x.max(floor) } else { x };
        macro_rules! body {
            ($chart:expr) => {{
                let mut chart = $chart;
                chart
                    .configure_mesh()
                    .x_desc(self.x_label.as_str())
                    .y_desc(self.y_label.as_str())
                    .draw()
                    .map_err(|e| e.to_string())?;
                for (k, s) in self.series.iter().enumerate() {
                    let color = PALETTE[k % PALETTE.len()];
                    if let Some(band) = &s.band {
                        let mut outline: Vec<(f64, f64)> =
                            band.iter().map(|&(x, lo, _)| (fix(x), lo)).collect();
                        outline.extend(band.iter().rev().map(|&(x, _, hi)| (fix(x), hi)));
                        chart
                            .draw_series(std::iter::once(Polygon::new(outline, color.mix(0.18))))
                            .map_err(|e| e.to_string())?;
                    }
                    chart
                        .draw_series(LineSeries::new(
                            s.points.iter().map(|&(x, y)| (fix(x), y)),
                            color.stroke_width(2),
                        ))
                        .map_err(|e| e.to_string())?
                        .label(s.name.as_str())
                        .legend(move |(x, y)| {
                            PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
                        });
                    chart
                        .draw_series(
                            s.points
                                .iter()
                                .map(|&(x, y)| Circle::new((fix(x), y), 3, color.filled())),
                        )
                        .map_err(|e| e.to_string())?;
                }
                draw_legend(&mut chart, SeriesLabelPosition::UpperLeft)?;
            }};
        }
        if self.log_x {
            body!(
                builder
                    .build_cartesian_2d((x0..x1).log_scale(), y0..y1)
                    .map_err(|e| e.to_string())?
            );
        } else {
            body!(
                builder
                    .build_cartesian_2d(x0..x1, y0..y1)
                    .map_err(|e| e.to_string())?
            );
        }
        root.present().map_err(|e| e.to_string())
    }
}

/// Draws `chart` into `path` (SVG or PNG by its extension), atomically.
pub fn plot_lines(chart: &LineChart, path: &Path) -> Result<(), PlotError> {
    render(chart, path, (1000, 650))
}

/// A path whose points are coloured by a value (a calibration parameter along the
/// trajectory): the seed's "calibrated parameters shown topologically on the map".
#[derive(Clone, Debug, Default)]
pub struct ColouredPath {
    /// The title.
    pub title: String,
    /// What the colour means, with its unit.
    pub label: String,
    /// (x, y, value) per point.
    pub points: Vec<(f64, f64, f64)>,
}

impl Drawable for ColouredPath {
    fn draw_on<DB: DrawingBackend>(&self, root: DrawingArea<DB, Shift>) -> Result<(), String> {
        root.fill(&WHITE).map_err(|e| e.to_string())?;
        let xy: Vec<[f64; 3]> = self.points.iter().map(|p| [p.0, p.1, 0.0]).collect();
        let (wpx, hpx) = root.dim_in_pixel();
        let (xr, yr) = ranges(&[&xy], 0, 1, (wpx as f64 - 70.0) / (hpx as f64 - 80.0));
        let (lo, hi) = self
            .points
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| {
                (a.min(p.2), b.max(p.2))
            });
        let span = (hi - lo).max(1e-12);
        let mut chart = ChartBuilder::on(&root)
            .caption(
                format!(
                    "{} ({}: {lo:.5} blue to {hi:.5} red)",
                    self.title, self.label
                ),
                ("sans-serif", 18),
            )
            .margin(12)
            .x_label_area_size(35)
            .y_label_area_size(50)
            .build_cartesian_2d(xr, yr)
            .map_err(|e| e.to_string())?;
        chart
            .configure_mesh()
            .x_desc("x [m]")
            .y_desc("y [m]")
            .draw()
            .map_err(|e| e.to_string())?;
        chart
            .draw_series(self.points.iter().map(|&(x, y, v)| {
                let s = (v - lo) / span;
                let c = RGBColor((255.0 * s) as u8, 40, (255.0 * (1.0 - s)) as u8);
                Circle::new((x, y), 2, c.filled())
            }))
            .map_err(|e| e.to_string())?;
        root.present().map_err(|e| e.to_string())
    }
}

/// Draws `path` into `file` (SVG or PNG by its extension), atomically.
pub fn plot_coloured_path(path: &ColouredPath, file: &Path) -> Result<(), PlotError> {
    render(path, file, (900, 800))
}
