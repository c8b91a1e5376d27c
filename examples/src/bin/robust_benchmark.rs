//! Reproduces the robustness experiments of Sünderhauf & Protzel (IROS 2012), Agarwal et al.
//! (ICRA 2013), Pfeifer et al. (MFI 2017), Olson & Agarwal (RSS 2012) and Yang et al. (RA-L
//! 2020) on the standard datasets: outlier loop closures added by `sextant corrupt`'s
//! generator, each robust method solved from the file's initial guess or from its edges
//! alone (`--starts edges`: the vertices dropped, so the solve starts from the spanning tree
//! of the measurements, as from an edges-only file), and scored by ATE against the ground
//! truth (or against the outlier-free optimum where there is none), precision and recall of
//! the rejected edges, iterations and time.
//!
//! ```text
//! cargo run --release -p sextant-examples --bin robust_benchmark -- \
//!     --datasets m3500 --outliers 0,10,100,1000 --seeds 10 --out examples/results/robust
//! ```
//! Writes `runs.csv` (one row per run), `summary.md` and one ATE plot per dataset and mode.

#![allow(clippy::print_stdout)]

use std::collections::BTreeMap;
use std::fs::File;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use clap::Parser;
use rayon::prelude::*;
use sextant_core::{OptimizerKind, OptimizerSpec, Options};
use sextant_manifolds::Se3;
use sextant_robust::MethodError;
use sextant_slam::SlamError;
use sextant_slam::corrupt::{CorruptOptions, OutlierInformation, OutlierMode, corrupt};
use sextant_slam::graph::PoseGraph;
use sextant_slam::init::Initialization;
use sextant_slam::io::{self, FileError, Loaded, ReadOptions};
use sextant_slam::metrics::{self, Alignment};
use sextant_slam::pipeline::{self, Job};
use sextant_slam::plot::{LineChart, PlotData, Series, plot_lines, plot_trajectories};
use sextant_slam::robust::{self, RobustMethod};

#[derive(Parser, Debug)]
struct Args {
    /// Datasets: m3500, city10000, intel, sphere2500, parking-garage.
    #[arg(long, value_delimiter = ',', default_value = "m3500")]
    datasets: Vec<String>,
    /// Methods (as `sextant optimize --robust` names them; `l2` is `none`).
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "l2,huber:1,sc,dcs:1,dce,cdce,maxmix:0.01,gnc-tls:1,gnc-gm:1"
    )]
    methods: Vec<String>,
    /// Outlier modes: random, local, group, local-group.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "random,local,group,local-group"
    )]
    modes: Vec<String>,
    /// Starts: `file` (the file's vertices) and `edges` (none: the spanning tree of the
    /// edges, as an edges-only file gives).
    #[arg(long, value_delimiter = ',', default_value = "file")]
    starts: Vec<String>,
    /// Numbers of outlier edges.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "0,10,50,100,200,500,1000"
    )]
    outliers: Vec<usize>,
    /// Seeds 0..N per setting.
    #[arg(long, default_value_t = 10)]
    seeds: u64,
    /// Group size of the grouped modes.
    #[arg(long, default_value_t = 10)]
    group_size: usize,
    /// Where the datasets are.
    #[arg(long, default_value = "../shared/datasets")]
    data_dir: PathBuf,
    /// Output directory.
    #[arg(long, default_value = "examples/results/robust")]
    out: PathBuf,
    /// Runs in parallel (each solve is single-threaded).
    #[arg(long, default_value_t = 2)]
    jobs: usize,
    /// ATE margin over the outlier-free optimum's that counts as success [m].
    #[arg(long, default_value_t = 0.1)]
    margin: f64,
    /// The optimiser: auto (the default of `sextant optimize`: lm for least squares, dogleg
    /// with robust edges), lm, dogleg or gn.
    #[arg(long, default_value = "auto")]
    optimizer: String,
}

struct Dataset {
    name: String,
    graph: PoseGraph,
    path: String,
    truth: Option<Vec<(u64, Se3)>>,
    /// The outlier-free L2 optimum.
    clean: Vec<(u64, Se3)>,
    clean_ate: f64,
    clean_seconds: f64,
}

