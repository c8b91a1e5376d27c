//! The g2o and TORO writers, and the write-to-a-temporary-file-then-rename step that keeps a
//! failed write from leaving a half-written file.

use std::fmt;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;

use sextant_manifolds::{Se2, So2};

use super::Format;
use super::error::{FileError, FileErrorKind};
use super::records::{self, Item};
use crate::graph::{Edge, Measurement, PoseGraph, RobustTag};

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

/// x y θ of a planar pose, θ as [`heading`] finds it.
pub(super) fn xyt(p: &Se2) -> [f64; 3] {
    let t = p.translation();
    [t.x, t.y, heading(p.rotation())]
}

/// Writes numbers separated by single spaces, each preceded by a space.
pub(super) fn nums(w: &mut dyn Write, values: &[f64]) -> std::io::Result<()> {
    for &v in values {
        write!(w, " {}", Num(v))?;
    }
    Ok(())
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
        .map_err(|e| unwritable(name, e.to_string()))?;
    match format {
        Format::G2o => write_g2o(graph, out, name),
        Format::Toro => write_toro(graph, out, name),
        Format::Isam => Err(unwritable(
            name,
            "iSAM text is read, not written; write the graph as g2o or TORO".into(),
        )),
    }
}

fn unwritable(name: &str, message: String) -> FileError {
    FileError::new(name, 0, None, FileErrorKind::Unwritable(message))
}

fn write_error(name: &str) -> impl Fn(std::io::Error) -> FileError + '_ {
    move |source| {
        FileError::new(
            name,
            0,
            None,
            FileErrorKind::Io {
                op: "cannot write",
                source,
            },
        )
    }
}

/// Why no g2o record holds a robust edge.
fn no_g2o_record(e: &Edge) -> String {
    let kind = match e.robust {
        Some(RobustTag::Switchable { .. }) => "switchable",
        Some(RobustTag::MaxMixture { .. }) => "max-mixture",
        None => "plain",
    };
    format!(
        "edge {} → {} is a {kind} {}, which no g2o record holds (Vertigo's records are for \
         switchable SE(2) and SE(3) edges and max-mixture SE(2) edges)",
        e.from,
        e.to,
        e.measurement.g2o_tag()
    )
}

/// Writes the graph in g2o's format, robust records in Vertigo's layout: the vertices, then the
/// switches (`VERTEX_SWITCH id value`) and their priors (`EDGE_SWITCH_PRIOR id mean
/// information`), `FIX`, and the edges in order, a switchable edge's switch id after its `to`
/// and a max-mixture edge's weight in the same place.
fn write_g2o(graph: &PoseGraph, w: &mut dyn Write, name: &str) -> Result<(), FileError> {
    // Every edge's record is found before anything is written, so that no writer is left
    // with half a file.
    let edges = graph
        .edges
        .iter()
        .map(|e| {
            records::holder(Format::G2o, &Item::Edge(e))
                .ok_or_else(|| unwritable(name, no_g2o_record(e)))
        })
        .collect::<Result<Vec<_>, _>>()?;
    let mut out = Lines::new(Format::G2o, w, name);
    if graph
        .edges
        .iter()
        .any(|e| matches!(e.measurement, Measurement::Point3(_)))
    {
        // EDGE_SE3_TRACKXYZ refers to a sensor offset; measurements are kept in the pose
        // frame, so they all use the identity.
        out.item(&Item::IdentityOffset, || "the sensor offset".into())?;
    }
    out.vertices(graph)?;
    for (&id, s) in &graph.switches {
        out.item(&Item::Switch(id, s), || format!("switch {id}"))?;
    }
    for (&id, s) in &graph.switches {
        if let Some((mean, information)) = s.prior {
            let prior = Item::SwitchPrior(id, mean, information);
            out.item(&prior, || format!("the prior of switch {id}"))?;
        }
    }
    out.fixed(graph)?;
    for (e, spec) in graph.edges.iter().zip(edges) {
        spec.write_line(&Item::Edge(e), out.w)
            .map_err(write_error(name))?;
    }
    Ok(())
}

/// A writer of records of one format.
struct Lines<'w, 'n> {
    format: Format,
    w: &'w mut dyn Write,
    name: &'n str,
}

impl<'w, 'n> Lines<'w, 'n> {
    fn new(format: Format, w: &'w mut dyn Write, name: &'n str) -> Self {
        Self { format, w, name }
    }

    /// Writes `item` with the record that holds it; `what` says what it is when the format
    /// has no such record.
    fn item(&mut self, item: &Item<'_>, what: impl FnOnce() -> String) -> Result<(), FileError> {
        let Some(spec) = records::holder(self.format, item) else {
            let message = match self.format {
                Format::G2o => format!("g2o has no record for {}", what()),
                Format::Toro => format!("TORO has no landmarks, and {}; write it as g2o", what()),
                Format::Isam => format!("iSAM text is not written, and {} needs it", what()),
            };
            return Err(unwritable(self.name, message));
        };
        spec.write_line(item, self.w)
            .map_err(write_error(self.name))
    }

    fn vertices(&mut self, graph: &PoseGraph) -> Result<(), FileError> {
        for (&id, v) in &graph.vertices {
            self.item(&Item::Vertex(id, v), || {
                format!("vertex {id} is a {}", v.g2o_tag())
            })?;
        }
        Ok(())
    }

    fn fixed(&mut self, graph: &PoseGraph) -> Result<(), FileError> {
        for &id in &graph.fixed {
            self.item(&Item::Fix(id), || format!("FIX {id}"))?;
        }
        Ok(())
    }
}

/// Writes the graph in TORO's format: vertices, `FIX`, edges. TORO has no landmarks, switches
/// or robust edges.
fn write_toro(graph: &PoseGraph, w: &mut dyn Write, name: &str) -> Result<(), FileError> {
    if let Some(&id) = graph.switches.keys().next() {
        return Err(unwritable(
            name,
            format!("TORO has no switch variables, and {id} is one; write it as g2o"),
        ));
    }
    if let Some(e) = graph.edges.iter().find(|e| e.robust.is_some()) {
        return Err(unwritable(
            name,
            format!(
                "TORO has no switchable or max-mixture edges, and edge {} → {} is one; write it \
                 as g2o",
                e.from, e.to
            ),
        ));
    }
    let mut out = Lines::new(Format::Toro, w, name);
    out.vertices(graph)?;
    // TORO itself ignores lines it does not know, so FIX costs it nothing and keeps the gauge.
    out.fixed(graph)?;
    for e in &graph.edges {
        out.item(&Item::Edge(e), || {
            format!(
                "edge {} → {} is a {}",
                e.from,
                e.to,
                e.measurement.g2o_tag()
            )
        })?;
    }
    Ok(())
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
