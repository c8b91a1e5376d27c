//! Readers and writers: round trips, every kind of bad input, atomic writes, trajectories and
//! the real datasets (when `../shared/datasets` or `$SEXTANT_DATASETS` is there).

// clippy's allow-unwrap-in-tests covers only `#[test]` functions, not the shared helpers.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::datasets;
use std::f64::consts::PI;
use std::path::{Path, PathBuf};

use nalgebra::{DMatrix, Vector2, Vector3};
use proptest::prelude::*;
use proptest::sample::Index;
use sextant_manifolds::{Se2, Se3};
use sextant_slam::graph::{
    Edge, Measurement, PoseGraph, RobustTag, Switch, Vertex, is_positive_definite,
};
use sextant_slam::init::Initialization;
use sextant_slam::io::{
    FileError, FileErrorKind, Format, Loaded, ReadOptions, parse_graph, parse_graph_bytes,
    read_graph, read_graph_with_progress, read_poses_xyt, se2_to_se3, write_atomically,
    write_graph, write_graph_to, write_kitti, write_tum,
};
use sextant_slam::pipeline::{Job, run};
use sextant_slam::posegraph::{ErrorConvention, build_problem, chi2};

// ---------------------------------------------------------------------------------------------
// helpers

fn parse_as(text: &str, format: Format) -> Result<Loaded, FileError> {
    parse_graph(text, "test.g2o", format, &ReadOptions::default())
}

fn parse(text: &str) -> Loaded {
    match parse_as(text, Format::G2o) {
        Ok(l) => l,
        Err(e) => panic!("unexpected error: {e}"),
    }
}

fn error(text: &str) -> FileError {
    error_as(text, Format::G2o)
}

fn error_as(text: &str, format: Format) -> FileError {
    match parse_as(text, format) {
        Ok(l) => panic!(
            "expected an error, got a graph of {} vertices",
            l.graph.vertices.len()
        ),
        Err(e) => e,
    }
}

/// Checks an error's line, field and that its message contains `needle`.
fn check(e: &FileError, line: usize, field: Option<&str>, needle: &str) {
    let shown = e.to_string();
    assert_eq!(e.line, line, "line of: {shown}");
    assert_eq!(e.field.as_deref(), field, "field of: {shown}");
    assert!(
        shown.contains(needle),
        "`{shown}` does not mention `{needle}`"
    );
    let prefix = match (line, field) {
        (0, None) => "test.g2o: ".to_owned(),
        (0, Some(f)) => format!("test.g2o: field `{f}`: "),
        (l, None) => format!("test.g2o:{l}: "),
        (l, Some(f)) => format!("test.g2o:{l}: field `{f}`: "),
    };
    assert!(
        shown.starts_with(&prefix),
        "`{shown}` does not start with `{prefix}`"
    );
}

fn to_text(graph: &PoseGraph, format: Format) -> String {
    let mut out = Vec::new();
    write_graph_to(graph, &mut out, "out", format).unwrap();
    String::from_utf8(out).unwrap()
}

/// Write → read in memory, and check that writing the result again gives the same text.
fn round_trip(graph: &PoseGraph, format: Format) -> PoseGraph {
    let text = to_text(graph, format);
    let back = match parse_as(&text, format) {
        Ok(l) => {
            assert!(
                l.warnings.is_empty(),
                "warnings on our own output: {:?}",
                l.warnings
            );
            l.graph
        }
        Err(e) => panic!("cannot read our own output: {e}\n{text}"),
    };
    assert_eq!(to_text(&back, format), text, "writing is not stable");
    back
}

fn diag(values: &[f64]) -> DMatrix<f64> {
    DMatrix::from_diagonal(&nalgebra::DVector::from_row_slice(values))
}

const G2O_2D: &str = "\
VERTEX_SE2 0 0 0 0
VERTEX_SE2 1 1.030390 0.011350 -0.012958
VERTEX_SE2 2 2.043445 -0.060422 -0.026183
VERTEX_XY 10 3.5 -1.25
FIX 0
EDGE_SE2 0 1 1.030390 0.011350 -0.012958 44.721360 0.000000 0.000000 44.721360 0.000000 44.721360
EDGE_SE2 1 2 1.0139 -0.058639 -0.013225 115.187 -9.86523 -7.085 347.418 185.36 224.616
EDGE_SE2 0 2 2.0 0.0 0.0 10 0 0 10 0 20
EDGE_SE2_XY 2 10 1.5 -1.2 4 0.5 9
";

const G2O_3D: &str = "\
VERTEX_SE3:QUAT 0 0 0 0 0 0 0 1
VERTEX_SE3:QUAT 1 0.341895 -0.0416997 0.0330394 -0.00189341 0.00395691 0.0899835 0.995934
VERTEX_SE3:QUAT 2 1.033099 0.093536 -0.037961 0.3171845 -0.2366641 0.1427899 0.9071908
VERTEX_TRACKXYZ 7 1 2 3
PARAMS_SE3OFFSET 0 0 0 0 0 0 0 1
FIX 0 1
EDGE_SE3:QUAT 0 1 0.341895 -0.0416997 0.0330394 -0.00189341 0.00395691 0.0899835 0.995934  10 0 0 0 0 0 10 0 0 0 0 10 0 0 0 400.021 0.00193512 2.06612 399.993 0.496977 99.203
EDGE_SE3:QUAT 1 2   0.589385 -0.557830 -0.305201   0.1094217 -0.5001618 -0.8550748 0.0819273   100 0 0 0 0 0   100 0 0 0 0   100 0 0 0   25 0 0   25 0   25  \t
EDGE_SE3_TRACKXYZ 2 7 0 0.5 0.25 -1 4 0 0 4 0 9
";

// ---------------------------------------------------------------------------------------------
// round trips of hand-written files

#[test]
fn g2o_2d_reads_and_round_trips() {
    let l = parse(G2O_2D);
    assert!(l.warnings.is_empty(), "{:?}", l.warnings);
    let g = &l.graph;
    assert_eq!(g.vertices.len(), 4);
    assert_eq!(g.edges.len(), 4);
    assert!(!g.is_3d());
    assert_eq!(g.pose_ids(), vec![0, 1, 2]);
    assert_eq!(g.landmark_ids(), vec![10]);
    assert_eq!(g.fixed.iter().copied().collect::<Vec<_>>(), vec![0]);
    assert_eq!(g.odometry().count(), 2);
    assert_eq!(g.loop_closures().count(), 1);
    let e = &g.edges[1];
    assert_eq!(e.line, 7);
    // g2o's upper triangle, row by row: (0,0) (0,1) (0,2) (1,1) (1,2) (2,2).
    assert_eq!(e.information[(0, 2)], -7.085);
    assert_eq!(e.information[(2, 0)], -7.085);
    assert_eq!(e.information[(1, 2)], 185.36);
    assert_eq!(e.information[(2, 2)], 224.616);
    match &g.edges[3].measurement {
        Measurement::Point2(p) => assert_eq!(*p, Vector2::new(1.5, -1.2)),
        m => panic!("{m:?}"),
    }
    assert_eq!(
        g.edges[3].information,
        DMatrix::from_row_slice(2, 2, &[4.0, 0.5, 0.5, 9.0])
    );
    match g.vertices[&1] {
        Vertex::Se2(p) => {
            assert_eq!(p.translation().x, 1.030390);
            assert!((p.angle() + 0.012958).abs() < 1e-16);
        }
        v => panic!("{v:?}"),
    }
    assert_eq!(&round_trip(g, Format::G2o), g);
}

#[test]
fn g2o_3d_reads_and_round_trips() {
    let l = parse(G2O_3D);
    assert!(l.warnings.is_empty(), "{:?}", l.warnings);
    let g = &l.graph;
    assert!(g.is_3d());
    assert_eq!(g.vertices.len(), 4);
    assert_eq!(g.edges.len(), 3);
    assert_eq!(g.fixed.len(), 2);
    let info = &g.edges[0].information;
    assert_eq!(info.nrows(), 6);
    assert_eq!(info[(3, 3)], 400.021);
    assert_eq!(info[(3, 4)], 0.00193512);
    assert_eq!(info[(4, 3)], 0.00193512);
    assert_eq!(info[(5, 5)], 99.203);
    assert_eq!(info[(0, 1)], 0.0);
    match &g.vertices[&2] {
        Vertex::Se3(p) => {
            let [.., qx, _, _, qw] = p.to_translation_quaternion();
            // Normalised, with the file's sign kept.
            assert!((qx - 0.3171845).abs() < 1e-6 && qw > 0.0);
        }
        v => panic!("{v:?}"),
    }
    assert_eq!(&round_trip(g, Format::G2o), g);
}

#[test]
fn trackxyz_sensor_offset_is_folded_in() {
    let text = "\
VERTEX_SE3:QUAT 0 0 0 0 0 0 0 1
VERTEX_TRACKXYZ 1 1 2 3
PARAMS_SE3OFFSET 4 1 0 0 0 0 0.7071067811865476 0.7071067811865476
EDGE_SE3_TRACKXYZ 0 1 4 1 0 0 1 0 0 4 0 9
";
    let l = parse(text);
    assert_eq!(l.warnings.len(), 1, "{:?}", l.warnings);
    assert_eq!(l.warnings[0].line, 4);
    let e = &l.graph.edges[0];
    // Sensor at x = 1 turned 90° about z: its x axis is the robot's y axis.
    match e.measurement {
        Measurement::Point3(p) => assert!((p - Vector3::new(1.0, 1.0, 0.0)).norm() < 1e-15, "{p}"),
        m => panic!("{m:?}"),
    }
    // σ² = 1 along the sensor's x (robot y), 1/4 along the sensor's y (robot x).
    assert!((e.information[(0, 0)] - 4.0).abs() < 1e-12);
    assert!((e.information[(1, 1)] - 1.0).abs() < 1e-12);
    assert!(is_positive_definite(&e.information));
    let back = round_trip(&l.graph, Format::G2o);
    assert_eq!(back, l.graph);
}

#[test]
fn toro_2d_information_order_and_round_trip() {
    let text = "\
VERTEX2 0 0 0 0
VERTEX2 1 1 0 0.5
VERTEX 2 2 0.5 1
EDGE2 0 1 1 0 0.5 10 1 20 30 2 3
EDGE 1 2 1 0.5 0.5 10 0 10 10 0 0
FIX 0
";
    let l = parse_as(text, Format::Toro).unwrap();
    assert!(l.warnings.is_empty(), "{:?}", l.warnings);
    let g = &l.graph;
    // TORO: xx xy yy θθ xθ yθ.
    let want = DMatrix::from_row_slice(3, 3, &[10.0, 1.0, 2.0, 1.0, 20.0, 3.0, 2.0, 3.0, 30.0]);
    assert_eq!(g.edges[0].information, want);
    assert_eq!(&round_trip(g, Format::Toro), g);
    // The same graph in g2o words reads the same.
    let g2o = to_text(g, Format::G2o);
    assert!(g2o.contains("EDGE_SE2 0 1 1 0 0.5 10 1 2 20 3 30"), "{g2o}");
    assert_eq!(&parse(&g2o).graph, g);
}