fn files(name: &str) -> Option<(&'static str, Option<&'static str>)> {
    Some(match name {
        "m3500" => ("M3500.g2o", Some("M3500_groundtruth_poses.txt")),
        "city10000" => ("city10000.g2o", Some("city10000_groundtruth_poses.txt")),
        "intel" => ("intel.g2o", None),
        "sphere2500" => ("sphere2500.g2o", Some("sphere2500_groundtruth_poses.g2o")),
        "parking-garage" => ("parking-garage.g2o", None),
        _ => return None,
    })
}

fn mode(name: &str) -> Result<OutlierMode, SlamError> {
    Ok(match name {
        "random" => OutlierMode::Random,
        "local" => OutlierMode::Local,
        "group" => OutlierMode::Group,
        "local-group" => OutlierMode::LocalGroup,
        other => {
            return Err(SlamError::InvalidOption {
                option: "--modes",
                value: other.to_string(),
                reason: "expected random, local, group or local-group".into(),
            });
        }
    })
}

/// Whether the start `name` keeps the file's vertices (`file`) or drops them (`edges`).
fn keeps_vertices(name: &str) -> Result<bool, SlamError> {
    match name {
        "file" => Ok(true),
        "edges" => Ok(false),
        other => Err(SlamError::InvalidOption {
            option: "--starts",
            value: other.to_string(),
            reason: "expected file or edges".into(),
        }),
    }
}

fn method(name: &str) -> Result<RobustMethod, SlamError> {
    let name = if name == "l2" { "none" } else { name };
    name.parse()
        .map_err(|e: MethodError| SlamError::InvalidOption {
            option: "--methods",
            value: name.to_string(),
            reason: e.to_string(),
        })
}

/// The pipeline's job for `m` with the optimiser `name`: from the file's guess, and
/// single-threaded (each run is one job of a parallel sweep).
fn job(m: RobustMethod, name: &str) -> Result<Job, SlamError> {
    let kind = match name {
        "auto" => None,
        "dogleg" => Some(OptimizerKind::Dogleg),
        "lm" => Some(OptimizerKind::LevenbergMarquardt),
        "gn" => Some(OptimizerKind::GaussNewton),
        other => {
            return Err(SlamError::InvalidOption {
                option: "--optimizer",
                value: other.to_string(),
                reason: "expected auto, dogleg, lm or gn".into(),
            });
        }
    };
    Ok(Job {
        init: Initialization::File,
        robust: m,
        optimizer: OptimizerSpec {
            kind: kind.unwrap_or_default(),
            options: Options {
                num_threads: 1,
                max_iterations: 300,
                ..Default::default()
            },
            ..Default::default()
        },
        optimizer_named: kind.is_some(),
        ..Default::default()
    })
}

struct Outcome {
    poses: Vec<(u64, Se3)>,
    iterations: usize,
    seconds: f64,
    rejected: Vec<usize>,
}

/// `graph` solved by `sextant optimize --init file --robust m` with the optimiser `opt`.
fn solve(graph: &PoseGraph, path: &str, m: RobustMethod, opt: &str) -> Result<Outcome, SlamError> {
    let loaded = Loaded {
        graph: graph.clone(),
        warnings: Vec::new(),
        repaired_information: 0,
    };
    let out = pipeline::run(&loaded, path, &job(m, opt)?, None)?;
    Ok(Outcome {
        poses: io::trajectory(&out.solution),
        iterations: out.report.iterations,
        seconds: out.report.solve_seconds,
        rejected: out.report.rejected,
    })
}

fn ate(estimate: &[(u64, Se3)], reference: &[(u64, Se3)], three_d: bool) -> Result<f64, SlamError> {
    let (e, t) = metrics::matched(estimate, reference);
    let align = if three_d {
        Alignment::Se3
    } else {
        Alignment::Se2
    };
    Ok(metrics::evaluate(&e, &t, align)?.ate.rmse)
}

