//! The g2o and TORO writers, and the write-to-a-temporary-file-then-rename step that keeps a
//! failed write from leaving a half-written file.

use std::fmt;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;

use nalgebra::DMatrix;
use sextant_manifolds::{Se2, So2};

use super::Format;
use super::error::{FileError, FileErrorKind};
use super::read::g2o_to_toro3_information;
use crate::graph::{Edge, Measurement, PoseGraph, RobustTag, Vertex};

/// An f64 printed so that it parses back to the same bits: Rust's shortest round-trip digits,
/// in exponent form only where the plain form would be long (|x| < 1e-5 or ≥ 1e16).
pub(crate) struct Num(pub(crate) f64);

impl fmt::Display for Num {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let a = self.0.abs();
        if a != 0.0 && !(1e-5..1e16).contains(&a) {
            write!(f, "{:e}", self.0)
        } else {
            write!(f, "{}", self.0)
        }
    }
}

/// The heading to write for a rotation stored as (cos θ, sin θ): one whose `sin_cos` gives the
/// stored pair back exactly, so that a written graph reads back bit for bit.
///
/// atan2's angle is within a few ulps of such an angle when one exists in (−π, π]; but many
/// rotations read as angles beyond ±π have none there (in ring.g2o, 161 of the 263 headings
/// near 2π), so the neighbourhoods of atan2's angle ± 2π and ± 4π are searched too, where the
/// file's own angle lies. Rotations computed in code may have no exact angle at all; then
/// atan2's is written, off by an ulp or so.
pub(crate) fn heading(r: &So2) -> f64 {
    use std::f64::consts::TAU;
    let theta = r.angle();
    for base in [
        theta,
        theta + TAU,
        theta - TAU,
        theta + 2.0 * TAU,
        theta - 2.0 * TAU,
    ] {
        if So2::from_angle(base) == *r {
            return base;
        }
        let (mut up, mut down) = (base, base);
        for _ in 0..HEADING_SEARCH_ULPS {
            up = up.next_up();
            down = down.next_down();
            if So2::from_angle(up) == *r {
                return up;
            }
            if So2::from_angle(down) == *r {
                return down;
            }
        }
    }
    theta
}

/// How many ulps either side of each candidate [`heading`] tries: atan2 and sin/cos are each
/// within an ulp or two, and ± 2π adds the rounding of 2π itself.
const HEADING_SEARCH_ULPS: usize = 16;

fn xyt(p: &Se2) -> [f64; 3] {
    let t = p.translation();
    [t.x, t.y, heading(p.rotation())]
}

/// Writes numbers separated by single spaces, each preceded by a space.
fn nums(w: &mut dyn Write, values: &[f64]) -> std::io::Result<()> {
    for &v in values {
        write!(w, " {}", Num(v))?;
    }
    Ok(())
}

fn upper_triangle(m: &DMatrix<f64>) -> Vec<f64> {
    let n = m.nrows();
    let mut out = Vec::with_capacity(n * (n + 1) / 2);
    for i in 0..n {
        for j in i..n {
            out.push(m[(i, j)]);
        }
    }
    out
}

/// Writes `graph` in `format` to `out`; `name` is used in error messages. The graph is
/// checked with [`PoseGraph::validate`] first.
pub(crate) fn write_to(
    graph: &PoseGraph,
    out: &mut dyn Write,
    name: &str,
    format: Format,
) -> Result<(), FileError> {
    graph
        .validate()
        .map_err(|e| FileError::new(name, 0, None, FileErrorKind::Unwritable(e.to_string())))?;
    let io = |e: std::io::Error| {
        FileError::new(
            name,
            0,
            None,
            FileErrorKind::Io {
                op: "cannot write",
                source: e,
            },
        )
    };
    match format {
        Format::G2o => {
            // Checked before anything is written, so that no writer is left with half a file.
            let tags = graph
                .edges
                .iter()
                .map(g2o_edge_tag)
                .collect::<Result<Vec<_>, _>>()
                .map_err(|m| FileError::new(name, 0, None, FileErrorKind::Unwritable(m)))?;
            write_g2o(graph, &tags, out).map_err(io)
        }
        Format::Toro => write_toro(graph, out, name),
    }
}

/// The g2o tag of an edge, with Vertigo's tags for robust edges; an error for robust edges
/// that no record can hold.
fn g2o_edge_tag(e: &Edge) -> Result<&'static str, String> {
    match (e.robust, &e.measurement) {
        (None, m) => Ok(m.g2o_tag()),
        (Some(RobustTag::Switchable { .. }), Measurement::Se2(_)) => Ok("EDGE_SE2_SWITCHABLE"),
        (Some(RobustTag::Switchable { .. }), Measurement::Se3(_)) => Ok("EDGE_SE3_SWITCHABLE"),
        (Some(RobustTag::MaxMixture { .. }), Measurement::Se2(_)) => Ok("EDGE_SE2_MAXMIX"),
        (Some(tag), m) => Err(format!(
            "edge {} → {} is a {} {}, which no g2o record holds (Vertigo's records are for \
             switchable SE(2) and SE(3) edges and max-mixture SE(2) edges)",
            e.from,
            e.to,
            match tag {
                RobustTag::Switchable { .. } => "switchable",
                RobustTag::MaxMixture { .. } => "max-mixture",
            },
            m.g2o_tag()
        )),
    }
}

