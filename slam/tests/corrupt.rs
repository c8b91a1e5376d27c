#![allow(clippy::unwrap_used, clippy::expect_used)]
//! The outlier generator (`sextant_slam::corrupt`, `sextant corrupt`): counts, placement,
//! noise statistics, determinism, switchable output, the outlier list and the command line.

use std::collections::HashSet;
mod program;

use std::path::{Path, PathBuf};

use nalgebra::{DMatrix, Vector3};
use sextant_manifolds::{LieGroup, Manifold, Se3};
use sextant_slam::SlamError;
use sextant_slam::corrupt::{
    CorruptError, CorruptOptions, Corrupted, LOCAL_WINDOW, OUTLIERS_HEADER, OutlierInformation,
    OutlierMode, ROTATION_SIGMA, TRANSLATION_SIGMA, corrupt, outliers_path, read_outliers,
    write_outliers,
};
use sextant_slam::graph::{Edge, Measurement, PoseGraph, PoseGraphError, RobustTag, Vertex};
use sextant_slam::io::{FileErrorKind, Format, ReadOptions, read_graph, write_graph_to};
use sextant_slam::synthetic::{ManhattanOptions, manhattan};

use program::{data, sextant, text};

const MODES: [OutlierMode; 4] = [
    OutlierMode::Random,
    OutlierMode::Local,
    OutlierMode::Group,
    OutlierMode::LocalGroup,
];

/// The demo world as shipped in `data/`: 1000 poses with ids 0..999, so pose index = id. Read
/// from the file rather than generated, so that it writes and reads back bit for bit.
fn world() -> PoseGraph {
    read_graph(&data("manhattan1000.g2o"), &ReadOptions::default())
        .unwrap()
        .graph
}

fn small_world(poses: usize) -> PoseGraph {
    manhattan(&ManhattanOptions {
        poses,
        ..ManhattanOptions::default()
    })
    .0
}

/// A straight 3D chain of odometry only (no loop closure).
fn chain_3d(poses: u64) -> PoseGraph {
    let mut g = PoseGraph::new();
    let step = Se3::from_parts(
        <sextant_manifolds::So3 as LieGroup>::exp(&Vector3::new(0.0, 0.0, 0.1)),
        Vector3::new(1.0, 0.0, 0.0),
    );
    let mut x = Se3::identity();
    let info = DMatrix::from_diagonal(&nalgebra::DVector::from_row_slice(&[
        10.0, 10.0, 10.0, 40.0, 40.0, 40.0,
    ]));
    for id in 0..poses {
        // Renormalised, so that the quaternions read back exactly as written.
        g.vertices.insert(id, Vertex::Se3(x.renormalised()));
        if id + 1 < poses {
            g.edges
                .push(Edge::new(id, id + 1, Measurement::Se3(step), info.clone()));
        }
        x = x.compose(&step);
    }
    g
}

fn options(outliers: usize, mode: OutlierMode) -> CorruptOptions {
    CorruptOptions {
        outliers,
        mode,
        ..CorruptOptions::default()
    }
}

fn outlier_edges(c: &Corrupted) -> Vec<&Edge> {
    c.outliers.iter().map(|&k| &c.graph.edges[k]).collect()
}

/// The outliers cut into runs that share one measurement: the groups.
fn groups(c: &Corrupted) -> Vec<Vec<&Edge>> {
    let mut out: Vec<Vec<&Edge>> = Vec::new();
    for e in outlier_edges(c) {
        match out.last_mut() {
            Some(g) if g[0].measurement == e.measurement => g.push(e),
            _ => out.push(vec![e]),
        }
    }
    out
}

fn unordered(e: &Edge) -> (u64, u64) {
    (e.from.min(e.to), e.from.max(e.to))
}

fn text_of(g: &PoseGraph) -> String {
    let mut out = Vec::new();
    write_graph_to(g, &mut out, "out.g2o", Format::G2o).unwrap();
    String::from_utf8(out).unwrap()
}

fn corrupt_error(graph: &PoseGraph, opts: &CorruptOptions) -> CorruptError {
    match corrupt(graph, opts) {
        Err(SlamError::Corrupt(e)) => e,
        Err(e) => panic!("not a CorruptError: {e}"),
        Ok(c) => panic!("expected an error, got {} outliers", c.outliers.len()),
    }
}