#[test]
fn toro_3d_euler_convention_and_information() {
    let (roll, pitch, yaw) = (0.1, -0.2, 0.3);
    let text = format!(
        "VERTEX3 0 0 0 0 0 0 0\nVERTEX3 1 1 2 3 {roll} {pitch} {yaw}\n\
         EDGE3 0 1 1 2 3 {roll} {pitch} {yaw} 1 0 0 0 0 0 2 0 0 0 0 3 0 0 0.5 4 0 0 5 0 6\n"
    );
    let l = parse_as(&text, Format::Toro).unwrap();
    let g = &l.graph;
    let Vertex::Se3(p) = g.vertices[&1] else {
        panic!()
    };
    let r = p.rotation().matrix();
    let (rx, ry, rz) = (
        nalgebra::Rotation3::from_axis_angle(&Vector3::x_axis(), roll),
        nalgebra::Rotation3::from_axis_angle(&Vector3::y_axis(), pitch),
        nalgebra::Rotation3::from_axis_angle(&Vector3::z_axis(), yaw),
    );
    let want = (rz * ry * rx).into_inner();
    assert!((r - want).norm() < 1e-15, "R = Rz Ry Rx");
    let info = &g.edges[0].information;
    assert_eq!(info[(0, 0)], 1.0);
    assert_eq!(info[(3, 3)], 16.0, "rotation block ×4");
    assert_eq!(info[(2, 5)], 1.0, "mixed block ×2");
    assert_eq!(info[(5, 5)], 24.0);
    // Euler angles make the 3D TORO round trip exact only up to rounding.
    let back = round_trip_toro3(g);
    assert_eq!(back.edges[0].information, *info, "the information is exact");
    let (Vertex::Se3(a), Vertex::Se3(b)) = (g.vertices[&1], back.vertices[&1]) else {
        panic!()
    };
    let d: Vec<f64> = a
        .to_translation_quaternion()
        .iter()
        .zip(b.to_translation_quaternion())
        .map(|(x, y)| (x - y).abs())
        .collect();
    assert!(d.iter().all(|&v| v < 1e-15), "{d:?}");
}

fn round_trip_toro3(g: &PoseGraph) -> PoseGraph {
    let text = to_text(g, Format::Toro);
    assert!(text.contains("VERTEX3") && text.contains("EDGE3"), "{text}");
    parse_as(&text, Format::Toro).unwrap().graph
}

// ---------------------------------------------------------------------------------------------
// iSAM text, told apart from TORO by the numbers

/// Writes `text` to `name` in a fresh directory and reads it with [`read_graph`] (so the
/// format is detected); the directory lives as long as the returned guard.
fn read_file_named(
    name: &str,
    text: &str,
) -> (tempfile::TempDir, PathBuf, Result<Loaded, FileError>) {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join(name);
    std::fs::write(&path, text).unwrap();
    let read = read_graph(&path, &ReadOptions::default());
    (dir, path, read)
}

/// The warnings that report a choice of iSAM.
fn isam_choices(l: &Loaded) -> usize {
    l.warnings
        .iter()
        .filter(|w| w.message.starts_with("read as iSAM text"))
        .count()
}

const ISAM_2D: &str = "\
EDGE2 0 1 1 0 0 50 0 0 50 0 100
EDGE2 1 2 1 0 1.5707963267948966 50 0 0 50 0 100
EDGE2 2 0 -1 1 -1.5707963267948966 1 2 0 3 0 4
LANDMARK 1 0 0.5 2 10 0 10
";

#[test]
fn isam_text_is_detected_by_its_numbers() {
    assert_eq!(Format::detect(Path::new("a.txt"), ISAM_2D), Format::Isam);
    let (_dir, path, read) = read_file_named("toy_isam.txt", ISAM_2D);
    let l = read.unwrap();
    assert_eq!(isam_choices(&l), 1, "{:?}", l.warnings);
    let choice = &l.warnings[0];
    assert_eq!(choice.line, 0);
    assert_eq!(
        choice.to_string(),
        format!(
            "{}: read as iSAM text (`LANDMARK` on line 4 is an iSAM record; the numbers after \
             each measurement are the row-major upper-triangular square-root information)",
            path.display()
        )
    );
    let g = &l.graph;
    assert!(!g.has_vertices());
    assert_eq!(g.edges.len(), 4);
    // The square root R of the information, row by row: Σ⁻¹ = RᵀR.
    assert_eq!(g.edges[0].information, diag(&[2500.0, 2500.0, 10000.0]));
    assert_eq!(g.edges[1].information, diag(&[2500.0, 2500.0, 10000.0]));
    let rtr = DMatrix::from_row_slice(3, 3, &[1.0, 2.0, 0.0, 2.0, 13.0, 0.0, 0.0, 0.0, 16.0]);
    assert_eq!(g.edges[2].information, rtr, "R = [1 2 0; 0 3 0; 0 0 4]");
    // Landmarks are numbered apart from poses in iSAM: landmark 0 follows pose 2.
    assert_eq!(g.pose_ids(), vec![0, 1, 2]);
    assert_eq!(g.landmark_ids(), vec![3]);
    let landmark = &g.edges[3];
    assert_eq!((landmark.from, landmark.to), (1, 3));
    assert_eq!(
        landmark.measurement,
        Measurement::Point2(Vector2::new(0.5, 2.0))
    );
    assert_eq!(landmark.information, diag(&[100.0, 100.0]));
    let renumbered: Vec<_> = l
        .warnings
        .iter()
        .filter(|w| w.message.contains("landmark l is vertex 3 + l"))
        .collect();
    assert_eq!(renumbered.len(), 1, "{:?}", l.warnings);
    assert_eq!(renumbered[0].line, 4);
    assert_eq!(l.warnings.len(), 2, "{:?}", l.warnings);
    // Asked for by name, iSAM needs no choice to be reported.
    let named = parse_as(ISAM_2D, Format::Isam).unwrap();
    assert_eq!(isam_choices(&named), 0);
    assert_eq!(named.graph, *g);
    // Without iSAM's own tags the numbers decide: under TORO's order line 1's matrix is
    // [50 0 0; 0 0 100; 0 100 50], not positive definite.
    let edges = ISAM_2D.replace("LANDMARK 1 0 0.5 2 10 0 10\n", "");
    let (_dir, path, read) = read_file_named("edges.txt", &edges);
    let l = read.unwrap();
    assert_eq!(l.warnings.len(), 1, "{:?}", l.warnings);
    assert_eq!(
        l.warnings[0].to_string(),
        format!(
            "{}: read as iSAM text (EDGE2 numbers are the row-major upper-triangular \
             square-root information; under TORO's order line 1's matrix is not positive \
             definite)",
            path.display()
        )
    );
    assert_eq!(l.graph.edges[..3], g.edges[..3]);
    // ODOMETRY is iSAM's other spelling of EDGE2.
    let odometry = edges.replace("EDGE2 0 1", "ODOMETRY 0 1");
    let (_dir, _, read) = read_file_named("odometry.txt", &odometry);
    let l = read.unwrap();
    assert_eq!(isam_choices(&l), 1, "{:?}", l.warnings);
    assert_eq!(l.graph.edges[..3], g.edges[..3]);
    // iSAM text is not written.
    let e = write_graph_to(g, &mut Vec::new(), "out.txt", Format::Isam).unwrap_err();
    assert!(
        e.to_string().contains("iSAM text is read, not written"),
        "{e}"
    );
}

#[test]
fn isam_landmarks_get_vertices_when_the_poses_have_them() {
    // GTSAM's files put TORO's vertices beside iSAM-layout edges.
    let text = "\
VERTEX2 0 0 0 0
VERTEX2 1 1 0 1.5707963267948966
EDGE2 0 1 1 0 1.5707963267948966 50 0 0 50 0 100
LANDMARK 1 0 0.5 2 10 0 10
";
    let (_dir, _, read) = read_file_named("mixed.txt", text);
    let l = read.unwrap();
    assert_eq!(isam_choices(&l), 1, "{:?}", l.warnings);
    let g = &l.graph;
    assert_eq!(g.edges[0].information, diag(&[2500.0, 2500.0, 10000.0]));
    // At its first observation: pose 1 (at (1, 0), facing +y) ∘ (0.5, 2) = (−1, 0.5).
    let Vertex::Point2(p) = g.vertices[&2] else {
        panic!("{:?}", g.vertices)
    };
    assert!((p - Vector2::new(-1.0, 0.5)).norm() < 1e-15, "{p}");
    assert!(g.validate().is_ok(), "{:?}", g.validate());
}

#[test]
fn toro_files_with_the_same_tags_still_read_as_toro() {
    // TORO's diagonal (xx xy yy θθ xθ yθ = 10 0 20 30 0 0) is singular as iSAM's square root.
    let toro = "\
VERTEX2 0 0 0 0
VERTEX2 1 1 0 0
EDGE2 0 1 1 0 0 10 0 20 30 0 0
";
    for (name, text) in [
        ("with_vertices.txt", toro.to_owned()),
        (
            "edges_only.txt",
            toro.replace("VERTEX2 0 0 0 0\nVERTEX2 1 1 0 0\n", ""),
        ),
    ] {
        assert_eq!(
            Format::detect(Path::new(name), &text),
            Format::Toro,
            "{name}"
        );
        let (_dir, _, read) = read_file_named(name, &text);
        let l = read.unwrap();
        assert!(l.warnings.is_empty(), "{name}: {:?}", l.warnings);
        assert_eq!(
            l.graph.edges[0].information,
            diag(&[10.0, 20.0, 30.0]),
            "{name}"
        );
    }
    // Positive definite under both layouts (here [1 0 0; 0 1 0.1; 0 0.1 1] or R = diag(1, 1,
    // 0.1)): with vertices, TORO.
    let both = "VERTEX2 0 0 0 0\nVERTEX2 1 1 0 0\nEDGE2 0 1 1 0 0 1 0 1 1 0 0.1\n";
    let (_dir, _, read) = read_file_named("both.txt", both);
    let l = read.unwrap();
    assert!(l.warnings.is_empty(), "{:?}", l.warnings);
    assert_eq!(l.graph.edges[0].information[(1, 2)], 0.1);
    // TORO's own tags decide whatever the numbers.
    let edges = ISAM_2D.replace("LANDMARK 1 0 0.5 2 10 0 10\n", "");
    assert_eq!(Format::detect(Path::new("a.txt"), &edges), Format::Isam);
    let equiv = format!("{edges}EQUIV 0 1\n");
    assert_eq!(Format::detect(Path::new("a.txt"), &equiv), Format::Toro);
    // The extension decides before the content; iSAM's own records are then hinted at.
    assert_eq!(Format::detect(Path::new("a.graph"), ISAM_2D), Format::Toro);
    let l = parse_as(&format!("VERTEX2 0 0 0 0\n{ISAM_2D}"), Format::Toro).unwrap_err();
    check(&l, 2, Some("information"), "not positive definite");
    let l = parse("VERTEX_SE2 0 0 0 0\nLANDMARK 0 0 1 1 10 0 10\n");
    assert!(
        l.warnings[0]
            .message
            .contains("`LANDMARK` ignored (an iSAM record?)"),
        "{:?}",
        l.warnings
    );
    assert_eq!(Format::detect(Path::new("a.g2o"), ISAM_2D), Format::G2o);
}