/// Writes the graph in g2o's format, robust records in Vertigo's layout: the vertices, then the
/// switches (`VERTEX_SWITCH id value`) and their priors (`EDGE_SWITCH_PRIOR id mean
/// information`), `FIX`, and the edges in order, a switchable edge's switch id after its `to`
/// and a max-mixture edge's weight in the same place. `tags` are the edges' tags.
fn write_g2o(graph: &PoseGraph, tags: &[&str], w: &mut dyn Write) -> std::io::Result<()> {
    if graph
        .edges
        .iter()
        .any(|e| matches!(e.measurement, Measurement::Point3(_)))
    {
        // EDGE_SE3_TRACKXYZ refers to a sensor offset; measurements are kept in the pose
        // frame, so they all use the identity.
        writeln!(w, "PARAMS_SE3OFFSET 0 0 0 0 0 0 0 1")?;
    }
    for (&id, v) in &graph.vertices {
        write!(w, "{} {id}", v.g2o_tag())?;
        match v {
            Vertex::Se2(p) => nums(w, &xyt(p))?,
            Vertex::Se3(p) => nums(w, &p.to_translation_quaternion())?,
            Vertex::Point2(p) => nums(w, p.as_slice())?,
            Vertex::Point3(p) => nums(w, p.as_slice())?,
        }
        writeln!(w)?;
    }
    for (&id, s) in &graph.switches {
        writeln!(w, "VERTEX_SWITCH {id} {}", Num(s.value))?;
    }
    for (&id, s) in &graph.switches {
        if let Some((mean, information)) = s.prior {
            writeln!(
                w,
                "EDGE_SWITCH_PRIOR {id} {} {}",
                Num(mean),
                Num(information)
            )?;
        }
    }
    for id in &graph.fixed {
        writeln!(w, "FIX {id}")?;
    }
    for (e, tag) in graph.edges.iter().zip(tags) {
        write!(w, "{tag} {} {}", e.from, e.to)?;
        match e.robust {
            Some(RobustTag::Switchable { switch }) => write!(w, " {switch}")?,
            Some(RobustTag::MaxMixture { weight }) => nums(w, &[weight])?,
            None => {}
        }
        match &e.measurement {
            Measurement::Se2(p) => nums(w, &xyt(p))?,
            Measurement::Se3(p) => nums(w, &p.to_translation_quaternion())?,
            Measurement::Point2(p) => nums(w, p.as_slice())?,
            Measurement::Point3(p) => {
                write!(w, " 0")?;
                nums(w, p.as_slice())?;
            }
        }
        nums(w, &upper_triangle(&e.information))?;
        writeln!(w)?;
    }
    Ok(())
}

fn write_toro(graph: &PoseGraph, w: &mut dyn Write, name: &str) -> Result<(), FileError> {
    let io = |e: std::io::Error| {
        FileError::new(
            name,
            0,
            None,
            FileErrorKind::Io {
                op: "cannot write",
                source: e,
            },
        )
    };
    let unwritable = |what: String| {
        FileError::new(
            name,
            0,
            None,
            FileErrorKind::Unwritable(format!(
                "TORO has no landmarks, and {what}; write it as g2o"
            )),
        )
    };
    if let Some(&id) = graph.switches.keys().next() {
        return Err(FileError::new(
            name,
            0,
            None,
            FileErrorKind::Unwritable(format!(
                "TORO has no switch variables, and {id} is one; write it as g2o"
            )),
        ));
    }
    if let Some(e) = graph.edges.iter().find(|e| e.robust.is_some()) {
        return Err(FileError::new(
            name,
            0,
            None,
            FileErrorKind::Unwritable(format!(
                "TORO has no switchable or max-mixture edges, and edge {} → {} is one; write it \
                 as g2o",
                e.from, e.to
            )),
        ));
    }
    for (&id, v) in &graph.vertices {
        match v {
            Vertex::Se2(p) => {
                write!(w, "VERTEX2 {id}").map_err(io)?;
                nums(w, &xyt(p)).map_err(io)?;
            }
            Vertex::Se3(p) => {
                write!(w, "VERTEX3 {id}").map_err(io)?;
                nums(w, &euler_pose(p)).map_err(io)?;
            }
            Vertex::Point2(_) | Vertex::Point3(_) => {
                return Err(unwritable(format!("vertex {id} is a {}", v.g2o_tag())));
            }
        }
        writeln!(w).map_err(io)?;
    }
    // TORO itself ignores lines it does not know, so FIX costs it nothing and keeps the gauge.
    for id in &graph.fixed {
        writeln!(w, "FIX {id}").map_err(io)?;
    }
    for e in &graph.edges {
        write_toro_edge(w, e).map_err(io)?.map_or(Ok(()), |tag| {
            Err(unwritable(format!("edge {} → {} is a {tag}", e.from, e.to)))
        })?;
    }
    Ok(())
}

