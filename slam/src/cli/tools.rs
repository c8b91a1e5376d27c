//! `sextant evaluate`, `sextant corrupt` and `sextant generate`.

use std::path::PathBuf;

use clap::ValueEnum;
use sextant_slam::SlamError;
use sextant_slam::ba::{SyntheticBa, synthetic_bal};
use sextant_slam::corrupt::{
    CorruptOptions, DEFAULT_GROUP_SIZE, OutlierInformation, OutlierMode, corrupt, outliers_path,
    write_outliers,
};
use sextant_slam::graph::{PoseGraph, Vertex};
use sextant_slam::io::bal::write_bal;
use sextant_slam::io::{self, ReadOptions};
use sextant_slam::metrics::{Alignment, TrajectoryErrors, evaluate, matched};
use sextant_slam::pipeline::graph_format;
use sextant_slam::synthetic::{
    CarOptions, GridOptions, ManhattanOptions, car_route, grid, manhattan,
};

use crate::{load, print_json, print_text};

#[derive(Clone, Copy, ValueEnum)]
enum AlignArg {
    None,
    Se2,
    Se3,
    Sim3,
}

#[derive(Clone, Copy, ValueEnum)]
enum ModeArg {
    Random,
    Local,
    Group,
    LocalGroup,
}

#[derive(clap::Args)]
pub struct CorruptArgs {
    /// The pose graph (.g2o or .graph; the content decides when the extension does not).
    input: PathBuf,
    /// How many outlier edges to add (a group of G counts G; the last group is cut to fit).
    #[arg(long)]
    outliers: usize,
    /// Where they go: both ends uniform (random), at most 20 poses apart (local), or groups of
    /// consecutive edges placed either way (group, local-group).
    #[arg(long, value_enum)]
    mode: ModeArg,
    /// The number of edges in a group (group and local-group modes).
    #[arg(long, default_value_t = DEFAULT_GROUP_SIZE)]
    group_size: usize,
    /// The outliers' information: `diag:V` for V·I, or `copy` for the first loop closure's.
    #[arg(long, default_value = "copy")]
    information: OutlierInformation,
    /// The seed of the random numbers (the same seed gives the same file).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Make every loop closure switchable (Vertigo's VERTEX_SWITCH, EDGE_SWITCH_PRIOR and
    /// EDGE_SE2_SWITCHABLE / EDGE_SE3_SWITCHABLE records).
    #[arg(long)]
    switchable: bool,
    /// Where to write the graph with the outliers (g2o; TORO for .graph); the outliers' edge
    /// indices go to OUTPUT.outliers.
    #[arg(short, long)]
    output: PathBuf,
}

#[derive(clap::Args)]
pub struct EvaluateArgs {
    /// The estimate (g2o, TORO, or "x y θ" lines).
    estimate: PathBuf,
    /// The ground truth, in the same forms.
    #[arg(long)]
    ground_truth: PathBuf,
    /// How to align the estimate before the absolute error.
    #[arg(long, value_enum, default_value = "se3")]
    align: AlignArg,
    /// Print JSON instead of a table.
    #[arg(long)]
    json: bool,
}

/// Runs `sextant evaluate`.
pub fn evaluate_command(args: EvaluateArgs) -> Result<(), SlamError> {
    let est = io::read_trajectory(&args.estimate)?;
    let truth = io::read_trajectory(&args.ground_truth)?;
    let (e, t) = matched(&est, &truth);
    let align = match args.align {
        AlignArg::None => Alignment::None,
        AlignArg::Se2 => Alignment::Se2,
        AlignArg::Se3 => Alignment::Se3,
        AlignArg::Sim3 => Alignment::Sim3,
    };
    let errors: TrajectoryErrors = evaluate(&e, &t, align)?;
    let row = |s: &sextant_slam::metrics::Stats| serde_json::json!({"rmse": s.rmse, "mean": s.mean, "median": s.median, "max": s.max});
    if args.json {
        print_json(&serde_json::json!({
            "poses": errors.ate.count,
            "ate": row(&errors.ate),
            "rpe_translation": row(&errors.rpe_translation),
            "rpe_rotation": row(&errors.rpe_rotation),
            "alignment_scale": errors.alignment.scale,
        }));
    } else {
        let table = format!(
            "{} poses matched\n{:<22} {:>12} {:>12} {:>12} {:>12}\n{}\n{}\n{}",
            errors.ate.count,
            "",
            "rmse",
            "mean",
            "median",
            "max",
            stats_line("ATE [m]", &errors.ate),
            stats_line("RPE translation [m]", &errors.rpe_translation),
            stats_line("RPE rotation [rad]", &errors.rpe_rotation)
        );
        print_text(&table);
    }
    Ok(())
}

/// Runs `sextant corrupt`.
pub fn corrupt_command(args: CorruptArgs) -> Result<(), SlamError> {
    let name = args.input.display().to_string();
    let loaded = load(&args.input, &ReadOptions::default())?;
    let mode = match args.mode {
        ModeArg::Random => OutlierMode::Random,
        ModeArg::Local => OutlierMode::Local,
        ModeArg::Group => OutlierMode::Group,
        ModeArg::LocalGroup => OutlierMode::LocalGroup,
    };
    let opts = CorruptOptions {
        outliers: args.outliers,
        mode,
        group_size: args.group_size,
        information: args.information,
        seed: args.seed,
        switchable: args.switchable,
    };
    let spoiled = corrupt(&loaded.graph, &opts)?;
    io::write_graph(&spoiled.graph, &args.output, graph_format(&args.output))?;
    let sidecar = outliers_path(&args.output);
    write_outliers(&sidecar, &spoiled.outliers)?;
    let groups = if mode.is_grouped() {
        format!(", groups of {}", opts.group_size)
    } else {
        String::new()
    };
    eprintln!(
        "{name}: added {} outlier edges ({mode}{groups}, information {}, seed {}) to its {} \
         edges",
        spoiled.outliers.len(),
        opts.information,
        opts.seed,
        loaded.graph.edges.len(),
    );
    let switches = if opts.switchable {
        format!(", {} switches", spoiled.graph.switches.len())
    } else {
        String::new()
    };
    eprintln!(
        "wrote {} ({} edges{switches}); the outliers' edge indices are in {}",
        args.output.display(),
        spoiled.graph.edges.len(),
        sidecar.display()
    );
    Ok(())
}