#[test]
fn isam_edge3_square_root_information() {
    let (roll, pitch, yaw) = (0.1, -0.2, 0.3);
    let edge = |from: u32, to: u32| {
        format!(
            "EDGE3 {from} {to} 1 2 3 {roll} {pitch} {yaw} \
             10 0 0 0 0 0 10 0 0 0 0 10 0 0 0 100 0 0 100 0 25\n"
        )
    };
    let text = format!("{}{}", edge(0, 1), edge(1, 2));
    // A diagonal square root is positive definite read as TORO's information too; without
    // vertices the file is iSAM's.
    let (_dir, _, read) = read_file_named("sphere_isam.txt", &text);
    let l = read.unwrap();
    assert_eq!(isam_choices(&l), 1, "{:?}", l.warnings);
    assert!(
        l.warnings[0]
            .message
            .contains("positive definite under both"),
        "{:?}",
        l.warnings
    );
    let g = &l.graph;
    assert!(g.is_3d());
    // RᵀR per (x, y, z, roll, pitch, yaw), then ×4 on the rotation block for g2o's
    // quaternion-vector coordinates.
    assert_eq!(
        g.edges[0].information,
        diag(&[100.0, 100.0, 100.0, 40000.0, 40000.0, 2500.0])
    );
    let Measurement::Se3(z) = g.edges[0].measurement else {
        panic!()
    };
    let want = nalgebra::Rotation3::from_axis_angle(&Vector3::z_axis(), yaw)
        * nalgebra::Rotation3::from_axis_angle(&Vector3::y_axis(), pitch)
        * nalgebra::Rotation3::from_axis_angle(&Vector3::x_axis(), roll);
    assert!(
        (z.rotation().matrix() - want.into_inner()).norm() < 1e-15,
        "R = Rz Ry Rx"
    );
    assert_eq!(z.translation(), &Vector3::new(1.0, 2.0, 3.0));
    // The same numbers beside TORO vertices are TORO's information.
    let toro =
        format!("VERTEX3 0 0 0 0 0 0 0\nVERTEX3 1 1 2 3 0 0 0\nVERTEX3 2 2 4 6 0 0 0\n{text}");
    let (_dir, _, read) = read_file_named("sphere_toro.txt", &toro);
    let l = read.unwrap();
    assert!(l.warnings.is_empty(), "{:?}", l.warnings);
    assert_eq!(
        l.graph.edges[0].information,
        diag(&[10.0, 10.0, 10.0, 400.0, 400.0, 100.0])
    );
}

#[test]
fn neither_layout_positive_definite_is_an_error() {
    // TORO: [1 0 0; 0 0 0; 0 0 0]; iSAM: R = diag(1, 0, 0). Both singular.
    let text = "# no layout fits\nEDGE2 0 1 1 0 0 1 0 0 0 0 0\n";
    assert_eq!(Format::detect(Path::new("bad.txt"), text), Format::Toro);
    let (_dir, path, read) = read_file_named("bad.txt", text);
    let e = read.unwrap_err();
    assert_eq!(e.path, path.display().to_string());
    assert_eq!(e.line, 2);
    assert_eq!(e.field.as_deref(), Some("information"));
    assert!(e.to_string().contains("not positive definite"), "{e}");
    // Read as iSAM by name, a singular square root is the same error.
    let e = error_as(
        "EDGE2 0 1 1 0 0 50 0 0 50 0 100\nLANDMARK 1 0 1 1 10 0 0\n",
        Format::Isam,
    );
    check(&e, 2, Some("information"), "not positive definite");
    // A truncated first edge leaves the choice to TORO, whose reader names the field.
    let e = read_file_named("short.txt", "EDGE2 0 1 1 0 0 50 0 0 50\n")
        .2
        .unwrap_err();
    assert_eq!(
        (e.line, e.field.as_deref()),
        (1, Some("information[4]")),
        "{e}"
    );
}

#[test]
fn crlf_comments_blank_lines_and_bom() {
    let plain = parse(G2O_2D).graph;
    let crlf = G2O_2D.replace('\n', "\r\n");
    assert_eq!(parse(&crlf).graph, plain);
    let commented = format!(
        "\u{feff}# a header comment\n\n   \t\n{}",
        G2O_2D.replace("FIX 0\n", "FIX 0 # the gauge\n# VERTEX_SE2 99 0 0 0\n")
    );
    let l = parse(&commented);
    assert!(l.warnings.is_empty(), "{:?}", l.warnings);
    assert_eq!(l.graph, plain);
    assert_eq!(l.graph.edges[0].line, 10, "lines count comments and blanks");
    let old_mac = G2O_2D.replace('\n', "\r");
    assert_eq!(parse(&old_mac).graph, plain);
}

#[test]
fn edges_only_files_are_allowed() {
    let text = "\
EDGE_SE2 0 1 1 0 0 50 0 0 50 0 100
EDGE_SE2 1 2 1 0 0 50 0 0 50 0 100
EDGE_SE2 2 0 -2 0 0 50 0 0 50 0 100
FIX 0
";
    let l = parse(text);
    let g = &l.graph;
    assert!(!g.has_vertices());
    assert_eq!(g.pose_ids(), vec![0, 1, 2]);
    assert_eq!(g.odometry().count(), 2);
    assert_eq!(g.loop_closures().count(), 1);
    assert_eq!(&round_trip(g, Format::G2o), g);
    assert_eq!(&round_trip(g, Format::Toro), g);
    // ... but FIX must still name an id of the graph.
    check(
        &error("EDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\nFIX 5\n"),
        2,
        Some("id[0]"),
        "FIX names vertex 5",
    );
}

#[test]
fn detects_the_format() {
    let p = Path::new;
    assert_eq!(Format::detect(p("a.g2o"), "VERTEX2 0 0 0 0"), Format::G2o);
    assert_eq!(Format::detect(p("a.G2O"), ""), Format::G2o);
    assert_eq!(
        Format::detect(p("a.graph"), "VERTEX_SE2 0 0 0 0"),
        Format::Toro
    );
    assert_eq!(
        Format::detect(p("a.txt"), "# c\n\nVERTEX2 0 0 0 0"),
        Format::Toro
    );
    assert_eq!(Format::detect(p("a.txt"), "EDGE3 0 1"), Format::Toro);
    assert_eq!(Format::detect(p("a"), "VERTEX_SE3:QUAT 0"), Format::G2o);
    assert_eq!(Format::detect(p("a"), ""), Format::G2o);
}

#[test]
fn progress_is_reported_to_the_end() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("big.g2o");
    let mut text = String::new();
    for i in 0..5000 {
        text.push_str(&format!("VERTEX_SE2 {i} {i} 0 0\n"));
    }
    std::fs::write(&path, &text).unwrap();
    let mut calls = Vec::new();
    let l = read_graph_with_progress(&path, &ReadOptions::default(), &mut |done, total| {
        calls.push((done, total))
    })
    .unwrap();
    assert_eq!(l.graph.vertices.len(), 5000);
    let total = text.len() as u64;
    assert!(calls.len() >= 2, "{calls:?}");
    assert!(calls.windows(2).all(|w| w[0].0 <= w[1].0));
    assert_eq!(*calls.last().unwrap(), (total, total));
}

// ---------------------------------------------------------------------------------------------
// bad input: every case names its line and field

#[test]
fn truncated_lines_name_the_first_missing_field() {
    let e = error("VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\nEDGE_SE2 0 1 1 0 0 1 0 0 1\n");
    check(&e, 3, Some("information[4]"), "missing");
    assert!(
        matches!(
            e.kind,
            FileErrorKind::MissingField {
                found: 9,
                expected: 11,
                ..
            }
        ),
        "{e:?}"
    );
    check(
        &error("VERTEX_SE3:QUAT 0 0 0 0 0 0 0\n"),
        1,
        Some("qw"),
        "missing",
    );
    check(&error("VERTEX_SE2 0 1\n"), 1, Some("y"), "missing");
    check(&error("EDGE_SE2 0\n"), 1, Some("to"), "missing");
    check(&error("FIX\n"), 1, Some("id[0]"), "missing");
    check(
        &error_as("EDGE2 0 1 1 0 0 1 0 1 1 0\n", Format::Toro),
        1,
        Some("information[5]"),
        "missing",
    );
    check(
        &error_as("VERTEX3 0 0 0 0 0 0\n", Format::Toro),
        1,
        Some("yaw"),
        "missing",
    );
    let e = error("VERTEX_SE3:QUAT 0 0 0 0 0 0 0 1\nEDGE_SE3:QUAT 0 0 0 0 0 0 0 0 1 1 0 0\n");
    check(&e, 2, Some("information[3]"), "missing");
}

#[test]
fn non_numbers_and_non_finite_numbers() {
    check(
        &error("VERTEX_SE2 0 1.0 abc 0\n"),
        1,
        Some("y"),
        "`abc` is not a number",
    );
    check(
        &error("VERTEX_SE2 0 nan 0 0\n"),
        1,
        Some("x"),
        "`nan` is not a finite number",
    );
    check(
        &error("VERTEX_SE2 0 0 0 -inf\n"),
        1,
        Some("theta"),
        "not a finite number",
    );
    check(
        &error("VERTEX_SE2 0 0 0 1e999\n"),
        1,
        Some("theta"),
        "not a finite number",
    );
    let e = error("VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 0 0 0\nEDGE_SE2 0 1 1 0 0 1 0 0 1 0 Inf\n");
    check(
        &e,
        3,
        Some("information[5]"),
        "`Inf` is not a finite number",
    );
    check(
        &error("VERTEX_SE2 -1 0 0 0\n"),
        1,
        Some("id"),
        "`-1` is not a vertex id",
    );
    check(
        &error("VERTEX_SE2 1.5 0 0 0\n"),
        1,
        Some("id"),
        "not a vertex id",
    );
    check(
        &error("EDGE_SE2 0 x 1 0 0 1 0 0 1 0 1\n"),
        1,
        Some("to"),
        "not a vertex id",
    );
    check(
        &error("VERTEX_SE2 0 0 0 0\nFIX 0 zero\n"),
        2,
        Some("id[1]"),
        "`zero` is not a vertex id",
    );
}

