//! Bundle adjustment scenes: the points and cameras of a [`BalProblem`] before and after
//! optimisation, side by side.

use std::path::Path;

use nalgebra::{Matrix3, SymmetricEigen, Vector3};
use plotters::coord::Shift;
use plotters::prelude::*;
use sextant_factors::SnavelyCamera;
use sextant_manifolds::{LieGroup, So3};

use super::{Drawable, PlotError, draw_legend, ranges, render};
use crate::ba::reprojection_error;
use crate::io::bal::BalProblem;

/// The quantiles the window of a [`BalPlot`] spans on each axis, over the points: the central
/// 95%. The 1%–99% range is not enough for Ladybug (problem-49-7776-pre), whose tails are
/// long: its points' z is −20.0 at 1%, −7.8 at 2.5%, −6.1 at 5% and −3.1 at the median.
const WINDOW_QUANTILES: (f64, f64) = (0.025, 0.975);

/// The height added above the scene for the legend, as a share of the scene's height.
const LEGEND_ROOM: f64 = 0.15;

/// A camera's viewing-direction stroke, as a share of the window's width.
const STROKE_SHARE: f64 = 0.06;

/// A bundle adjustment scene before and after optimisation ([`plot_bal`]).
#[derive(Clone, Debug)]
pub struct BalPlot<'a> {
    /// The title naming the run.
    pub title: String,
    /// The initial guess.
    pub before: &'a BalProblem,
    /// The solution (the same cameras, points and observations, moved).
    pub after: &'a BalProblem,
    /// Points drawn per panel at most: every k-th point, k = ⌈points / max_points⌉, so that an
    /// SVG of a large problem stays small (about 80 bytes a dot); 0 draws all.
    pub max_points: usize,
}

impl<'a> BalPlot<'a> {
    /// The points drawn per panel at most by default: two panels of 2500 dots keep the SVG
    /// under about 450 kB.
    pub const DEFAULT_MAX_POINTS: usize = 2500;

    /// A plot of `before` and `after` titled `title`, drawing at most
    /// [`DEFAULT_MAX_POINTS`](Self::DEFAULT_MAX_POINTS) points per panel.
    pub fn new(title: impl Into<String>, before: &'a BalProblem, after: &'a BalProblem) -> Self {
        Self {
            title: title.into(),
            before,
            after,
            max_points: Self::DEFAULT_MAX_POINTS,
        }
    }

    /// The step k between the points drawn.
    fn stride(&self) -> usize {
        let n = self.before.points.len().max(self.after.points.len());
        if self.max_points == 0 {
            1
        } else {
            n.div_ceil(self.max_points).max(1)
        }
    }
}

/// The centre and the unit viewing direction of a BAL camera, in world coordinates.
///
/// BAL (Snavely) convention, as [`sextant_factors::Snavely`]: X_cam = R(ω) X + t with R(ω)
/// the rotation of the angle-axis vector ω (the camera's first three numbers) and t the next
/// three, and the camera looks down its −z axis. So the centre, where X_cam = 0, is −Rᵀ t
/// and the viewing direction is −Rᵀ e_z.
pub fn camera_centre_and_direction(camera: &SnavelyCamera) -> (Vector3<f64>, Vector3<f64>) {
    let omega = Vector3::new(camera[0], camera[1], camera[2]);
    let world_to_camera = So3::exp(&omega).matrix();
    let t = Vector3::new(camera[3], camera[4], camera[5]);
    let camera_to_world = world_to_camera.transpose();
    (
        -(camera_to_world * t),
        -camera_to_world.column(2).into_owned(),
    )
}

/// The `lo`- and `hi`-quantiles (0 ≤ lo ≤ hi ≤ 1) of the finite `values`, by linear
/// interpolation between order statistics (Hyndman & Fan 1996, "Sample quantiles in
/// statistical packages", definition 7, numpy's default); `None` when none is finite.
fn quantile_range(values: impl Iterator<Item = f64>, lo: f64, hi: f64) -> Option<(f64, f64)> {
    let mut sorted: Vec<f64> = values.filter(|v| v.is_finite()).collect();
    if sorted.is_empty() {
        return None;
    }
    sorted.sort_by(f64::total_cmp);
    let quantile = |q: f64| {
        let h = (sorted.len() - 1) as f64 * q.clamp(0.0, 1.0);
        let below = h.floor() as usize;
        let above = (below + 1).min(sorted.len() - 1);
        sorted[below] + (h - below as f64) * (sorted[above] - sorted[below])
    };
    Some((quantile(lo), quantile(hi)))
}

