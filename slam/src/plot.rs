//! Pictures of trajectories before and after optimisation, as SVG or PNG.

use std::path::Path;
use std::sync::Once;

use plotters::coord::Shift;
use plotters::prelude::*;

use crate::SlamError;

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
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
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

/// Draws `data` into `path` (SVG or PNG by its extension), through a temporary file renamed at
/// the end so a failure leaves no partial picture.
pub fn plot_trajectories(data: &PlotData, path: &Path) -> Result<(), SlamError> {
    register_font();
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase)
        .unwrap_or_default();
    let fail = |message: String| SlamError::Graph {
        message: format!("{}: cannot draw the plot: {message}", path.display()),
    };
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let tmp = tempfile::Builder::new()
        .suffix(&format!(".{ext}"))
        .tempfile_in(dir)
        .map_err(|e| fail(e.to_string()))?;
    let size = (1400, if data.three_d { 1300 } else { 700 });
    match ext.as_str() {
        "svg" => draw(SVGBackend::new(tmp.path(), size).into_drawing_area(), data),
        "png" => draw(
            BitMapBackend::new(tmp.path(), size).into_drawing_area(),
            data,
        ),
        other => Err(format!(
            "unknown picture format `.{other}` (use .svg or .png)"
        )),
    }
    .map_err(fail)?;
    tmp.persist(path).map_err(|e| fail(e.to_string()))?;
    Ok(())
}