#[test]
fn information_must_be_positive_definite() {
    let text = "VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\n# bad:\nEDGE_SE2 0 1 1 0 0 1 2 0 1 0 1\n";
    let e = error(text);
    check(&e, 4, Some("information"), "not positive definite");
    assert!(e.to_string().contains("fix_information"), "{e}");
    let zero = "VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\nEDGE_SE2 0 1 1 0 0 0 0 0 0 0 0\n";
    check(&error(zero), 3, Some("information"), "it is zero");

    let fix = ReadOptions {
        fix_information: true,
    };
    let l = parse_graph(text, "test.g2o", Format::G2o, &fix).unwrap();
    assert_eq!(l.repaired_information, 1);
    assert_eq!(l.warnings.len(), 1);
    assert_eq!(l.warnings[0].line, 4);
    assert!(
        l.warnings[0]
            .to_string()
            .starts_with("test.g2o:4: the information matrix")
    );
    let info = &l.graph.edges[0].information;
    assert!(is_positive_definite(info));
    // The repaired graph writes and reads back as it is, with nothing left to repair.
    let back = round_trip(&l.graph, Format::G2o);
    assert_eq!(back, l.graph);
    let l = parse_graph(zero, "test.g2o", Format::G2o, &fix).unwrap();
    assert_eq!(l.repaired_information, 1);
}

#[test]
fn quaternions_are_normalised_with_a_warning_when_far_off() {
    let l =
        parse("VERTEX_SE3:QUAT 0 0 0 0 0 0 0 2\nVERTEX_SE3:QUAT 1 0 0 0 0 0 0.0000001 1.0000005\n");
    assert_eq!(l.warnings.len(), 1, "{:?}", l.warnings);
    assert_eq!(l.warnings[0].line, 1);
    assert!(
        l.warnings[0].message.contains("norm 2"),
        "{}",
        l.warnings[0]
    );
    for v in l.graph.vertices.values() {
        let Vertex::Se3(p) = v else { panic!() };
        let [.., qx, qy, qz, qw] = p.to_translation_quaternion();
        assert!(((qx * qx + qy * qy + qz * qz + qw * qw) - 1.0).abs() < 1e-15);
    }
    check(
        &error("VERTEX_SE3:QUAT 0 0 0 0 0 0 0 0\n"),
        1,
        Some("quaternion"),
        "zero",
    );
    // Huge components neither overflow nor fail.
    let l = parse("VERTEX_SE3:QUAT 0 0 0 0 1e300 0 0 1e300\n");
    let Vertex::Se3(p) = l.graph.vertices[&0] else {
        panic!()
    };
    assert!((p.to_translation_quaternion()[3] - 0.5f64.sqrt()).abs() < 1e-15);
}

#[test]
fn duplicate_and_unknown_vertices() {
    let e = error("VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 0 0 0\n\nVERTEX_SE2 1 5 0 0\n");
    check(
        &e,
        4,
        Some("id"),
        "vertex 1 is defined twice (first on line 2)",
    );
    let e = error("VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 0 0 0\nEDGE_SE2 0 2 1 0 0 1 0 0 1 0 1\n");
    check(&e, 3, Some("to"), "vertex 2 is not defined");
    let e = error("VERTEX_SE2 0 0 0 0\nEDGE_SE2 7 0 1 0 0 1 0 0 1 0 1\nVERTEX_SE2 1 0 0 0\n");
    check(&e, 2, Some("from"), "vertex 7 is not defined");
    check(
        &error("VERTEX_SE2 0 0 0 0\nFIX 0 3\n"),
        2,
        Some("id[1]"),
        "FIX names vertex 3",
    );
}

#[test]
fn vertex_kinds_must_fit_the_edges() {
    let e = error("VERTEX_SE2 0 0 0 0\nVERTEX_XY 1 0 0\nEDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\n");
    check(
        &e,
        3,
        None,
        "EDGE_SE2 needs a VERTEX_SE2 at its `to` end, but vertex 1 is a VERTEX_XY",
    );
    let e = error("VERTEX_SE2 0 0 0 0\nVERTEX_XY 1 0 0\nEDGE_SE2_XY 1 0 1 0 1 0 1\n");
    check(&e, 3, None, "at its `from` end");
    let e = error("EDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\nEDGE_SE2_XY 0 1 1 0 1 0 1\n");
    check(&e, 2, Some("to"), "vertex 1 is a landmark here but a pose");
    let e = error("VERTEX_SE2 0 0 0 0\nVERTEX_SE3:QUAT 1 0 0 0 0 0 0 1\n");
    check(&e, 2, None, "mixed 2D and 3D");
}

#[test]
fn empty_binary_and_unknown_files() {
    check(&error(""), 0, None, "empty");
    check(&error("\n\n# only a comment\n   \n"), 0, None, "empty");
    let e = error("FOO 1 2\nBAR\nFOO 3\n");
    check(
        &e,
        0,
        None,
        "all 3 records have tags that g2o does not know",
    );
    assert!(e.to_string().contains("`FOO`, on line 1"), "{e}");
    let e = error_as(G2O_2D, Format::Toro);
    check(&e, 0, None, "is this a TORO file?");

    let e = parse_graph_bytes(
        b"VERTEX_SE2 0 0 0 0\nVERTEX\0SE2",
        "test.g2o",
        Format::G2o,
        &ReadOptions::default(),
    )
    .unwrap_err();
    check(&e, 2, None, "not a text file: a NUL byte at byte 25");
    let e = parse_graph_bytes(
        b"VERTEX_SE2 0 0 0 0\n\n\xff\xfe",
        "test.g2o",
        Format::G2o,
        &ReadOptions::default(),
    )
    .unwrap_err();
    check(&e, 3, None, "invalid UTF-8 at byte 20");
    check(&error("VERTEX_SE2 0 0 0 0\0\n"), 1, None, "NUL byte");

    // The same through a file on disk.
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("binary.g2o");
    std::fs::write(&path, [0x7f, b'E', b'L', b'F', 2, 1, 1, 0, 0, 0]).unwrap();
    let e = read_graph(&path, &ReadOptions::default()).unwrap_err();
    assert!(matches!(e.kind, FileErrorKind::Binary { .. }), "{e}");
    let path = dir.path().join("empty.g2o");
    std::fs::write(&path, "").unwrap();
    let e = read_graph(&path, &ReadOptions::default()).unwrap_err();
    assert!(matches!(e.kind, FileErrorKind::Empty), "{e}");
    assert_eq!(e.to_string(), format!("{}: {}", path.display(), e.kind));
    let missing = dir.path().join("missing.g2o");
    let e = read_graph(&missing, &ReadOptions::default()).unwrap_err();
    assert_eq!(e.line, 0);
    assert!(
        e.to_string()
            .starts_with(&format!("{}: cannot read: ", missing.display())),
        "{e}"
    );
}

#[test]
fn unknown_records_and_extra_fields_are_warnings() {
    let text = "VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 0 0 0 extra\nEQUIV 0 1\nSOMETHING 1\nSOMETHING 2\n\
                EDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\n";
    let l = parse(text);
    assert_eq!(l.graph.vertices.len(), 2);
    let shown: Vec<String> = l.warnings.iter().map(|w| w.to_string()).collect();
    assert_eq!(shown.len(), 3, "{shown:?}");
    assert!(
        shown[0].starts_with("test.g2o:2: VERTEX_SE2 has 4 fields; 1 more after `theta` ignored")
    );
    assert!(
        shown[1].starts_with("test.g2o:3: unknown record `EQUIV` ignored"),
        "{shown:?}"
    );
    assert!(
        shown[2].starts_with("test.g2o:4: unknown record `SOMETHING` ignored (2 lines"),
        "{shown:?}"
    );
}

#[test]
fn many_warnings_are_summarised() {
    let mut text = String::new();
    for i in 0..100 {
        text.push_str(&format!("VERTEX_SE3:QUAT {i} 0 0 0 0 0 0 1.1\n"));
    }
    let l = parse(&text);
    assert_eq!(l.warnings.len(), 21);
    assert_eq!(l.warnings[20].line, 0);
    assert!(
        l.warnings[20].to_string().contains("80 more warnings"),
        "{}",
        l.warnings[20]
    );
}

#[test]
fn graphs_that_cannot_be_written() {
    let mut g = parse(G2O_2D).graph;
    let e = write_graph_to(&g, &mut Vec::new(), "out.graph", Format::Toro).unwrap_err();
    assert!(e.to_string().contains("TORO has no landmarks"), "{e}");
    g.edges[0].information[(0, 1)] = 1.0;
    let e = write_graph_to(&g, &mut Vec::new(), "out.g2o", Format::G2o).unwrap_err();
    assert!(e.to_string().contains("not exactly symmetric"), "{e}");
    assert!(e.to_string().contains("line 6"), "{e}");
    let mut g = parse(G2O_2D).graph;
    g.edges[0].to = 99;
    let e = write_graph_to(&g, &mut Vec::new(), "out.g2o", Format::G2o).unwrap_err();
    assert!(e.to_string().contains("vertex 99 does not exist"), "{e}");
}

// ---------------------------------------------------------------------------------------------
// atomic writes

fn dir_entries(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

#[test]
fn writing_into_a_missing_directory_fails_cleanly() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("no/such/dir/out.g2o");
    let g = parse(G2O_2D).graph;
    let e = write_graph(&g, &path, Format::G2o).unwrap_err();
    assert!(matches!(e.kind, FileErrorKind::Io { .. }), "{e}");
    assert!(!path.exists());
    assert!(dir_entries(dir.path()).is_empty());
}