/// The two principal axes of `scene`, the plane its panels are drawn in: the eigenvectors of
/// the two largest eigenvalues of ½ (Σ_points + Σ_cameras), the covariances of the points
/// inside their 2.5%–97.5% box (so that the few far points of a BAL file do not tilt it) and of
/// the camera centres, weighted equally so that a ring of a few cameras around many points
/// counts. Each axis is signed so that its largest component is positive. x and y when the
/// scene is empty or not finite.
fn principal_axes(scene: &BalProblem) -> [Vector3<f64>; 2] {
    let fallback = [Vector3::x(), Vector3::y()];
    let boxes: Vec<Option<(f64, f64)>> = (0..3)
        .map(|k| {
            let (lo, hi) = WINDOW_QUANTILES;
            quantile_range(scene.points.iter().map(|p| p[k]), lo, hi)
        })
        .collect();
    let inside: Vec<Vector3<f64>> = scene
        .points
        .iter()
        .filter(|p| (0..3).all(|k| boxes[k].is_some_and(|(lo, hi)| (lo..=hi).contains(&p[k]))))
        .copied()
        .collect();
    let centres: Vec<Vector3<f64>> = scene
        .cameras
        .iter()
        .map(|c| camera_centre_and_direction(c).0)
        .collect();
    let parts: Vec<Matrix3<f64>> = [&inside, &centres]
        .into_iter()
        .filter_map(|set| covariance(set))
        .collect();
    if parts.is_empty() {
        return fallback;
    }
    let total: Matrix3<f64> = parts.iter().sum::<Matrix3<f64>>() / parts.len() as f64;
    if !total.iter().all(|v| v.is_finite()) {
        return fallback;
    }
    let eigen = SymmetricEigen::new(total);
    let mut order = [0, 1, 2];
    order.sort_by(|&a, &b| eigen.eigenvalues[b].total_cmp(&eigen.eigenvalues[a]));
    let axis = |i: usize| {
        let v = eigen.eigenvectors.column(order[i]).into_owned();
        let largest = v
            .iter()
            .copied()
            .fold(0.0, |m: f64, x| if x.abs() > m.abs() { x } else { m });
        if largest < 0.0 { -v } else { v }
    };
    [axis(0), axis(1)]
}

/// The covariance (1/n) of `set` about its mean; `None` when it is empty.
fn covariance(set: &[Vector3<f64>]) -> Option<Matrix3<f64>> {
    if set.is_empty() {
        return None;
    }
    let n = set.len() as f64;
    let mean = set.iter().sum::<Vector3<f64>>() / n;
    Some(
        set.iter()
            .map(|p| (p - mean) * (p - mean).transpose())
            .sum::<Matrix3<f64>>()
            / n,
    )
}

/// Positions on the plane of the two principal axes.
type Projected = Vec<(f64, f64)>;

/// A scene's points and camera centres projected onto `axes`.
fn project(scene: &BalProblem, axes: &[Vector3<f64>; 2]) -> (Projected, Projected) {
    let on = |p: &Vector3<f64>| (axes[0].dot(p), axes[1].dot(p));
    let points = scene.points.iter().map(on).collect();
    let centres = scene
        .cameras
        .iter()
        .map(|c| on(&camera_centre_and_direction(c).0))
        .collect();
    (points, centres)
}

/// The window of both panels: on each axis the 2.5%–97.5% quantiles of the points of all
/// `scenes`, widened to every camera centre, raised by [`LEGEND_ROOM`] for the legend, then
/// padded and widened to `aspect` by [`ranges`].
fn window(
    scenes: &[&BalProblem],
    axes: &[Vector3<f64>; 2],
    aspect: f64,
) -> (std::ops::Range<f64>, std::ops::Range<f64>) {
    let projected: Vec<_> = scenes.iter().map(|s| project(s, axes)).collect();
    let mut corners: Vec<[f64; 3]> = Vec::new();
    let (lo, hi) = WINDOW_QUANTILES;
    let xs = quantile_range(
        projected.iter().flat_map(|p| p.0.iter().map(|q| q.0)),
        lo,
        hi,
    );
    let ys = quantile_range(
        projected.iter().flat_map(|p| p.0.iter().map(|q| q.1)),
        lo,
        hi,
    );
    if let (Some(x), Some(y)) = (xs, ys) {
        corners.push([x.0, y.0, 0.0]);
        corners.push([x.1, y.1, 0.0]);
    }
    corners.extend(
        projected
            .iter()
            .flat_map(|p| p.1.iter())
            .filter(|c| c.0.is_finite() && c.1.is_finite())
            .map(|c| [c.0, c.1, 0.0]),
    );
    // Room for the legend above the scene.
    let (top, bottom) = corners
        .iter()
        .fold((f64::NEG_INFINITY, f64::INFINITY), |(t, b), c| {
            (t.max(c[1]), b.min(c[1]))
        });
    if top.is_finite() {
        corners.push([corners[0][0], top + LEGEND_ROOM * (top - bottom), 0.0]);
    }
    ranges(&[&corners], 0, 1, aspect)
}