fn load(args: &Args, name: &str) -> Result<Dataset, SlamError> {
    let (file, gt) = files(name).ok_or_else(|| SlamError::InvalidOption {
        option: "--datasets",
        value: name.to_string(),
        reason: "expected m3500, city10000, intel, sphere2500 or parking-garage".into(),
    })?;
    let path = args.data_dir.join(file);
    let graph = io::read_graph(&path, &ReadOptions::default())?.graph;
    let truth = match gt {
        Some(g) => Some(io::read_trajectory(&args.data_dir.join(g))?),
        None => None,
    };
    let path = path.display().to_string();
    let clean = solve(&graph, &path, RobustMethod::None, &args.optimizer)?;
    let three_d = graph.is_3d();
    let clean_ate = match &truth {
        Some(t) => ate(&clean.poses, t, three_d)?,
        None => 0.0,
    };
    println!(
        "{name}: {} poses, {} edges; outlier-free L2 optimum: ATE {clean_ate:.4} m, {} iterations, {:.3} s",
        graph.vertices.len(),
        graph.edges.len(),
        clean.iterations,
        clean.seconds
    );
    Ok(Dataset {
        name: name.to_string(),
        graph,
        path,
        truth,
        clean: clean.poses,
        clean_ate,
        clean_seconds: clean.seconds,
    })
}

#[derive(Clone, Debug)]
struct Row {
    dataset: String,
    start: String,
    method: String,
    mode: String,
    outliers: usize,
    seed: u64,
    ate: f64,
    success: bool,
    precision: f64,
    recall: f64,
    iterations: usize,
    seconds: f64,
    time_ratio: f64,
}

/// One run's setting: dataset, start, method, outlier mode, outliers and seed.
type Setting = (usize, String, String, String, usize, u64);

fn run_one(d: &Dataset, setting: &Setting, args: &Args) -> Result<Row, SlamError> {
    let (_, start, m, mode_name, outliers, seed) = setting;
    let (outliers, seed) = (*outliers, *seed);
    let mut corrupted = corrupt(
        &d.graph,
        &CorruptOptions {
            outliers,
            mode: mode(mode_name)?,
            group_size: args.group_size,
            information: OutlierInformation::Copy,
            seed,
            switchable: false,
        },
    )?;
    if !keeps_vertices(start)? {
        corrupted.graph.vertices.clear();
    }
    let out = solve(&corrupted.graph, &d.path, method(m)?, &args.optimizer)?;
    let three_d = d.graph.is_3d();
    let (value, success) = match &d.truth {
        Some(t) => {
            let a = ate(&out.poses, t, three_d)?;
            (a, a <= d.clean_ate + args.margin)
        }
        None => {
            let a = ate(&out.poses, &d.clean, three_d)?;
            (a, a <= args.margin)
        }
    };
    let (precision, recall) = robust::precision_recall(&out.rejected, &corrupted.outliers);
    Ok(Row {
        dataset: d.name.clone(),
        start: start.clone(),
        method: m.to_string(),
        mode: mode_name.to_string(),
        outliers,
        seed,
        ate: value,
        success,
        precision,
        recall,
        iterations: out.iterations,
        seconds: out.seconds,
        time_ratio: out.seconds / d.clean_seconds.max(1e-9),
    })
}

fn mean(v: impl Iterator<Item = f64>) -> f64 {
    let (s, n) = v.fold((0.0, 0usize), |(s, n), x| (s + x, n + 1));
    if n == 0 { f64::NAN } else { s / n as f64 }
}