#[test]
fn a_failed_write_leaves_the_old_file_alone() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("graph.graph");
    let g = parse(G2O_2D).graph;
    write_graph(&g, &path, Format::G2o).unwrap();
    let before = std::fs::read(&path).unwrap();
    // TORO fails at the landmark vertex, after the poses went to the temporary file.
    let e = write_graph(&g, &path, Format::Toro).unwrap_err();
    assert!(matches!(e.kind, FileErrorKind::Unwritable(_)), "{e}");
    assert_eq!(std::fs::read(&path).unwrap(), before);
    assert_eq!(dir_entries(dir.path()), vec!["graph.graph"]);
    // So does a failure of the writing itself, midway.
    let e = write_atomically(&path, |w| {
        w.write_all(b"half a file")?;
        Err(std::io::Error::other("disk full"))
    })
    .unwrap_err();
    assert!(e.to_string().contains("disk full"), "{e}");
    assert_eq!(std::fs::read(&path).unwrap(), before);
    assert_eq!(dir_entries(dir.path()), vec!["graph.graph"]);
    // A successful write replaces it.
    write_atomically(&path, |w| w.write_all(b"new")).unwrap();
    assert_eq!(std::fs::read(&path).unwrap(), b"new");
    assert_eq!(dir_entries(dir.path()), vec!["graph.graph"]);
}

#[cfg(unix)]
#[test]
fn written_files_get_ordinary_permissions() {
    use std::os::unix::fs::PermissionsExt;
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("out.g2o");
    write_graph(&parse(G2O_2D).graph, &path, Format::G2o).unwrap();
    let mode = std::fs::metadata(&path).unwrap().permissions().mode() & 0o777;
    assert_eq!(mode, 0o644);
    std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o640)).unwrap();
    write_graph(&parse(G2O_2D).graph, &path, Format::G2o).unwrap();
    let mode = std::fs::metadata(&path).unwrap().permissions().mode() & 0o777;
    assert_eq!(mode, 0o640, "an overwritten file keeps its permissions");
}

#[test]
fn write_graph_and_read_graph_round_trip_on_disk() {
    let dir = tempfile::tempdir().unwrap();
    let g = parse(G2O_3D).graph;
    let path = dir.path().join("out.g2o");
    write_graph(&g, &path, Format::G2o).unwrap();
    assert_eq!(read_graph(&path, &ReadOptions::default()).unwrap().graph, g);
    let mut g2 = parse(G2O_2D).graph;
    g2.vertices.remove(&10);
    g2.edges.pop();
    let path = dir.path().join("out.graph");
    write_graph(&g2, &path, Format::Toro).unwrap();
    assert_eq!(
        read_graph(&path, &ReadOptions::default()).unwrap().graph,
        g2
    );
}

// ---------------------------------------------------------------------------------------------
// trajectories

#[test]
fn tum_and_kitti_trajectories() {
    let dir = tempfile::tempdir().unwrap();
    let poses2 = [
        Se2::new(0.0, 0.0, 0.0),
        Se2::new(1.0, 2.0, PI / 2.0),
        Se2::new(-1.0, 0.5, -3.0),
    ];
    let poses: Vec<Se3> = poses2.iter().map(se2_to_se3).collect();
    let p = poses[1];
    let [x, y, z, qx, qy, qz, qw] = p.to_translation_quaternion();
    assert_eq!((x, y, z, qx, qy), (1.0, 2.0, 0.0, 0.0, 0.0));
    assert!((qz - (PI / 4.0).sin()).abs() < 1e-16 && (qw - (PI / 4.0).cos()).abs() < 1e-16);

    let tum = dir.path().join("traj.tum");
    let stamped: Vec<(f64, Se3)> = poses
        .iter()
        .enumerate()
        .map(|(k, p)| (k as f64 * 0.1, *p))
        .collect();
    write_tum(&stamped, &tum).unwrap();
    let text = std::fs::read_to_string(&tum).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), 3);
    for (line, (t, p)) in lines.iter().zip(&stamped) {
        let v: Vec<f64> = line.split(' ').map(|s| s.parse().unwrap()).collect();
        assert_eq!(v[0], *t);
        assert_eq!(v[1..], p.to_translation_quaternion());
    }

    let kitti = dir.path().join("traj.kitti");
    write_kitti(&poses, &kitti).unwrap();
    let text = std::fs::read_to_string(&kitti).unwrap();
    for (line, p) in text.lines().zip(&poses) {
        let v: Vec<f64> = line.split(' ').map(|s| s.parse().unwrap()).collect();
        assert_eq!(v.len(), 12);
        let m = p.matrix();
        for r in 0..3 {
            for c in 0..4 {
                assert_eq!(v[4 * r + c], m[(r, c)]);
            }
        }
    }
    let bad = [Se3::from_parts(
        *poses[0].rotation(),
        Vector3::new(f64::NAN, 0.0, 0.0),
    )];
    assert!(write_kitti(&bad, &kitti).is_err());
    assert_eq!(
        std::fs::read_to_string(&kitti).unwrap(),
        text,
        "the old file survives"
    );
}

#[test]
fn poses_xyt_files() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("gt.txt");
    std::fs::write(
        &path,
        "0.00000 0.00000 0.00000\r\n1 0 1.25000\n\n# c\n-2 3.5 -0.5\n",
    )
    .unwrap();
    let poses = read_poses_xyt(&path).unwrap();
    assert_eq!(poses.len(), 3);
    assert_eq!(poses[2].translation(), &Vector2::new(-2.0, 3.5));
    assert!((poses[1].angle() - 1.25).abs() < 1e-15);

    let bad = |text: &str| {
        std::fs::write(&path, text).unwrap();
        read_poses_xyt(&path).unwrap_err()
    };
    let e = bad("0 0 0\n1 2\n");
    assert_eq!((e.line, e.field.as_deref()), (2, Some("theta")), "{e}");
    let e = bad("0 0 0\n1 two 0\n");
    assert_eq!((e.line, e.field.as_deref()), (2, Some("y")), "{e}");
    assert!(
        e.to_string()
            .contains(":2: field `y`: `two` is not a number"),
        "{e}"
    );
    let e = bad("0 0 0 0\n");
    assert!(e.to_string().contains("3 numbers"), "{e}");
    let e = bad("\n");
    assert!(matches!(e.kind, FileErrorKind::Empty), "{e}");
    let e = bad("0 0 nan\n");
    assert!(matches!(e.kind, FileErrorKind::NotFinite { .. }), "{e}");
}

// ---------------------------------------------------------------------------------------------
// property: random graphs round-trip bit for bit

fn info_strategy(n: usize) -> impl Strategy<Value = DMatrix<f64>> {
    (prop::collection::vec(-1.0f64..1.0, n * n), -3.0f64..6.0).prop_map(move |(a, s)| {
        let a = DMatrix::from_row_slice(n, n, &a);
        let m = (&a * a.transpose() + DMatrix::identity(n, n) * 0.05) * 10f64.powf(s);
        // Exactly symmetric, as every information in a graph is.
        DMatrix::from_fn(n, n, |i, j| if i <= j { m[(i, j)] } else { m[(j, i)] })
    })
}

fn se2_strategy() -> impl Strategy<Value = Se2> {
    (-1e3f64..1e3, -1e3f64..1e3, -PI..PI).prop_map(|(x, y, t)| Se2::new(x, y, t))
}

fn se3_strategy() -> impl Strategy<Value = Se3> {
    (
        prop::array::uniform3(-1e3f64..1e3),
        prop::array::uniform4(-1.0f64..1.0),
    )
        .prop_filter_map("zero quaternion", |(t, q)| {
            let n2: f64 = q.iter().map(|v| v * v).sum();
            (n2 > 1e-6)
                .then(|| Se3::try_from_translation_quaternion(t, q))
                .flatten()
        })
}

#[derive(Clone, Debug)]
struct EdgeSpec {
    from: Index,
    to: Index,
    landmark: bool,
    se2: Se2,
    se3: Se3,
    point: [f64; 3],
    info2: DMatrix<f64>,
    info3: DMatrix<f64>,
    info6: DMatrix<f64>,
}

fn edge_spec() -> impl Strategy<Value = EdgeSpec> {
    (
        any::<Index>(),
        any::<Index>(),
        any::<bool>(),
        se2_strategy(),
        se3_strategy(),
        prop::array::uniform3(-1e2f64..1e2),
        info_strategy(2),
        info_strategy(3),
        info_strategy(6),
    )
        .prop_map(
            |(from, to, landmark, se2, se3, point, info2, info3, info6)| EdgeSpec {
                from,
                to,
                landmark,
                se2,
                se3,
                point,
                info2,
                info3,
                info6,
            },
        )
}

/// A random graph: `three_d` or not, with landmarks or not, with vertices or edges only.
fn graph_strategy(three_d: bool, landmarks: bool) -> impl Strategy<Value = PoseGraph> {
    (
        prop::collection::btree_set(any::<u64>(), 2..16),
        prop::collection::vec(
            (
                se2_strategy(),
                se3_strategy(),
                prop::array::uniform3(-1e3f64..1e3),
            ),
            16,
        ),
        prop::collection::vec(edge_spec(), 0..20),
        prop::collection::vec(any::<Index>(), 0..3),
        any::<bool>(),
    )
        .prop_map(move |(ids, states, specs, fixed, edges_only)| {
            let ids: Vec<u64> = ids.into_iter().collect();
            let is_landmark = |k: usize| landmarks && k % 3 == 2;
            let mut g = PoseGraph::new();
            for (k, &id) in ids.iter().enumerate() {
                let (se2, se3, p) = &states[k];
                let v = match (three_d, is_landmark(k)) {
                    (false, false) => Vertex::Se2(*se2),
                    (true, false) => Vertex::Se3(*se3),
                    (false, true) => Vertex::Point2(Vector2::new(p[0], p[1])),
                    (true, true) => Vertex::Point3(Vector3::from(*p)),
                };
                g.vertices.insert(id, v);
            }
            let poses: Vec<u64> = (0..ids.len())
                .filter(|&k| !is_landmark(k))
                .map(|k| ids[k])
                .collect();
            let marks: Vec<u64> = (0..ids.len())
                .filter(|&k| is_landmark(k))
                .map(|k| ids[k])
                .collect();
            for s in specs {
                let from = *s.from.get(&poses);
                // Edges from a vertex to itself are legal but warned about; keep them out.
                let other_pose = |i: &Index| {
                    let k = i.index(poses.len());
                    if poses[k] == from {
                        poses[(k + 1) % poses.len()]
                    } else {
                        poses[k]
                    }
                };
                let (to, measurement, information) = if s.landmark && !marks.is_empty() {
                    let to = *s.to.get(&marks);
                    if three_d {
                        (to, Measurement::Point3(Vector3::from(s.point)), s.info3)
                    } else {
                        (
                            to,
                            Measurement::Point2(Vector2::new(s.point[0], s.point[1])),
                            s.info2,
                        )
                    }
                } else if three_d {
                    (other_pose(&s.to), Measurement::Se3(s.se3), s.info6)
                } else {
                    (other_pose(&s.to), Measurement::Se2(s.se2), s.info3)
                };
                g.edges.push(Edge::new(from, to, measurement, information));
            }
            for f in fixed {
                g.fixed.insert(*f.get(&ids));
            }
            if edges_only && !g.edges.is_empty() {
                g.vertices.clear();
                let named: Vec<u64> = g
                    .fixed
                    .iter()
                    .copied()
                    .filter(|&id| g.edges.iter().any(|e| e.from == id || e.to == id))
                    .collect();
                g.fixed = named.into_iter().collect();
            }
            g
        })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(128))]

    #[test]
    fn random_2d_graphs_round_trip_through_g2o(g in graph_strategy(false, true)) {
        prop_assert!(g.validate().is_ok(), "{:?}", g.validate());
        prop_assert_eq!(round_trip(&g, Format::G2o), g);
    }

    #[test]
    fn random_3d_graphs_round_trip_through_g2o(g in graph_strategy(true, true)) {
        prop_assert!(g.validate().is_ok(), "{:?}", g.validate());
        prop_assert_eq!(round_trip(&g, Format::G2o), g);
    }

    #[test]
    fn random_2d_graphs_round_trip_through_toro(g in graph_strategy(false, false)) {
        prop_assert_eq!(round_trip(&g, Format::Toro), g);
    }

    #[test]
    fn headings_beyond_pi_read_back_to_a_fixed_point(x in -1e3f64..1e3, theta in -100.0f64..100.0) {
        // An angle beyond ±π may have no exact equivalent in (−π, π]; one more trip is then
        // exact.
        let mut g = PoseGraph::new();
        g.vertices.insert(0, Vertex::Se2(Se2::new(x, 0.0, theta)));
        let once = parse_as(&to_text(&g, Format::G2o), Format::G2o).unwrap().graph;
        let Vertex::Se2(p) = g.vertices[&0] else { unreachable!() };
        let Vertex::Se2(q) = once.vertices[&0] else { unreachable!() };
        prop_assert!((p.rotation().cos() - q.rotation().cos()).abs() <= 4.5e-16);
        prop_assert!((p.rotation().sin() - q.rotation().sin()).abs() <= 4.5e-16);
        prop_assert_eq!(round_trip(&once, Format::G2o), once);
    }
}