/// Writes one TORO edge; `Ok(Some(tag))` if TORO cannot store it (nothing written then).
fn write_toro_edge(w: &mut dyn Write, e: &Edge) -> std::io::Result<Option<&'static str>> {
    let i = &e.information;
    match &e.measurement {
        Measurement::Se2(p) => {
            write!(w, "EDGE2 {} {}", e.from, e.to)?;
            nums(w, &xyt(p))?;
            // TORO's order: xx, xy, yy, θθ, xθ, yθ.
            nums(
                w,
                &[
                    i[(0, 0)],
                    i[(0, 1)],
                    i[(1, 1)],
                    i[(2, 2)],
                    i[(0, 2)],
                    i[(1, 2)],
                ],
            )?;
        }
        Measurement::Se3(p) => {
            write!(w, "EDGE3 {} {}", e.from, e.to)?;
            nums(w, &euler_pose(p))?;
            nums(w, &upper_triangle(&g2o_to_toro3_information(i)))?;
        }
        m @ (Measurement::Point2(_) | Measurement::Point3(_)) => return Ok(Some(m.g2o_tag())),
    }
    writeln!(w)?;
    Ok(None)
}

/// x y z roll pitch yaw with TORO's R = Rz(yaw) · Ry(pitch) · Rx(roll).
fn euler_pose(p: &sextant_manifolds::Se3) -> [f64; 6] {
    let t = p.translation();
    let (roll, pitch, yaw) = p.rotation().quaternion().euler_angles();
    [t.x, t.y, t.z, roll, pitch, yaw]
}

/// Writes `path` through a temporary file in the same directory that is renamed over `path`
/// only once `fill` has succeeded and the data is on disk; on any failure the temporary file
/// is removed and `path` is as it was. The new file takes the permissions of the file it
/// replaces, or 0644 (`rw-r--r--`) if there was none, rather than the temporary file's 0600.
pub(crate) fn atomically(
    path: &Path,
    fill: impl FnOnce(&mut dyn Write) -> Result<(), FileError>,
) -> Result<(), FileError> {
    let dir = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    let prefix = format!(
        ".{}.",
        path.file_name()
            .map(|n| n.to_string_lossy())
            .unwrap_or_default()
    );
    let mut tmp = tempfile::Builder::new()
        .prefix(&prefix)
        .suffix(".tmp")
        .tempfile_in(dir)
        .map_err(|e| FileError::io(path, "cannot create a temporary file beside it", e))?;
    {
        let mut w = BufWriter::new(tmp.as_file_mut());
        fill(&mut w)?;
        w.flush()
            .map_err(|e| FileError::io(path, "cannot write", e))?;
    }
    tmp.as_file()
        .sync_all()
        .map_err(|e| FileError::io(path, "cannot write", e))?;
    set_permissions(tmp.as_file(), path);
    tmp.persist(path)
        .map_err(|e| FileError::io(path, "cannot replace", e.error))?;
    Ok(())
}

#[cfg(unix)]
fn set_permissions(file: &File, path: &Path) {
    use std::os::unix::fs::PermissionsExt;
    let perms = std::fs::metadata(path)
        .map(|m| m.permissions())
        .unwrap_or_else(|_| std::fs::Permissions::from_mode(0o644));
    // Best effort: a file we cannot chmod is still a correctly written file.
    let _ = file.set_permissions(perms);
}

#[cfg(not(unix))]
fn set_permissions(_file: &File, _path: &Path) {}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_round_trip() {
        for x in [
            0.0,
            -0.0,
            1.0,
            0.1,
            -44.72136,
            1e-7,
            -3.5e-300,
            f64::MIN_POSITIVE,
            5e-324,
            1e16,
            f64::MAX,
            std::f64::consts::PI,
        ] {
            let s = Num(x).to_string();
            let y: f64 = s.parse().unwrap();
            assert_eq!(x.to_bits(), y.to_bits(), "{x} printed as {s}");
        }
    }

    #[test]
    fn headings_read_back_exactly() {
        let mut misses = 0;
        for k in -20000..=20000 {
            let theta = k as f64 * 1.7e-4;
            let r = So2::from_angle(theta);
            if So2::from_angle(heading(&r)) != r {
                misses += 1;
            }
        }
        assert_eq!(misses, 0);
    }
}