fn summary(rows: &[Row], datasets: &[Dataset], out: &Path) -> Result<(), SlamError> {
    let mut md = String::new();
    md.push_str("# Robust back-ends: measured\n\nGenerated by `robust_benchmark` (every run solved single-threaded by the optimiser named in the command, `auto` being `sextant optimize`'s default: Levenberg-Marquardt for least squares, Dogleg with robust edges; from the start in the `start` column: `file`, the file's initial guess, or `edges`, the spanning tree of the edges alone); one row per start, method, outlier mode and number of outliers, over the seeds run. `success` is the share of runs whose ATE is within the margin of the outlier-free optimum's; P/R are the mean precision and recall of the rejected edges (scale < 0.5); `time×` is the mean solve time over the outlier-free L2 solve's.\n\n");
    for d in datasets {
        md.push_str(&format!(
            "## {}\n\nOutlier-free L2 optimum: ATE {:.4} m{} in {:.3} s.\n\n| start | method | mode | outliers | runs | success | mean ATE [m] | P | R | iterations | time× |\n|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|\n",
            d.name,
            d.clean_ate,
            if d.truth.is_some() { "" } else { " (no ground truth: ATE against the outlier-free optimum)" },
            d.clean_seconds
        ));
        let mut groups: BTreeMap<(String, String, String, usize), Vec<&Row>> = BTreeMap::new();
        for r in rows.iter().filter(|r| r.dataset == d.name) {
            groups
                .entry((
                    r.start.clone(),
                    r.method.clone(),
                    r.mode.clone(),
                    r.outliers,
                ))
                .or_default()
                .push(r);
        }
        for ((start, m, mode, n), g) in &groups {
            md.push_str(&format!(
                "| {start} | {m} | {mode} | {n} | {} | {:.0}% | {:.4} | {:.3} | {:.3} | {:.1} | {:.2} |\n",
                g.len(),
                100.0 * g.iter().filter(|r| r.success).count() as f64 / g.len() as f64,
                mean(g.iter().map(|r| r.ate)),
                mean(g.iter().map(|r| r.precision)),
                mean(g.iter().map(|r| r.recall)),
                mean(g.iter().map(|r| r.iterations as f64)),
                mean(g.iter().map(|r| r.time_ratio)),
            ));
        }
        md.push('\n');
        // One ATE plot per start and mode: mean ATE against the number of outliers, one line
        // per method.
        let panels: std::collections::BTreeSet<(&str, &str)> = groups
            .keys()
            .map(|k| (k.0.as_str(), k.2.as_str()))
            .collect();
        for (start, mode) in panels {
            let mut by_method: BTreeMap<&str, Vec<(f64, f64)>> = BTreeMap::new();
            for ((s, m, md_, n), g) in &groups {
                if s == start && md_ == mode {
                    by_method
                        .entry(m.as_str())
                        .or_default()
                        .push((*n as f64, mean(g.iter().map(|r| r.ate))));
                }
            }
            let chart = LineChart {
                title: format!("{}: ATE against outliers ({mode}, from {start})", d.name),
                x_label: "outlier loop closures".into(),
                y_label: "mean ATE RMSE [m]".into(),
                series: by_method
                    .into_iter()
                    .map(|(name, points)| Series {
                        name: name.to_string(),
                        points,
                        band: None,
                    })
                    .collect(),
                log_x: false,
            };
            let file = match start {
                "file" => format!("{}_{mode}_ate.svg", d.name),
                _ => format!("{}_{start}_{mode}_ate.svg", d.name),
            };
            plot_lines(&chart, &out.join(file))?;
        }
    }
    io::write_atomically(&out.join("summary.md"), |w: &mut dyn Write| {
        w.write_all(md.as_bytes())
    })?;
    Ok(())
}