/// One panel: `scene`'s points (every `stride`-th, those inside the window) and its cameras
/// on `axes` in the window (`x`, `y`).
fn scene_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    caption: &str,
    scene: &BalProblem,
    axes: &[Vector3<f64>; 2],
    (x, y): (std::ops::Range<f64>, std::ops::Range<f64>),
    stride: usize,
) -> Result<(), String> {
    let stroke = STROKE_SHARE * (x.end - x.start);
    let inside = |p: &(f64, f64)| x.contains(&p.0) && y.contains(&p.1);
    let mut chart = ChartBuilder::on(area)
        .caption(caption, ("sans-serif", 18))
        .margin(12)
        .x_label_area_size(35)
        .y_label_area_size(50)
        .build_cartesian_2d(x.clone(), y.clone())
        .map_err(|e| e.to_string())?;
    chart
        .configure_mesh()
        .x_desc("principal axis 1")
        .y_desc("principal axis 2")
        .light_line_style(WHITE.mix(0.0))
        .draw()
        .map_err(|e| e.to_string())?;
    let (points, _) = project(scene, axes);
    let drawn: Vec<(f64, f64)> = points.iter().step_by(stride).copied().collect();
    let shown: Vec<(f64, f64)> = drawn.iter().copied().filter(inside).collect();
    let blue = RGBColor(31, 119, 180);
    let sample = if stride > 1 {
        format!(" drawn (1 in {stride})")
    } else {
        String::new()
    };
    chart
        .draw_series(
            shown
                .iter()
                .map(|&p| Circle::new(p, 1, blue.mix(0.6).filled())),
        )
        .map_err(|e| e.to_string())?
        .label(format!(
            "points: {} of {}{sample}, {} outside the window",
            shown.len(),
            points.len(),
            drawn.len() - shown.len()
        ))
        .legend(move |(x, y)| Circle::new((x + 10, y), 3, blue.filled()));
    let red = RGBColor(214, 39, 40);
    let on = |p: Vector3<f64>| (axes[0].dot(&p), axes[1].dot(&p));
    let cameras: Vec<((f64, f64), (f64, f64))> = scene
        .cameras
        .iter()
        .map(|c| {
            let (centre, direction) = camera_centre_and_direction(c);
            (on(centre), on(centre + stroke * direction))
        })
        .collect();
    chart
        .draw_series(
            cameras
                .iter()
                .map(|&(c, tip)| PathElement::new(vec![c, tip], red.stroke_width(1))),
        )
        .map_err(|e| e.to_string())?;
    chart
        .draw_series(
            cameras
                .iter()
                .map(|&(c, _)| Circle::new(c, 3, red.filled())),
        )
        .map_err(|e| e.to_string())?
        .label(format!(
            "cameras ({}): centre and viewing direction",
            cameras.len()
        ))
        .legend(move |(x, y)| {
            EmptyElement::at((x, y))
                + PathElement::new(vec![(4, 0), (20, 0)], red.stroke_width(1))
                + Circle::new((4, 0), 3, red.filled())
        });
    draw_legend(&mut chart, SeriesLabelPosition::UpperRight)
}

impl Drawable for BalPlot<'_> {
    fn draw_on<DB: DrawingBackend>(&self, root: DrawingArea<DB, Shift>) -> Result<(), String> {
        root.fill(&WHITE).map_err(|e| e.to_string())?;
        let root = root
            .titled(&self.title, ("sans-serif", 22))
            .map_err(|e| e.to_string())?;
        let areas = root.split_evenly((1, 2));
        let axes = principal_axes(self.after);
        let (wpx, hpx) = areas[0].dim_in_pixel();
        let aspect = (wpx as f64 - 70.0).max(1.0) / (hpx as f64 - 80.0).max(1.0);
        let view = window(&[self.before, self.after], &axes, aspect);
        let panels = [("before", self.before), ("after", self.after)];
        for (area, (name, scene)) in areas.iter().zip(panels) {
            let (_, rms) = reprojection_error(scene);
            let caption = format!("{name}: RMS reprojection error {rms:.3} px");
            scene_panel(area, &caption, scene, &axes, view.clone(), self.stride())?;
        }
        root.present().map_err(|e| e.to_string())
    }
}