// ---------------------------------------------------------------------------------------------
// Vertigo's robust records: switches, switch priors, switchable and max-mixture edges

const VERTIGO_2D: &str = "\
VERTEX_SE2 0 0 0 0
VERTEX_SE2 1 1 0 0
VERTEX_SE2 2 2 0 0
VERTEX_SE2 3 3 0.1 0.05
EDGE_SWITCH_PRIOR 4 1 1
EDGE_SE2 0 1 1 0 0 44.7 0 0 44.7 0 44.7
EDGE_SE2 1 2 1 0 0 44.7 0 0 44.7 0 44.7
EDGE_SE2 2 3 1 0 0 44.7 0 0 44.7 0 44.7
VERTEX_SWITCH 4 1
EDGE_SE2_SWITCHABLE 0 2 4 2 0 0 10 0 0 10 0 20
VERTEX_SWITCH 5 0.25
EDGE_SE2_SWITCHABLE 3 0 5 -3 0 0 10 0 0 10 0 20
EDGE_SE2_MAXMIX 1 3 1e-7 2 0.1 0.05 10 1 0 10 0 20
";

const INFO6: &str = "100 0 0 0 0 0 100 0 0 0 0 100 0 0 0 400 0 0 400 0 400";

fn vertigo_3d() -> String {
    format!(
        "VERTEX_SE3:QUAT 0 0 0 0 0 0 0 1\n\
         VERTEX_SE3:QUAT 1 1 0 0 0 0 0 1\n\
         VERTEX_SE3:QUAT 2 2 0 0.5 0 0 0.0998334 0.9950042\n\
         EDGE_SE3:QUAT 0 1 1 0 0 0 0 0 1 {INFO6}\n\
         EDGE_SE3:QUAT 1 2 1 0 0.5 0 0 0.0998334 0.9950042 {INFO6}\n\
         VERTEX_SWITCH 3 1\n\
         EDGE_SWITCH_PRIOR 3 1 1\n\
         EDGE_SE3_SWITCHABLE 0 2 3 2 0 0.5 0 0 0.0998334 0.9950042 {INFO6}\n\
         EDGE_SE3:QUAT_SWITCHABLE 2 0 3 -2 0 0 0 0 0 1 {INFO6}\n"
    )
}

#[test]
fn vertigo_2d_reads_and_round_trips() {
    let l = parse(VERTIGO_2D);
    assert!(l.warnings.is_empty(), "{:?}", l.warnings);
    let g = &l.graph;
    assert_eq!(g.vertices.len(), 4, "switches are not vertices");
    assert_eq!(g.pose_ids(), vec![0, 1, 2, 3]);
    assert_eq!(g.edges.len(), 6);
    assert_eq!(g.loop_closures().count(), 3);
    assert_eq!(g.switches.len(), 2);
    // The prior came before its switch (line 5 vs 9).
    assert_eq!(
        g.switches[&4],
        Switch {
            value: 1.0,
            prior: Some((1.0, 1.0)),
            line: 9
        }
    );
    assert_eq!(g.switches[&4].line, 9);
    assert_eq!(g.switches[&5].value, 0.25);
    assert_eq!(g.switches[&5].prior, None);
    let tags: Vec<Option<RobustTag>> = g.edges.iter().map(|e| e.robust).collect();
    assert_eq!(
        tags,
        vec![
            None,
            None,
            None,
            Some(RobustTag::Switchable { switch: 4 }),
            Some(RobustTag::Switchable { switch: 5 }),
            Some(RobustTag::MaxMixture { weight: 1e-7 }),
        ]
    );
    let e = &g.edges[5];
    assert_eq!((e.from, e.to, e.line), (1, 3, 13));
    assert_eq!(e.information[(0, 1)], 1.0);
    assert_eq!(e.information[(2, 2)], 20.0);
    assert!(g.validate().is_ok(), "{:?}", g.validate());

    let text = to_text(g, Format::G2o);
    let lines: Vec<&str> = text.lines().collect();
    // Vertigo's layout: the poses, the switches, their priors, then the edges in order.
    assert!(lines[3].starts_with("VERTEX_SE2 3 "), "{text}");
    assert_eq!(lines[4], "VERTEX_SWITCH 4 1");
    assert_eq!(lines[5], "VERTEX_SWITCH 5 0.25");
    assert_eq!(lines[6], "EDGE_SWITCH_PRIOR 4 1 1");
    assert_eq!(lines[10], "EDGE_SE2_SWITCHABLE 0 2 4 2 0 0 10 0 0 10 0 20");
    assert_eq!(lines[11], "EDGE_SE2_SWITCHABLE 3 0 5 -3 0 0 10 0 0 10 0 20");
    assert!(
        lines[12].starts_with("EDGE_SE2_MAXMIX 1 3 1e-7 2 0.1 0.05 10 1 0 10 0 20"),
        "{text}"
    );
    assert_eq!(&round_trip(g, Format::G2o), g);
    // Equality sees the tags and the switches.
    let mut plain = g.clone();
    plain.edges[3].robust = None;
    assert_ne!(&plain, g);
    let mut other = g.clone();
    other.switches.get_mut(&5).unwrap().value = 0.5;
    assert_ne!(&other, g);
}

#[test]
fn vertigo_3d_reads_and_round_trips_under_both_tags() {
    let l = parse(&vertigo_3d());
    assert!(l.warnings.is_empty(), "{:?}", l.warnings);
    let g = &l.graph;
    assert!(g.is_3d());
    assert_eq!(g.switches.len(), 1);
    assert_eq!(g.switches[&3].prior, Some((1.0, 1.0)));
    // Vertigo's name and g2o's read the same; the two edges share one switch.
    assert_eq!(g.edges[2].robust, Some(RobustTag::Switchable { switch: 3 }));
    assert_eq!(g.edges[3].robust, Some(RobustTag::Switchable { switch: 3 }));
    assert_eq!(g.edges[3].information[(5, 5)], 400.0);
    match g.edges[2].measurement {
        Measurement::Se3(p) => {
            let [x, _, z, _, _, qz, qw] = p.to_translation_quaternion();
            assert_eq!((x, z), (2.0, 0.5));
            assert!((qz - 0.0998334).abs() < 1e-6 && qw > 0.99);
        }
        m => panic!("{m:?}"),
    }
    let text = to_text(g, Format::G2o);
    assert_eq!(text.matches("EDGE_SE3_SWITCHABLE ").count(), 2, "{text}");
    assert!(
        text.contains("EDGE_SE3_SWITCHABLE 2 0 3 -2 0 0 0 0 0 1 100 0"),
        "{text}"
    );
    assert_eq!(&round_trip(g, Format::G2o), g);
}

#[test]
fn robust_graphs_built_in_code_round_trip() {
    let mut g = parse(G2O_2D).graph;
    g.edges[2].robust = Some(RobustTag::Switchable { switch: 11 });
    g.edges[1].robust = Some(RobustTag::MaxMixture { weight: 1.0 });
    g.switches.insert(
        11,
        Switch {
            value: 0.7,
            prior: Some((1.0, 4.0)),
            line: 0,
        },
    );
    // An unused switch is allowed too.
    g.switches.insert(
        12,
        Switch {
            value: -3.5e-9,
            prior: None,
            line: 0,
        },
    );
    assert!(g.validate().is_ok(), "{:?}", g.validate());
    let back = round_trip(&g, Format::G2o);
    assert_eq!(back, g, "lines are not compared");
    assert_ne!(back.switches[&11].line, 0);
}

#[test]
fn switchable_edges_are_ordinary_edges_to_the_plain_solve() {
    let g = parse(VERTIGO_2D).graph;
    let mut plain = g.clone();
    plain.switches.clear();
    for e in &mut plain.edges {
        e.robust = None;
    }
    let built = build_problem(&g, &g.vertices, ErrorConvention::G2o, "test.g2o").unwrap();
    assert_eq!(built.problem.num_factors(), g.edges.len());
    assert_eq!(
        built.problem.num_variables(),
        4,
        "switches are not variables there"
    );
    let with = chi2(&g, &g.vertices, ErrorConvention::G2o).unwrap();
    let without = chi2(&plain, &plain.vertices, ErrorConvention::G2o).unwrap();
    assert_eq!(with, without);
    assert!(with > 0.0);
}