/// The pictures of Sünderhauf's Fig. 1: L2 bent by 100 random outliers, SC unbent.
fn pictures(d: &Dataset, out: &Path, opt: &str) -> Result<(), SlamError> {
    let corrupted = corrupt(
        &d.graph,
        &CorruptOptions {
            outliers: 100,
            seed: 0,
            ..Default::default()
        },
    )?;
    let before: Vec<[f64; 3]> = io::trajectory(&d.graph.vertices)
        .iter()
        .map(|(_, p)| (*p.translation()).into())
        .collect();
    let index: BTreeMap<u64, usize> = d
        .graph
        .vertices
        .keys()
        .enumerate()
        .map(|(i, id)| (*id, i))
        .collect();
    let loops: Vec<(usize, usize)> = corrupted
        .graph
        .loop_closures()
        .filter_map(|e| Some((*index.get(&e.from)?, *index.get(&e.to)?)))
        .collect();
    for (name, m) in [
        ("l2", RobustMethod::None),
        ("sc", RobustMethod::Switchable(1.0)),
    ] {
        let o = solve(&corrupted.graph, &d.path, m, opt)?;
        let after: Vec<[f64; 3]> = o
            .poses
            .iter()
            .map(|(_, p)| (*p.translation()).into())
            .collect();
        let data = PlotData {
            title: format!("{}, 100 random outliers, {name}", d.name),
            before: before.clone(),
            after,
            truth: None,
            loops: loops.clone(),
            three_d: d.graph.is_3d(),
        };
        plot_trajectories(
            &data,
            &out.join(format!("{}_100_random_{name}.svg", d.name)),
        )?;
    }
    Ok(())
}

fn main() {
    let args = Args::parse();
    if let Err(e) = run(&args) {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}

fn run(args: &Args) -> Result<(), SlamError> {
    std::fs::create_dir_all(&args.out).map_err(|e| FileError::io(&args.out, "cannot create", e))?;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(args.jobs.max(1))
        .build()
        .map_err(|e| SlamError::InvalidOption {
            option: "--jobs",
            value: args.jobs.to_string(),
            reason: e.to_string(),
        })?;
    let datasets = args
        .datasets
        .iter()
        .map(|d| load(args, d))
        .collect::<Result<Vec<_>, _>>()?;
    let csv_path = args.out.join("runs.csv");
    let csv = Mutex::new(
        File::create(&csv_path).map_err(|e| FileError::io(&csv_path, "cannot create", e))?,
    );
    if let Ok(mut f) = csv.lock() {
        let _ = writeln!(
            f,
            "dataset,start,method,mode,outliers,seed,ate_rmse,success,precision,recall,iterations,seconds,time_ratio"
        );
    }
    for start in &args.starts {
        keeps_vertices(start)?;
    }
    let mut jobs: Vec<Setting> = Vec::new();
    for (di, _) in datasets.iter().enumerate() {
        for start in &args.starts {
            for mode in &args.modes {
                for &n in &args.outliers {
                    for seed in 0..args.seeds {
                        for m in &args.methods {
                            jobs.push((di, start.clone(), m.clone(), mode.clone(), n, seed));
                        }
                    }
                }
            }
        }
    }
    let total = jobs.len();
    let done = std::sync::atomic::AtomicUsize::new(0);
    let rows: Vec<Row> = pool.install(|| {
        jobs.par_iter()
            .filter_map(|setting| {
                let (di, start, m, mode, n, seed) = setting;
                let d = &datasets[*di];
                match run_one(d, setting, args) {
                    Ok(r) => {
                        if let Ok(mut f) = csv.lock() {
                            let _ = writeln!(
                                f,
                                "{},{},{},{},{},{},{:.6},{},{:.4},{:.4},{},{:.4},{:.3}",
                                r.dataset,
                                r.start,
                                r.method,
                                r.mode,
                                r.outliers,
                                r.seed,
                                r.ate,
                                r.success,
                                r.precision,
                                r.recall,
                                r.iterations,
                                r.seconds,
                                r.time_ratio
                            );
                        }
                        let k = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
                        if k.is_multiple_of(50) || k == total {
                            eprintln!("{k}/{total} runs");
                        }
                        Some(r)
                    }
                    Err(e) => {
                        eprintln!("{} from {start}: {m} {mode} {n} seed {seed}: {e}", d.name);
                        None
                    }
                }
            })
            .collect()
    });
    summary(&rows, &datasets, &args.out)?;
    if let Some(d) = datasets.iter().find(|d| d.name == "m3500") {
        pictures(d, &args.out, &args.optimizer)?;
    }
    println!(
        "{} runs; wrote {} and summary.md",
        rows.len(),
        csv_path.display()
    );
    Ok(())
}