/// Draws a bundle adjustment scene before and after optimisation into `path` (SVG or PNG by
/// its extension), atomically: two panels side by side, each captioned with its RMS
/// reprojection error ([`reprojection_error`]), points as small dots and each camera as its
/// centre with a stroke along its viewing direction ([`camera_centre_and_direction`]) of 6%
/// of the window's width (shorter when the direction leaves the plane).
///
/// Both panels are the orthographic projection onto the two principal axes of the solved
/// scene (see `principal_axes` in the source: the points and the camera centres weighted
/// equally; world x and y for an empty scene), and share one window with square units. The
/// window spans, on each axis, the 2.5th to 97.5th percentile of the points of both scenes (the
/// few points of a BAL file far outside the bulk would otherwise squash it) widened to every
/// camera centre, raised by 15% for the legend and padded by 4% each side; points outside it are counted in the legend,
/// not drawn. At most [`BalPlot::max_points`] points per panel are drawn (every k-th), as
/// the legend says.
///
/// # Errors
/// [`PlotError`] naming `path` for an unknown extension or a failed write.
pub fn plot_bal(plot: &BalPlot<'_>, path: &Path) -> Result<(), PlotError> {
    render(plot, path, (1400, 720))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ba::{SyntheticBa, synthetic_bal};

    /// The 1%–99% range ignores one far outlier among 200 values, which min/max would not.
    #[test]
    fn quantile_range_clips_an_outlier() {
        let mut values: Vec<f64> = (0..199).map(|i| i as f64 / 198.0).collect();
        values.push(1e6);
        let (lo, hi) = quantile_range(values.iter().copied(), 0.01, 0.99).unwrap();
        assert!((0.0..0.02).contains(&lo), "{lo}");
        assert!((0.98..1.01).contains(&hi), "{hi}");
        let (min, max) = quantile_range(values.iter().copied(), 0.0, 1.0).unwrap();
        assert_eq!((min, max), (0.0, 1e6));
        // Type 7 interpolates: the median of 1, 2, 3, 4 is 2.5.
        let (m, _) = quantile_range([4.0, 1.0, f64::NAN, 3.0, 2.0].into_iter(), 0.5, 1.0).unwrap();
        assert_eq!(m, 2.5);
        assert!(quantile_range(std::iter::once(f64::NAN), 0.0, 1.0).is_none());
    }

    /// The window of a scene with one far point covers the bulk and the cameras, not the point.
    #[test]
    fn window_ignores_a_far_point() {
        let (mut scene, _) = synthetic_bal(&SyntheticBa::default());
        scene.points[0] = Vector3::new(1e4, 1e4, 1e4);
        let axes = [Vector3::x(), Vector3::y()];
        let (x, y) = window(&[&scene], &axes, 1.0);
        // Cameras on a circle of radius 6: the window spans it, padded, and no more.
        assert!(x.start < -5.9 && x.end > 5.9 && x.end < 10.0, "{x:?}");
        assert!(y.start < -5.9 && y.end > 5.9 && y.end < 10.0, "{y:?}");
    }

    /// The synthetic cameras are on a circle of radius 6 looking at the origin.
    #[test]
    fn camera_centres_and_directions_of_the_synthetic_ring() {
        let (_, truth) = synthetic_bal(&SyntheticBa::default());
        for c in &truth.cameras {
            let (centre, direction) = camera_centre_and_direction(c);
            assert!((centre.xy().norm() - 6.0).abs() < 1e-9, "{centre}");
            assert!((direction.norm() - 1.0).abs() < 1e-12);
            assert!(
                (direction + centre.normalize()).norm() < 1e-9,
                "{direction}"
            );
        }
        // The ring is in the x-y plane: the principal axes span it.
        let axes = principal_axes(&truth);
        for a in axes {
            assert!(a.z.abs() < 0.2, "{a}");
        }
    }

    /// Both formats are written, the SVG is an SVG with both captions, and an unknown
    /// extension is refused without leaving a file.
    #[test]
    fn plot_bal_writes_svg_and_png() {
        let (before, after) = synthetic_bal(&SyntheticBa::default());
        let dir = tempfile::tempdir().unwrap();
        let plot = BalPlot::new("synthetic", &before, &after);
        for name in ["scene.svg", "scene.png"] {
            let path = dir.path().join(name);
            plot_bal(&plot, &path).unwrap();
            assert!(std::fs::metadata(&path).unwrap().len() > 1000, "{name}");
        }
        let svg = std::fs::read_to_string(dir.path().join("scene.svg")).unwrap();
        assert!(svg.contains("<svg"));
        assert!(svg.contains("before: RMS") && svg.contains("after: RMS"));
        let png = std::fs::read(dir.path().join("scene.png")).unwrap();
        assert_eq!(&png[..4], b"\x89PNG");
        let bad = dir.path().join("scene.gif");
        assert!(plot_bal(&plot, &bad).is_err());
        assert!(!bad.exists());
    }
}