fn std_dev(values: &[f64]) -> f64 {
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n;
    (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt()
}

#[test]
fn adds_exactly_n_edges_in_every_mode() {
    let g = world();
    let before = g.edges.len();
    for mode in MODES {
        for n in [0, 1, 9, 37, 40] {
            let c = corrupt(&g, &options(n, mode)).unwrap();
            assert_eq!(c.graph.edges.len(), before + n, "{mode} {n}");
            assert_eq!(c.outliers, (before..before + n).collect::<Vec<_>>());
            assert_eq!(
                c.graph.edges[..before],
                g.edges[..],
                "the input edges come first"
            );
            let sizes: Vec<usize> = groups(&c).iter().map(Vec::len).collect();
            let want: Vec<usize> = if mode.is_grouped() {
                // Groups of 10, the last one cut to hit n.
                (0..n.div_ceil(10)).map(|k| (n - 10 * k).min(10)).collect()
            } else {
                vec![1; n]
            };
            assert_eq!(sizes, want, "{mode} {n}");
        }
    }
    let c = corrupt(
        &g,
        &CorruptOptions {
            group_size: 4,
            ..options(10, OutlierMode::Group)
        },
    )
    .unwrap();
    let sizes: Vec<usize> = groups(&c).iter().map(Vec::len).collect();
    assert_eq!(sizes, vec![4, 4, 2]);
}

#[test]
fn local_outliers_are_at_most_20_poses_apart() {
    let g = world();
    for mode in [OutlierMode::Local, OutlierMode::LocalGroup] {
        let c = corrupt(&g, &options(500, mode)).unwrap();
        let gaps: Vec<u64> = outlier_edges(&c).iter().map(|e| e.to - e.from).collect();
        assert!(
            gaps.iter().all(|&d| (2..=LOCAL_WINDOW as u64).contains(&d)),
            "{mode}: {gaps:?}"
        );
        if mode == OutlierMode::Local {
            // Every allowed gap turns up among 500 draws.
            let seen: HashSet<u64> = gaps.iter().copied().collect();
            assert_eq!(seen.len(), LOCAL_WINDOW - 1, "{seen:?}");
        }
    }
    // Random ones reach much further.
    let c = corrupt(&g, &options(500, OutlierMode::Random)).unwrap();
    assert!(outlier_edges(&c).iter().any(|e| e.to - e.from > 200));
}

#[test]
fn groups_are_consecutive_and_share_one_measurement() {
    let g = world();
    for mode in [OutlierMode::Group, OutlierMode::LocalGroup] {
        let c = corrupt(&g, &options(200, mode)).unwrap();
        let groups = groups(&c);
        assert_eq!(groups.len(), 20, "{mode}: one measurement per group");
        for group in groups {
            let (i, j) = (group[0].from, group[0].to);
            for (k, e) in group.iter().enumerate() {
                assert_eq!((e.from, e.to), (i + k as u64, j + k as u64), "{mode}");
                assert_eq!(e.measurement, group[0].measurement);
                assert_eq!(e.information, group[0].information);
            }
        }
    }
}

#[test]
fn outliers_are_never_odometry_like_nor_duplicates() {
    let g = world();
    let existing: HashSet<(u64, u64)> = g.edges.iter().map(unordered).collect();
    for mode in MODES {
        let c = corrupt(&g, &options(400, mode)).unwrap();
        let mut seen = HashSet::new();
        for e in outlier_edges(&c) {
            assert!(
                e.from < e.to && e.to - e.from >= 2,
                "{mode}: {} → {}",
                e.from,
                e.to
            );
            assert!(!c.graph.is_odometry(e));
            assert!(!existing.contains(&unordered(e)), "{mode}: repeats an edge");
            assert!(seen.insert(unordered(e)), "{mode}: repeats an outlier");
            assert!(e.to < 1000, "{mode}: beyond the last pose");
        }
    }
    // Filling a small graph to the last free pair still never repeats one.
    let small = small_world(30);
    let taken: HashSet<(u64, u64)> = small.edges.iter().map(unordered).collect();
    let free = (0..30u64)
        .flat_map(|i| (i + 2..30).map(move |j| (i, j)))
        .filter(|p| !taken.contains(p))
        .count();
    let c = corrupt(&small, &options(free, OutlierMode::Random)).unwrap();
    let all: HashSet<(u64, u64)> = c.graph.edges.iter().map(unordered).collect();
    assert_eq!(all.len(), c.graph.edges.len(), "no pair twice");
    assert_eq!(c.outliers.len(), free);
    match corrupt_error(&small, &options(free + 1, OutlierMode::Random)) {
        CorruptError::TooManyOutliers {
            requested,
            possible,
            ..
        } => assert_eq!((requested, possible), (free + 1, free)),
        e => panic!("{e}"),
    }
}

#[test]
fn the_same_seed_gives_the_same_file_and_another_seed_another() {
    let g = world();
    for mode in MODES {
        let opts = CorruptOptions {
            seed: 7,
            switchable: true,
            ..options(30, mode)
        };
        let a = text_of(&corrupt(&g, &opts).unwrap().graph);
        let b = text_of(&corrupt(&g, &opts).unwrap().graph);
        assert_eq!(a, b, "{mode}");
        let other = CorruptOptions { seed: 8, ..opts };
        let c = text_of(&corrupt(&g, &other).unwrap().graph);
        assert_ne!(a, c, "{mode}");
    }
}

#[test]
fn random_2d_outliers_have_vertigo_statistics() {
    let c = corrupt(&world(), &options(2000, OutlierMode::Random)).unwrap();
    let (mut x, mut y, mut theta) = (Vec::new(), Vec::new(), Vec::new());
    for e in outlier_edges(&c) {
        let Measurement::Se2(z) = e.measurement else {
            panic!("{:?}", e.measurement)
        };
        x.push(z.translation().x);
        y.push(z.translation().y);
        theta.push(z.angle());
    }
    for (name, v, sigma) in [
        ("x", &x, TRANSLATION_SIGMA),
        ("y", &y, TRANSLATION_SIGMA),
        ("θ", &theta, ROTATION_SIGMA),
    ] {
        let s = std_dev(v);
        assert!(
            (s - sigma).abs() < 0.1 * sigma,
            "σ_{name} = {s}, want {sigma}"
        );
        let mean = v.iter().sum::<f64>() / v.len() as f64;
        assert!(mean.abs() < 0.1 * sigma, "mean {name} = {mean}");
    }
    assert!((ROTATION_SIGMA - 10f64.to_radians()).abs() < 1e-15);
    assert_eq!(TRANSLATION_SIGMA, 0.3);
}

#[test]
fn random_3d_outliers_are_small_rotations_and_copy_the_first_edge() {
    let g = chain_3d(300);
    let c = corrupt(&g, &options(2000, OutlierMode::Random)).unwrap();
    let mut t = [Vec::new(), Vec::new(), Vec::new()];
    let mut phi = [Vec::new(), Vec::new(), Vec::new()];
    for e in outlier_edges(&c) {
        let Measurement::Se3(z) = e.measurement else {
            panic!("{:?}", e.measurement)
        };
        // No loop closure to copy: the first edge's information.
        assert_eq!(e.information, g.edges[0].information);
        let log = z.rotation().log();
        for k in 0..3 {
            t[k].push(z.translation()[k]);
            phi[k].push(log[k]);
        }
    }
    for k in 0..3 {
        let st = std_dev(&t[k]);
        let sr = std_dev(&phi[k]);
        assert!((st - 0.3).abs() < 0.03, "σ_t{k} = {st}");
        assert!(
            (sr - ROTATION_SIGMA).abs() < 0.1 * ROTATION_SIGMA,
            "σ_φ{k} = {sr}"
        );
    }
    // The quaternions are unit and read back as written, in g2o's order.
    let back = sextant_slam::io::parse_graph(
        &text_of(&c.graph),
        "out.g2o",
        Format::G2o,
        &ReadOptions::default(),
    )
    .unwrap();
    assert!(back.warnings.is_empty(), "{:?}", back.warnings);
    assert!(back.graph.vertices == c.graph.vertices, "vertices differ");
    assert!(back.graph.switches == c.graph.switches, "switches differ");
    for (k, (a, b)) in back.graph.edges.iter().zip(&c.graph.edges).enumerate() {
        assert!(a == b, "edge {k}: {a:?} vs {b:?}");
    }
}

#[test]
fn information_is_a_diagonal_or_the_first_loop_closures() {
    let mut g = world();
    let first_loop = g
        .edges
        .iter()
        .position(|e| e.measurement.is_between_poses() && !g.is_odometry(e))
        .unwrap();
    let marked = DMatrix::from_row_slice(3, 3, &[7.0, 1.0, 0.0, 1.0, 8.0, 0.0, 0.0, 0.0, 9.0]);
    g.edges[first_loop].information = marked.clone();
    let c = corrupt(&g, &options(20, OutlierMode::Random)).unwrap();
    assert!(outlier_edges(&c).iter().all(|e| e.information == marked));
    let c = corrupt(
        &g,
        &CorruptOptions {
            information: OutlierInformation::Diagonal(42.7),
            ..options(20, OutlierMode::Random)
        },
    )
    .unwrap();
    let diag = DMatrix::identity(3, 3) * 42.7;
    assert!(outlier_edges(&c).iter().all(|e| e.information == diag));
    let c = corrupt(
        &chain_3d(10),
        &CorruptOptions {
            information: OutlierInformation::Diagonal(5.0),
            ..options(3, OutlierMode::Random)
        },
    )
    .unwrap();
    assert_eq!(
        outlier_edges(&c)[0].information,
        DMatrix::identity(6, 6) * 5.0
    );

    // The command-line syntax.
    assert_eq!("copy".parse(), Ok(OutlierInformation::Copy));
    assert_eq!("diag:42.7".parse(), Ok(OutlierInformation::Diagonal(42.7)));
    assert_eq!("diag:1e3".parse(), Ok(OutlierInformation::Diagonal(1000.0)));
    for bad in [
        "", "42", "diag", "diag:", "diag:x", "diag:0", "diag:-1", "diag:nan", "diag:inf", "Copy",
    ] {
        let e = bad.parse::<OutlierInformation>().unwrap_err();
        assert!(
            matches!(&e, CorruptError::BadInformation { text, .. } if text == bad),
            "{bad}: {e:?}"
        );
        assert!(e.to_string().contains("`copy`, or `diag:V`"), "{e}");
    }
    assert_eq!(OutlierInformation::Diagonal(42.7).to_string(), "diag:42.7");
    let e = corrupt_error(
        &g,
        &CorruptOptions {
            information: OutlierInformation::Diagonal(-1.0),
            ..options(1, OutlierMode::Random)
        },
    );
    assert!(matches!(e, CorruptError::BadInformation { .. }), "{e}");
}

#[test]
fn switchable_output_loads_back_with_one_switch_per_loop_closure() {
    let g = world();
    let loops_before = g.loop_closures().count();
    let c = corrupt(
        &g,
        &CorruptOptions {
            switchable: true,
            ..options(50, OutlierMode::Group)
        },
    )
    .unwrap();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("spoiled.g2o");
    sextant_slam::io::write_graph(&c.graph, &path, Format::G2o).unwrap();
    let text = std::fs::read_to_string(&path).unwrap();
    assert!(
        text.contains("\nVERTEX_SWITCH 1000 1\n"),
        "ids from max id + 1"
    );
    assert!(text.contains("\nEDGE_SWITCH_PRIOR 1000 1 1\n"));
    assert!(text.contains("\nEDGE_SE2_SWITCHABLE "));
    let back = read_graph(&path, &ReadOptions::default()).unwrap();
    assert!(back.warnings.is_empty(), "{:?}", back.warnings);
    let back = back.graph;
    assert!(back == c.graph, "the written graph reads back differently");

    let loops: Vec<&Edge> = back.loop_closures().collect();
    assert_eq!(loops.len(), loops_before + 50);
    assert_eq!(back.switches.len(), loops.len());
    let ids: Vec<u64> = loops
        .iter()
        .map(|e| match e.robust {
            Some(RobustTag::Switchable { switch }) => switch,
            r => panic!("{} → {} is {r:?}", e.from, e.to),
        })
        .collect();
    // One switch each, numbered in edge order.
    assert_eq!(ids, (1000..1000 + loops.len() as u64).collect::<Vec<_>>());
    for s in back.switches.values() {
        assert_eq!((s.value, s.prior), (1.0, Some((1.0, 1.0))));
    }
    assert!(back.odometry().all(|e| e.robust.is_none()));
    for &k in &c.outliers {
        assert!(matches!(
            back.edges[k].robust,
            Some(RobustTag::Switchable { .. })
        ));
    }
}

#[test]
fn the_outlier_list_round_trips() {
    assert_eq!(
        outliers_path(Path::new("dir/spoiled.g2o")),
        PathBuf::from("dir/spoiled.g2o.outliers")
    );
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("x.g2o.outliers");
    let list = vec![1502, 1503, 1504, 20000];
    write_outliers(&path, &list).unwrap();
    let text = std::fs::read_to_string(&path).unwrap();
    assert!(text.starts_with(&format!("{OUTLIERS_HEADER}\n")), "{text}");
    assert!(OUTLIERS_HEADER.starts_with("# "));
    assert_eq!(text.lines().count(), list.len() + 1);
    assert_eq!(read_outliers(&path).unwrap(), list);
    write_outliers(&path, &[]).unwrap();
    assert_eq!(read_outliers(&path).unwrap(), Vec::<usize>::new());

    let bad = |body: &str| {
        std::fs::write(&path, body).unwrap();
        read_outliers(&path).unwrap_err()
    };
    let e = bad("# header\n3\n\n-4\n");
    assert_eq!((e.line, e.field.as_deref()), (4, Some("index")), "{e}");
    assert!(matches!(e.kind, FileErrorKind::BadIndex { .. }), "{e}");
    assert!(e.to_string().contains("`-4` is not an edge index"), "{e}");
    let e = bad("3 4\n");
    assert!(
        e.to_string()
            .contains(":1: field `index`: one index per line"),
        "{e}"
    );
    let e = bad("3\n5 # a comment is fine\n3\n");
    assert!(
        e.to_string()
            .contains(":3: field `index`: edge 3 is listed twice (first on line 1)"),
        "{e}"
    );
    let e = read_outliers(&dir.path().join("missing")).unwrap_err();
    assert!(e.to_string().contains("cannot read"), "{e}");
}

#[test]
fn impossible_requests_are_typed_errors() {
    assert_eq!(
        corrupt_error(&small_world(3), &options(1, OutlierMode::Random)),
        CorruptError::TooFewPoses { poses: 3 }
    );
    // Four poses in a chain: (0, 2), (0, 3) and (1, 3) are the only places.
    let four = small_world(4);
    assert_eq!(four.loop_closures().count(), 0);
    let c = corrupt(&four, &options(3, OutlierMode::Random)).unwrap();
    let pairs: HashSet<(u64, u64)> = outlier_edges(&c).iter().map(|e| unordered(e)).collect();
    assert_eq!(pairs, HashSet::from([(0, 2), (0, 3), (1, 3)]));
    assert_eq!(
        corrupt_error(&four, &options(4, OutlierMode::Local)),
        CorruptError::TooManyOutliers {
            requested: 4,
            possible: 3,
            mode: OutlierMode::Local
        }
    );
    // Six poses hold at most two groups of three.
    let six = small_world(6);
    let groups_of_3 = |n| CorruptOptions {
        group_size: 3,
        ..options(n, OutlierMode::Group)
    };
    assert_eq!(corrupt(&six, &groups_of_3(7)).unwrap().outliers.len(), 7);
    let e = corrupt_error(&six, &groups_of_3(9));
    assert_eq!(
        e,
        CorruptError::NoRoom {
            requested: 9,
            added: 6,
            group: 3
        }
    );
    assert!(e.to_string().contains("only 6 of the 9"), "{e}");
    let no_groups = CorruptOptions {
        group_size: 0,
        ..groups_of_3(5)
    };
    assert_eq!(corrupt_error(&six, &no_groups), CorruptError::ZeroGroupSize);
    // Single-edge modes have no groups, so their group size does not matter.
    let single = CorruptOptions {
        mode: OutlierMode::Local,
        ..no_groups
    };
    assert_eq!(corrupt(&six, &single).unwrap().outliers.len(), 5);
    // Nothing to copy the information from.
    let mut bare = six.clone();
    bare.edges.clear();
    assert_eq!(
        corrupt_error(&bare, &options(1, OutlierMode::Random)),
        CorruptError::NothingToCopy
    );
    // A graph that does not validate is refused as such.
    let mut broken = six.clone();
    broken.edges[0].to = 99;
    assert!(matches!(
        corrupt(&broken, &options(1, OutlierMode::Random)),
        Err(SlamError::PoseGraph(PoseGraphError::Invalid(_)))
    ));
}

// ---------------------------------------------------------------------------------------------
// the command line

#[test]
fn cli_corrupt_writes_the_graph_and_its_outlier_list() {
    let dir = tempfile::tempdir().unwrap();
    let input = data("manhattan1000.g2o");
    let original = read_graph(&input, &ReadOptions::default()).unwrap().graph;
    let out = dir.path().join("spoiled.g2o");
    let run = |out: &Path| {
        sextant(&[
            "corrupt",
            input.to_str().unwrap(),
            "--outliers",
            "25",
            "--mode",
            "local-group",
            "--group-size",
            "10",
            "--seed",
            "3",
            "--switchable",
            "-o",
            out.to_str().unwrap(),
        ])
    };
    let o = run(&out);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let err = text(&o.stderr);
    let sidecar = dir.path().join("spoiled.g2o.outliers");
    assert!(err.contains("added 25 outlier edges"), "{err}");
    assert!(err.contains(sidecar.to_str().unwrap()), "{err}");

    let loaded = read_graph(&out, &ReadOptions::default()).unwrap();
    assert!(loaded.warnings.is_empty(), "{:?}", loaded.warnings);
    let g = loaded.graph;
    assert_eq!(g.edges.len(), original.edges.len() + 25);
    assert_eq!(g.switches.len(), g.loop_closures().count());
    let body = std::fs::read_to_string(&sidecar).unwrap();
    assert!(body.starts_with("# "), "{body}");
    let listed: Vec<&str> = body.lines().filter(|l| !l.starts_with('#')).collect();
    assert_eq!(listed.len(), 25);
    let indices = read_outliers(&sidecar).unwrap();
    assert_eq!(
        indices,
        (original.edges.len()..original.edges.len() + 25).collect::<Vec<_>>()
    );
    for &k in &indices {
        let e = &g.edges[k];
        assert!(e.to - e.from >= 2 && e.to - e.from <= 20);
        assert!(matches!(e.robust, Some(RobustTag::Switchable { .. })));
    }
    // The same seed again writes the same files.
    let again = dir.path().join("again.g2o");
    assert!(run(&again).status.success());
    assert_eq!(std::fs::read(&out).unwrap(), std::fs::read(&again).unwrap());
    assert_eq!(
        std::fs::read(&sidecar).unwrap(),
        std::fs::read(dir.path().join("again.g2o.outliers")).unwrap()
    );
}

#[test]
fn cli_corrupt_reports_bad_requests() {
    let dir = tempfile::tempdir().unwrap();
    let input = data("manhattan1000.g2o");
    let out = dir.path().join("out.g2o");
    let run = |extra: &[&str]| {
        let mut args = vec![
            "corrupt",
            input.to_str().unwrap(),
            "-o",
            out.to_str().unwrap(),
        ];
        args.extend(extra);
        sextant(&args)
    };
    let o = run(&[
        "--outliers",
        "5",
        "--mode",
        "random",
        "--information",
        "diag:x",
    ]);
    assert!(!o.status.success());
    assert!(
        text(&o.stderr).contains("`diag:x` is not an outlier information"),
        "{}",
        text(&o.stderr)
    );
    let o = run(&["--outliers", "5000000", "--mode", "local"]);
    assert!(!o.status.success());
    assert!(
        text(&o.stderr).contains("cannot add 5000000 outlier edges in local mode"),
        "{}",
        text(&o.stderr)
    );
    let o = run(&["--outliers", "5"]);
    assert!(!o.status.success(), "--mode is required");
    assert!(!out.exists(), "nothing is written on failure");
    let o = run(&[
        "--outliers",
        "5",
        "--mode",
        "random",
        "--information",
        "diag:2",
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let g = read_graph(&out, &ReadOptions::default()).unwrap().graph;
    assert_eq!(
        g.edges.last().unwrap().information,
        DMatrix::identity(3, 3) * 2.0
    );
    assert!(g.switches.is_empty());
}