#[test]
fn bad_robust_records_name_their_line_and_field() {
    let head = "VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\nVERTEX_SE2 2 2 0 0\n";
    let e = |tail: &str| error(&format!("{head}{tail}"));
    // VERTEX_SWITCH
    check(&e("VERTEX_SWITCH 5\n"), 4, Some("value"), "missing");
    check(
        &e("VERTEX_SWITCH 5 on\n"),
        4,
        Some("value"),
        "`on` is not a number",
    );
    check(
        &e("VERTEX_SWITCH 5 nan\n"),
        4,
        Some("value"),
        "not a finite number",
    );
    check(&e("VERTEX_SWITCH -5 1\n"), 4, Some("id"), "not a vertex id");
    check(
        &e("VERTEX_SWITCH 2 1\n"),
        4,
        Some("id"),
        "vertex 2 is defined twice (first on line 3)",
    );
    check(
        &e("VERTEX_SWITCH 5 1\nVERTEX_SE2 5 0 0 0\n"),
        5,
        Some("id"),
        "vertex 5 is defined twice (first on line 4)",
    );
    check(
        &e("VERTEX_SWITCH 5 1\nFIX 5\n"),
        5,
        Some("id[0]"),
        "FIX names switch 5; fixing switch variables is not supported",
    );
    // EDGE_SWITCH_PRIOR
    let s = "VERTEX_SWITCH 5 1\n";
    for (text, line, field, needle) in [
        (
            format!("{s}EDGE_SWITCH_PRIOR 5 1\n"),
            5,
            Some("information"),
            "missing",
        ),
        (
            format!("{s}EDGE_SWITCH_PRIOR x 1 1\n"),
            5,
            Some("switch"),
            "`x` is not a vertex id",
        ),
        (
            format!("{s}EDGE_SWITCH_PRIOR 5 one 1\n"),
            5,
            Some("prior"),
            "`one` is not a number",
        ),
        (
            format!("{s}EDGE_SWITCH_PRIOR 5 1 inf\n"),
            5,
            Some("information"),
            "not a finite number",
        ),
        (
            format!("{s}EDGE_SWITCH_PRIOR 5 1 0\n"),
            5,
            Some("information"),
            "`0` is out of range: the information of a switch prior must be positive",
        ),
        (
            format!("{s}EDGE_SWITCH_PRIOR 5 1 -2\n"),
            5,
            Some("information"),
            "must be positive",
        ),
    ] {
        check(&e(&text), line, field, needle);
    }
    let unknown = e("EDGE_SWITCH_PRIOR 6 1 1\nVERTEX_SWITCH 5 1\n");
    check(
        &unknown,
        4,
        Some("switch"),
        "switch 6 is not defined in this file (there is no `VERTEX_SWITCH 6`)",
    );
    assert!(
        matches!(unknown.kind, FileErrorKind::UnknownSwitch { id: 6 }),
        "{unknown:?}"
    );
    check(
        &e("EDGE_SWITCH_PRIOR 1 1 1\n"),
        4,
        Some("switch"),
        "1 is a VERTEX_SE2, not a switch",
    );
    check(
        &e(&format!(
            "{s}EDGE_SWITCH_PRIOR 5 1 1\nEDGE_SWITCH_PRIOR 5 1 2\n"
        )),
        6,
        Some("switch"),
        "switch 5 has a second prior (the first is on line 5)",
    );
    // EDGE_SE2_SWITCHABLE
    check(
        &e("EDGE_SE2_SWITCHABLE 0 2\n"),
        4,
        Some("switch"),
        "missing",
    );
    let truncated = e(&format!("{s}EDGE_SE2_SWITCHABLE 0 2 5 2 0 0 1 0 0 1 0\n"));
    check(&truncated, 5, Some("information[5]"), "missing");
    assert!(
        matches!(
            truncated.kind,
            FileErrorKind::MissingField {
                found: 11,
                expected: 12,
                ..
            }
        ),
        "{truncated:?}"
    );
    for (text, line, field, needle) in [
        (
            "EDGE_SE2_SWITCHABLE 0 2 s 2 0 0 1 0 0 1 0 1\n".to_owned(),
            4,
            Some("switch"),
            "`s` is not a vertex id",
        ),
        (
            format!("{s}EDGE_SE2_SWITCHABLE 0 2 5 2 0 x 1 0 0 1 0 1\n"),
            5,
            Some("theta"),
            "`x` is not a number",
        ),
        (
            "EDGE_SE2_SWITCHABLE 0 2 7 2 0 0 1 0 0 1 0 1\n".to_owned(),
            4,
            Some("switch"),
            "switch 7 is not defined",
        ),
        (
            "EDGE_SE2_SWITCHABLE 0 2 1 2 0 0 1 0 0 1 0 1\n".to_owned(),
            4,
            Some("switch"),
            "1 is a VERTEX_SE2, not a switch",
        ),
        (
            format!("{s}EDGE_SE2_SWITCHABLE 0 5 5 2 0 0 1 0 0 1 0 1\n"),
            5,
            Some("to"),
            "vertex 5 is a switch (the VERTEX_SWITCH on line 4), not a VERTEX_SE2",
        ),
        (
            format!("{s}EDGE_SE2 5 1 2 0 0 1 0 0 1 0 1\n"),
            5,
            Some("from"),
            "vertex 5 is a switch",
        ),
        (
            format!("{s}EDGE_SE2_SWITCHABLE 0 2 5 2 0 0 1 2 0 1 0 1\n"),
            5,
            Some("information"),
            "not positive definite",
        ),
        (
            format!("{s}EDGE_SE3_SWITCHABLE 0 2 5 0 0 0 0 0 0 1 {INFO6}\n"),
            5,
            None,
            "mixed 2D and 3D",
        ),
    ] {
        check(&e(&text), line, field, needle);
    }
    // A switch in a file without poses may not be an edge's end either.
    check(
        &error("VERTEX_SWITCH 1 1\nEDGE_SE2_SWITCHABLE 0 1 1 1 0 0 1 0 0 1 0 1\n"),
        2,
        Some("to"),
        "vertex 1 is a switch",
    );
    // EDGE_SE2_MAXMIX
    check(&e("EDGE_SE2_MAXMIX 0 2\n"), 4, Some("weight"), "missing");
    for weight in ["0", "1.5", "-1e-3"] {
        check(
            &e(&format!("EDGE_SE2_MAXMIX 0 2 {weight} 2 0 0 1 0 0 1 0 1\n")),
            4,
            Some("weight"),
            &format!("`{weight}` is out of range: the null-hypothesis weight must be in (0, 1]"),
        );
    }
    check(
        &e("EDGE_SE2_MAXMIX 0 2 nan 2 0 0 1 0 0 1 0 1\n"),
        4,
        Some("weight"),
        "`nan` is not a finite number",
    );
    check(
        &e("EDGE_SE2_MAXMIX 0 2 0.5 2 0 0 1 0 0 1 0\n"),
        4,
        Some("information[5]"),
        "missing",
    );
    check(
        &e("EDGE_SE2_MAXMIX 0 9 0.5 2 0 0 1 0 0 1 0 1\n"),
        4,
        Some("to"),
        "vertex 9 is not defined",
    );
    // EDGE_SE3_SWITCHABLE and EDGE_SE3:QUAT_SWITCHABLE
    let head3 =
        "VERTEX_SE3:QUAT 0 0 0 0 0 0 0 1\nVERTEX_SE3:QUAT 1 1 0 0 0 0 0 1\nVERTEX_SWITCH 2 1\n";
    let e3 = |tail: &str| error(&format!("{head3}{tail}"));
    check(
        &e3("EDGE_SE3_SWITCHABLE 0 1 2 0 0 0 0 0 0\n"),
        4,
        Some("qw"),
        "missing",
    );
    let short = e3("EDGE_SE3:QUAT_SWITCHABLE 0 1 2 0 0 0 0 0 0 1 1 0 0\n");
    check(&short, 4, Some("information[3]"), "missing");
    assert!(
        short
            .to_string()
            .contains("EDGE_SE3:QUAT_SWITCHABLE has 31"),
        "{short}"
    );
    check(
        &e3(&format!(
            "EDGE_SE3:QUAT_SWITCHABLE 0 1 2 0 0 0 0 0 0 0 {INFO6}\n"
        )),
        4,
        Some("quaternion"),
        "zero",
    );
    check(
        &e3(&format!(
            "EDGE_SE3_SWITCHABLE 0 1 3 0 0 0 0 0 0 1 {INFO6}\n"
        )),
        4,
        Some("switch"),
        "switch 3 is not defined",
    );
    check(
        &e3(&format!(
            "EDGE_SE3_SWITCHABLE 0 1 q 0 0 0 0 0 0 1 {INFO6}\n"
        )),
        4,
        Some("switch"),
        "`q` is not a vertex id",
    );
    check(
        &e3("EDGE_SE2_SWITCHABLE 0 1 2 1 0 0 1 0 0 1 0 1\n"),
        4,
        None,
        "mixed 2D and 3D",
    );
}

#[test]
fn robust_records_are_g2o_only() {
    // TORO does not know them: unknown records, warned about.
    let l = parse_as(
        "VERTEX2 0 0 0 0\nVERTEX2 1 1 0 0\nVERTEX_SWITCH 2 1\n",
        Format::Toro,
    )
    .unwrap();
    assert!(l.graph.switches.is_empty());
    assert_eq!(l.warnings.len(), 1, "{:?}", l.warnings);
    // ... and cannot store them.
    let g = parse(VERTIGO_2D).graph;
    let e = write_graph_to(&g, &mut Vec::new(), "out.graph", Format::Toro).unwrap_err();
    assert!(
        e.to_string().contains("TORO has no switch variables"),
        "{e}"
    );
    let mut maxmix = g.clone();
    maxmix.switches.clear();
    maxmix.edges.truncate(3);
    maxmix.edges[2].robust = Some(RobustTag::MaxMixture { weight: 0.5 });
    let e = write_graph_to(&maxmix, &mut Vec::new(), "out.graph", Format::Toro).unwrap_err();
    assert!(
        e.to_string()
            .contains("TORO has no switchable or max-mixture edges, and edge 2 → 3 is one"),
        "{e}"
    );
}