fn stats_line(name: &str, s: &sextant_slam::metrics::Stats) -> String {
    format!(
        "{name:<22} {:>12.6} {:>12.6} {:>12.6} {:>12.6}",
        s.rmse, s.mean, s.median, s.max
    )
}

#[derive(Clone, Copy, ValueEnum)]
enum WorldArg {
    /// A square lattice (3D: stacked layers of one) swept row by row, each pose closing
    /// loops to its visited neighbours: about 2N edges (3D with 4 layers: 2.7N), for scale
    /// benchmarks.
    Grid,
    /// Olson's Manhattan world: random turns on a 1 m grid, loop closures to earlier visits.
    Manhattan,
    /// A KITTI-like car route: edges only, metres of drift, few strong loop closures.
    CarRoute,
    /// A bundle adjustment problem in BAL: cameras on a circle looking at points in a
    /// cube, noisy observations, a perturbed start (`sextant_slam::ba::synthetic_bal`).
    Bal,
}

#[derive(clap::Args)]
pub struct GenerateArgs {
    /// The kind of world.
    #[arg(value_enum)]
    world: WorldArg,
    /// Number of poses (pose graphs).
    #[arg(long, default_value_t = 10_000)]
    poses: usize,
    /// Number of cameras (bal).
    #[arg(long, required_if_eq("world", "bal"))]
    cameras: Option<usize>,
    /// Number of points (bal).
    #[arg(long, required_if_eq("world", "bal"))]
    points: Option<usize>,
    /// The cameras that see each point (bal).
    #[arg(long, default_value_t = SyntheticBa::default().views_per_point)]
    views_per_point: usize,
    /// The arc, in degrees, over which each point's cameras spread, drawn at random within
    /// it (bal; 0: consecutive cameras). A fixed arc keeps a point's baseline the same at any
    /// number of cameras.
    #[arg(long, default_value_t = 0.0, value_name = "DEGREES")]
    view_arc: f64,
    /// A 3D grid of SE(3) poses (grid only).
    #[arg(long)]
    three_d: bool,
    /// The layers of a 3D grid (a cube: as many as its side).
    #[arg(long, default_value_t = 4)]
    layers: usize,
    /// The seed of the noise (the same seed gives the same file).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Where to write the graph (g2o; TORO for .graph), or the BAL problem's start.
    #[arg(short, long)]
    output: PathBuf,
    /// Where to write the true poses, as a graph of vertices only; for bal, the true cameras
    /// and points with the same observations.
    #[arg(long)]
    ground_truth: Option<PathBuf>,
}

/// Runs `sextant generate`.
pub fn generate_command(args: GenerateArgs) -> Result<(), SlamError> {
    let (graph, truth) = match args.world {
        WorldArg::Bal => return generate_bal(&args),
        _ if args.poses == 0 => {
            return Err(SlamError::InvalidOption {
                option: "--poses",
                value: "0".into(),
                reason: "a graph needs at least one pose".into(),
            });
        }
        WorldArg::Grid => grid(&GridOptions {
            poses: args.poses,
            three_d: args.three_d,
            layers: args.layers,
            seed: args.seed,
            ..GridOptions::default()
        }),
        WorldArg::Manhattan => planar(manhattan(&ManhattanOptions {
            poses: args.poses,
            seed: args.seed,
            ..ManhattanOptions::default()
        })),
        WorldArg::CarRoute => planar(car_route(&CarOptions {
            poses: args.poses,
            seed: args.seed,
            ..CarOptions::default()
        })),
    };
    io::write_graph(&graph, &args.output, graph_format(&args.output))?;
    if let Some(path) = &args.ground_truth {
        let mut gt = PoseGraph::new();
        gt.vertices
            .extend(truth.into_iter().enumerate().map(|(i, v)| (i as u64, v)));
        io::write_graph(&gt, path, graph_format(path))?;
    }
    eprintln!(
        "wrote {} ({} poses, {} edges)",
        args.output.display(),
        args.poses,
        graph.edges.len()
    );
    Ok(())
}

/// `sextant generate bal`: the start to `--output`, the truth to `--ground-truth`.
fn generate_bal(args: &GenerateArgs) -> Result<(), SlamError> {
    let options = SyntheticBa {
        cameras: args.cameras.unwrap_or_default(),
        points: args.points.unwrap_or_default(),
        views_per_point: args.views_per_point,
        view_arc: args.view_arc.to_radians(),
        seed: args.seed,
        ..SyntheticBa::default()
    };
    options.validate()?;
    let (start, truth) = synthetic_bal(&options);
    write_bal(&start, &args.output)?;
    if let Some(path) = &args.ground_truth {
        write_bal(&truth, path)?;
    }
    eprintln!(
        "wrote {} ({} cameras, {} points, {} observations)",
        args.output.display(),
        start.cameras.len(),
        start.points.len(),
        start.observations.len()
    );
    Ok(())
}

/// A planar world's graph with its true poses as vertices.
fn planar((graph, truth): (PoseGraph, Vec<sextant_manifolds::Se2>)) -> (PoseGraph, Vec<Vertex>) {
    (graph, truth.into_iter().map(Vertex::Se2).collect())
}