#[test]
fn validate_checks_switches_and_weights() {
    let g = parse(VERTIGO_2D).graph;
    let invalid = |change: &dyn Fn(&mut PoseGraph), needle: &str| {
        let mut bad = g.clone();
        change(&mut bad);
        let e = bad.validate().unwrap_err();
        assert!(e.to_string().contains(needle), "`{e}` lacks `{needle}`");
        // The writer refuses what validate rejects, and says why.
        let w = write_graph_to(&bad, &mut Vec::new(), "out.g2o", Format::G2o).unwrap_err();
        assert!(matches!(w.kind, FileErrorKind::Unwritable(_)), "{w}");
        assert!(w.to_string().contains(needle), "{w}");
        e
    };
    let e = invalid(
        &|g| {
            g.switches.remove(&5);
        },
        "edge #4 (3 → 0, line 12): it is governed by switch 5, which is not in the graph",
    );
    assert_eq!(e.edge, Some(4));
    for weight in [0.0, -1.0, 1.0000001, f64::NAN, f64::INFINITY] {
        invalid(
            &|g| g.edges[5].robust = Some(RobustTag::MaxMixture { weight }),
            "max-mixture weight",
        );
    }
    let switch = |value, prior| Switch {
        value,
        prior,
        line: 0,
    };
    let e = invalid(
        &|g| {
            g.switches.insert(2, switch(1.0, None));
        },
        "switch 2: its id is also the id of a VERTEX_SE2",
    );
    assert_eq!(e.vertex, Some(2));
    invalid(
        &|g| {
            g.switches.insert(5, switch(f64::NAN, None));
        },
        "switch 5: its value is not finite",
    );
    invalid(
        &|g| {
            g.switches
                .insert(5, switch(1.0, Some((f64::INFINITY, 1.0))));
        },
        "switch 5: the mean of its prior is not finite",
    );
    for information in [0.0, -1.0, f64::NAN, f64::INFINITY] {
        invalid(
            &|g| {
                g.switches.insert(5, switch(1.0, Some((1.0, information))));
            },
            "the information of its prior",
        );
    }
    // Without vertices a switch id may not be an edge's end.
    let mut edges_only = g.clone();
    edges_only.vertices.clear();
    assert!(edges_only.validate().is_ok(), "{:?}", edges_only.validate());
    edges_only.switches.insert(3, switch(1.0, None));
    let e = edges_only.validate().unwrap_err();
    assert!(
        e.to_string().contains("its id is also an edge's end"),
        "{e}"
    );
    // A tag no g2o record holds passes validate but cannot be written.
    let mut landmark = parse(G2O_2D).graph;
    landmark.edges[3].robust = Some(RobustTag::MaxMixture { weight: 0.5 });
    assert!(landmark.validate().is_ok());
    let e = write_graph_to(&landmark, &mut Vec::new(), "out.g2o", Format::G2o).unwrap_err();
    assert!(
        e.to_string()
            .contains("edge 2 → 10 is a max-mixture EDGE_SE2_XY, which no g2o record holds"),
        "{e}"
    );
}

/// A random graph of [`graph_strategy`] with some pose-to-pose edges made switchable (some
/// sharing a switch) and, in 2D, some max-mixture, plus a switch that governs nothing.
fn robust_graph_strategy(three_d: bool) -> impl Strategy<Value = PoseGraph> {
    (
        graph_strategy(three_d, true),
        prop::collection::vec((-2.0f64..2.0, any::<bool>(), 1e-9f64..=1.0, 0u8..4), 20),
    )
        .prop_map(move |(mut g, params)| {
            let used: std::collections::BTreeSet<u64> = g
                .vertices
                .keys()
                .copied()
                .chain(g.edges.iter().flat_map(|e| [e.from, e.to]))
                .collect();
            let mut next = 0u64;
            let mut fresh = || {
                while used.contains(&next) {
                    next += 1;
                }
                next += 1;
                next - 1
            };
            let mut last = None;
            for (e, &(value, prior, weight, kind)) in g.edges.iter_mut().zip(&params) {
                if !e.measurement.is_between_poses() {
                    continue;
                }
                let switch = match (kind, last) {
                    (0, _) => continue,
                    (1, _) if !three_d => {
                        e.robust = Some(RobustTag::MaxMixture { weight });
                        continue;
                    }
                    (3, Some(id)) => id,
                    _ => {
                        let id = fresh();
                        g.switches.insert(
                            id,
                            Switch {
                                value,
                                prior: prior.then_some((value * 0.5, 1.0 + value.abs())),
                                line: 0,
                            },
                        );
                        id
                    }
                };
                e.robust = Some(RobustTag::Switchable { switch });
                last = Some(switch);
            }
            let unused = fresh();
            g.switches.insert(
                unused,
                Switch {
                    value: 1.0,
                    prior: None,
                    line: 0,
                },
            );
            g
        })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn random_robust_2d_graphs_round_trip_through_g2o(g in robust_graph_strategy(false)) {
        prop_assert!(g.validate().is_ok(), "{:?}", g.validate());
        prop_assert_eq!(round_trip(&g, Format::G2o), g);
    }

    #[test]
    fn random_robust_3d_graphs_round_trip_through_g2o(g in robust_graph_strategy(true)) {
        prop_assert!(g.validate().is_ok(), "{:?}", g.validate());
        prop_assert_eq!(round_trip(&g, Format::G2o), g);
    }
}

// ---------------------------------------------------------------------------------------------
// the real datasets

fn dataset(name: &str) -> Option<PathBuf> {
    let path = datasets()?.join(name);
    if path.is_file() {
        Some(path)
    } else {
        eprintln!("skipped: {} is missing", path.display());
        None
    }
}

/// Reads a dataset, checks its counts, that it has no warnings, and that writing and reading it
/// back gives the same graph bit for bit.
fn check_dataset(name: &str, three_d: bool, poses: usize, odometry: usize, loops: usize) {
    let Some(path) = dataset(name) else { return };
    let l = read_graph(&path, &ReadOptions::default()).unwrap_or_else(|e| panic!("{e}"));
    assert!(l.warnings.is_empty(), "{name}: {:?}", l.warnings);
    assert_eq!(l.repaired_information, 0);
    let g = &l.graph;
    assert_eq!(g.is_3d(), three_d, "{name}");
    assert_eq!(g.vertices.len(), poses, "{name}: vertices");
    assert_eq!(g.pose_ids().len(), poses, "{name}: poses");
    assert_eq!(g.edges.len(), odometry + loops, "{name}: edges");
    assert_eq!(g.odometry().count(), odometry, "{name}: odometry");
    assert_eq!(g.loop_closures().count(), loops, "{name}: loop closures");
    assert!(g.validate().is_ok(), "{name}: {:?}", g.validate());
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join(name);
    write_graph(g, &out, Format::G2o).unwrap();
    let back = read_graph(&out, &ReadOptions::default()).unwrap();
    assert!(back.warnings.is_empty());
    assert!(
        back.graph == *g,
        "{name}: the written file reads back differently"
    );
}

#[test]
fn dataset_m3500() {
    check_dataset("M3500.g2o", false, 3500, 3499, 1954);
}

#[test]
fn dataset_city10000() {
    check_dataset("city10000.g2o", false, 10000, 9999, 10688);
}

#[test]
fn dataset_intel() {
    check_dataset("intel.g2o", false, 1728, 1727, 785);
}

#[test]
fn dataset_ring() {
    // Its headings go beyond π (6.28...); most have no exact equivalent in (−π, π], and the
    // writer still reproduces them exactly.
    check_dataset("ring.g2o", false, 434, 433, 26);
}

#[test]
fn dataset_sphere2500() {
    check_dataset("sphere2500.g2o", true, 2500, 2499, 2450);
}

#[test]
fn dataset_parking_garage() {
    check_dataset("parking-garage.g2o", true, 1661, 1660, 4615);
}

#[test]
fn dataset_tiny_grid_3d() {
    check_dataset("tinyGrid3D.g2o", true, 9, 8, 3);
}

#[test]
fn dataset_m3500_information_is_as_written() {
    // The quirk of the README: 44.72 on the diagonal, kept as the file gives it.
    let Some(path) = dataset("M3500.g2o") else {
        return;
    };
    let g = read_graph(&path, &ReadOptions::default()).unwrap().graph;
    assert_eq!(
        g.edges[0].information,
        diag(&[44.72136, 44.72136, 44.72136])
    );
    assert!(g.fixed.is_empty());
}

#[test]
fn dataset_ground_truth() {
    let Some(path) = dataset("M3500_groundtruth_poses.txt") else {
        return;
    };
    let poses = read_poses_xyt(&path).unwrap();
    assert_eq!(poses.len(), 3500);
    assert_eq!(poses[1].translation(), &Vector2::new(1.0, 0.0));
    let Some(path) = dataset("sphere2500_groundtruth_poses.g2o") else {
        return;
    };
    let l = read_graph(&path, &ReadOptions::default()).unwrap();
    assert!(l.warnings.is_empty());
    assert_eq!(l.graph.vertices.len(), 2500);
    assert!(l.graph.edges.is_empty());
}

#[test]
fn dataset_m3500_isam_text_solves_to_zero() {
    let Some(path) = dataset("M3500_groundtruth_edges_isam.txt") else {
        return;
    };
    let l = read_graph(&path, &ReadOptions::default()).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(l.warnings.len(), 1, "{:?}", l.warnings);
    assert_eq!(isam_choices(&l), 1);
    let g = &l.graph;
    assert!(!g.has_vertices() && !g.is_3d());
    assert_eq!(g.pose_ids().len(), 3500);
    assert_eq!(g.edges.len(), 5598);
    assert_eq!(g.odometry().count(), 3499);
    assert_eq!(g.edges[0].information, diag(&[2500.0, 2500.0, 10000.0]));
    let job = Job {
        init: Initialization::Odometry,
        ground_truth: dataset("M3500_groundtruth_poses.txt"),
        ..Job::default()
    };
    let report = run(&l, "M3500_groundtruth_edges_isam.txt", &job, None)
        .unwrap()
        .report;
    // The measurements are noise free but printed with 6 digits (θ = 1.5708, 3.7e-6 rad off):
    // χ² 7.1e-5 is that rounding, against 0.76 from the chained start.
    assert!(report.initial_chi2 > 0.1, "{report:?}");
    assert!(report.final_chi2 < 1e-3, "{report:?}");
    if let Some(ate) = report.ate_rmse {
        assert!(ate < 1e-2, "ATE {ate} m");
    }
}

#[test]
fn dataset_sphere2500_isam_text_solves_to_zero() {
    let Some(path) = dataset("sphere2500_groundtruth_edges_isam.txt") else {
        return;
    };
    let l = read_graph(&path, &ReadOptions::default()).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(l.warnings.len(), 1, "{:?}", l.warnings);
    assert_eq!(isam_choices(&l), 1);
    let g = &l.graph;
    assert!(g.is_3d());
    assert_eq!(g.pose_ids().len(), 2500);
    assert_eq!(g.edges.len(), 4949);
    let job = Job {
        init: Initialization::Odometry,
        ..Job::default()
    };
    let report = run(&l, "sphere2500_groundtruth_edges_isam.txt", &job, None)
        .unwrap()
        .report;
    assert!(report.final_chi2 < 1e-4, "{report:?}");
}
