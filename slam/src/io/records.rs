//! The g2o, TORO and iSAM record table: one [`TagSpec`] per tag, holding its field layout (the
//! names the messages use), how a line of it is read into the graph, and how the graph element
//! it stores is written back. Adding a tag means adding one entry to [`TAGS`].
//!
//! The layouts are those of the [module docs](super); the g2o landmark layouts follow g2o's
//! `EdgeSE2PointXY::read` and `EdgeSE3PointXYZ::read`, the robust ones Vertigo's, TORO's
//! Euler and information conventions its `transformation3.hxx`, and iSAM's its
//! `Loader::parse_line` (iSAM 1.x).

use std::io::{self, Write};

use nalgebra::{DMatrix, UnitQuaternion, Vector2, Vector3};
use sextant_manifolds::{Se2, Se3, So3};

use super::Format;
use super::error::{FileError, FileErrorKind};
use super::read::{Reader, Record};
use super::write::{Num, nums, xyt};
use crate::graph::{Edge, Measurement, RobustTag, Switch, Vertex};

/// One element of a graph as a writer sees it; each is written as one record.
pub(super) enum Item<'g> {
    /// A vertex with its id.
    Vertex(u64, &'g Vertex),
    /// An edge.
    Edge(&'g Edge),
    /// A switch variable with its id.
    Switch(u64, &'g Switch),
    /// A switch's prior: id, mean, information.
    SwitchPrior(u64, f64, f64),
    /// A fixed id.
    Fix(u64),
    /// The identity sensor offset that every written `EDGE_SE3_TRACKXYZ` refers to.
    IdentityOffset,
}

/// Reads one record of a tag into the reader's graph (its fields already split).
type ReadFn = for<'a, 'r> fn(&mut Reader<'a>, &Record<'r>) -> Result<(), FileError>;

/// Writes the fields of a record after its tag (each preceded by a space, no line end).
type WriteFn = fn(&Item<'_>, &mut dyn Write) -> io::Result<()>;

/// Where a record is and what its fields are called.
pub(super) struct Layout {
    /// The formats in which the tag is a record.
    pub(super) formats: &'static [Format],
    /// The tag the writer writes and the messages name.
    pub(super) tag: &'static str,
    /// Other spellings the reader accepts for the same record.
    pub(super) aliases: &'static [&'static str],
    /// The names of the fields before the information matrix.
    pub(super) head: &'static [&'static str],
    /// How many numbers of information follow them (the upper triangle, row by row).
    pub(super) info: usize,
    /// Whether the record takes any number of fields (`FIX`): no "extra fields" warning then.
    pub(super) variadic: bool,
}

impl Layout {
    /// `tag` in `formats` with the fields `head` and `info` numbers of information.
    const fn new(
        formats: &'static [Format],
        tag: &'static str,
        head: &'static [&'static str],
        info: usize,
    ) -> Self {
        Self {
            formats,
            tag,
            aliases: &[],
            head,
            info,
            variadic: false,
        }
    }

    /// A record of any number of ids.
    const fn variadic(formats: &'static [Format], tag: &'static str) -> Self {
        Self {
            variadic: true,
            ..Self::new(formats, tag, &[], 0)
        }
    }

    /// The same, also spelt `aliases`.
    const fn also(self, aliases: &'static [&'static str]) -> Self {
        Self { aliases, ..self }
    }

    /// How many fields the record has (FIX: none counted).
    pub(super) fn len(&self) -> usize {
        self.head.len() + self.info
    }
}

/// Everything about one record tag.
pub(super) struct TagSpec {
    /// Its tag and fields.
    pub(super) layout: Layout,
    /// How a line is read.
    pub(super) read: ReadFn,
    /// Whether the writer stores this item with this tag (the first entry that holds an item
    /// in the target format writes it).
    pub(super) holds: fn(&Item<'_>) -> bool,
    /// How the item is written.
    pub(super) write: WriteFn,
}

impl TagSpec {
    /// Writes `item` as one line: the tag, its fields, a line end.
    pub(super) fn write_line(&self, item: &Item<'_>, w: &mut dyn Write) -> io::Result<()> {
        write!(w, "{}", self.layout.tag)?;
        (self.write)(item, w)?;
        writeln!(w)
    }
}

/// The record of `format` spelt `tag` in a file, if the format has one.
pub(super) fn spec_of(format: Format, tag: &str) -> Option<&'static TagSpec> {
    TAGS.iter().find(|s| {
        let l = &s.layout;
        l.formats.contains(&format) && (l.tag == tag || l.aliases.contains(&tag))
    })
}

/// The record of `format` that stores `item`, if any.
pub(super) fn holder(format: Format, item: &Item<'_>) -> Option<&'static TagSpec> {
    TAGS.iter()
        .find(|s| s.layout.formats.contains(&format) && (s.holds)(item))
}

const G2O: &[Format] = &[Format::G2o];
const TORO: &[Format] = &[Format::Toro];
const BOTH: &[Format] = &[Format::G2o, Format::Toro];
const ISAM: &[Format] = &[Format::Isam];
/// TORO's vertices, which GTSAM's files also put beside iSAM-layout edges.
const TORO_ISAM: &[Format] = &[Format::Toro, Format::Isam];

const POSE2: &[&str] = &["id", "x", "y", "theta"];
const EDGE2: &[&str] = &["from", "to", "x", "y", "theta"];
const POSE3Q: &[&str] = &["id", "x", "y", "z", "qx", "qy", "qz", "qw"];
const EDGE3Q: &[&str] = &["from", "to", "x", "y", "z", "qx", "qy", "qz", "qw"];
const POINT2: &[&str] = &["id", "x", "y"];
const POINT3: &[&str] = &["id", "x", "y", "z"];
const EDGE_XY: &[&str] = &["from", "to", "x", "y"];
const EDGE_XYZ: &[&str] = &["from", "to", "offset", "x", "y", "z"];
const POSE3E: &[&str] = &["id", "x", "y", "z", "roll", "pitch", "yaw"];
const EDGE3E: &[&str] = &["from", "to", "x", "y", "z", "roll", "pitch", "yaw"];
const SWITCH: &[&str] = &["id", "value"];
const SWITCH_PRIOR: &[&str] = &["switch", "prior", "information"];
const EDGE2_SWITCHABLE: &[&str] = &["from", "to", "switch", "x", "y", "theta"];
const EDGE3Q_SWITCHABLE: &[&str] = &[
    "from", "to", "switch", "x", "y", "z", "qx", "qy", "qz", "qw",
];
const EDGE2_MAXMIX: &[&str] = &["from", "to", "weight", "x", "y", "theta"];

/// The record table (see the [module docs](self)).
pub(super) static TAGS: &[TagSpec] = &[
    TagSpec {
        layout: Layout::new(G2O, "VERTEX_SE2", POSE2, 0),
        // The same record in both formats: id x y θ.
        read: read_pose2,
        holds: |item| matches!(item, Item::Vertex(_, Vertex::Se2(_))),
        write: write_pose2,
    },
    TagSpec {
        layout: Layout::new(G2O, "EDGE_SE2", EDGE2, 6),
        read: |r, rec| {
            let (from, to) = (rec.id(0)?, rec.id(1)?);
            let [x, y, theta] = rec.nums(2)?;
            let info = upper_triangle(3, &rec.info_numbers()?);
            let z = Measurement::Se2(Se2::new(x, y, theta));
            r.edge(rec, from, to, z, info, None)
        },
        holds: |item| plain_edge(item, |m| matches!(m, Measurement::Se2(_))),
        write: |item, w| g2o_edge(item, w, |e| e.robust.is_none()),
    },
    TagSpec {
        layout: Layout::new(G2O, "VERTEX_SE3:QUAT", POSE3Q, 0),
        read: |r, rec| {
            let id = rec.id(0)?;
            let pose = r.pose_quaternion(rec, 1)?;
            r.vertex(rec, id, Vertex::Se3(pose))
        },
        holds: |item| matches!(item, Item::Vertex(_, Vertex::Se3(_))),
        write: |item, w| match item {
            Item::Vertex(id, Vertex::Se3(p)) => id_then(w, *id, &p.to_translation_quaternion()),
            _ => Ok(()),
        },
    },
    TagSpec {
        layout: Layout::new(G2O, "EDGE_SE3:QUAT", EDGE3Q, 21),
        read: |r, rec| {
            let (from, to) = (rec.id(0)?, rec.id(1)?);
            let pose = r.pose_quaternion(rec, 2)?;
            let info = upper_triangle(6, &rec.info_numbers()?);
            r.edge(rec, from, to, Measurement::Se3(pose), info, None)
        },
        holds: |item| plain_edge(item, |m| matches!(m, Measurement::Se3(_))),
        write: |item, w| g2o_edge(item, w, |e| e.robust.is_none()),
    },
    TagSpec {
        layout: Layout::new(G2O, "VERTEX_XY", POINT2, 0),
        read: |r, rec| {
            let id = rec.id(0)?;
            let [x, y] = rec.nums(1)?;
            r.vertex(rec, id, Vertex::Point2(Vector2::new(x, y)))
        },
        holds: |item| matches!(item, Item::Vertex(_, Vertex::Point2(_))),
        write: |item, w| match item {
            Item::Vertex(id, Vertex::Point2(p)) => id_then(w, *id, p.as_slice()),
            _ => Ok(()),
        },
    },
    TagSpec {
        layout: Layout::new(G2O, "EDGE_SE2_XY", EDGE_XY, 3),
        read: |r, rec| {
            let (from, to) = (rec.id(0)?, rec.id(1)?);
            let [x, y] = rec.nums(2)?;
            let info = upper_triangle(2, &rec.info_numbers()?);
            let z = Measurement::Point2(Vector2::new(x, y));
            r.edge(rec, from, to, z, info, None)
        },
        holds: |item| plain_edge(item, |m| matches!(m, Measurement::Point2(_))),
        write: |item, w| g2o_edge(item, w, |e| e.robust.is_none()),
    },
    TagSpec {
        layout: Layout::new(G2O, "VERTEX_TRACKXYZ", POINT3, 0),
        read: |r, rec| {
            let id = rec.id(0)?;
            let [x, y, z] = rec.nums(1)?;
            r.vertex(rec, id, Vertex::Point3(Vector3::new(x, y, z)))
        },
        holds: |item| matches!(item, Item::Vertex(_, Vertex::Point3(_))),
        write: |item, w| match item {
            Item::Vertex(id, Vertex::Point3(p)) => id_then(w, *id, p.as_slice()),
            _ => Ok(()),
        },
    },
    TagSpec {
        layout: Layout::new(G2O, "EDGE_SE3_TRACKXYZ", EDGE_XYZ, 6),
        // g2o's EdgeSE3PointXYZ reads its parameter (sensor offset) id before the
        // measurement; the reader folds the offset in, and the writer refers every edge to
        // the identity offset 0.
        read: |r, rec| {
            let (from, to) = (rec.id(0)?, rec.id(1)?);
            let offset = rec.id(2)?;
            let [x, y, z] = rec.nums(3)?;
            let mut point = Vector3::new(x, y, z);
            let mut info = upper_triangle(3, &rec.info_numbers()?);
            r.apply_offset(rec, offset, &mut point, &mut info)?;
            let z = Measurement::Point3(point);
            r.edge(rec, from, to, z, info, None)
        },
        holds: |item| plain_edge(item, |m| matches!(m, Measurement::Point3(_))),
        write: |item, w| g2o_edge(item, w, |e| e.robust.is_none()),
    },
    TagSpec {
        layout: Layout::new(G2O, "VERTEX_SWITCH", SWITCH, 0),
        read: |r, rec| {
            let id = rec.id(0)?;
            let [value] = rec.nums(1)?;
            r.switch(rec, id, value)
        },
        holds: |item| matches!(item, Item::Switch(..)),
        write: |item, w| match item {
            Item::Switch(id, s) => write!(w, " {id} {}", Num(s.value)),
            _ => Ok(()),
        },
    },
    TagSpec {
        layout: Layout::new(G2O, "EDGE_SWITCH_PRIOR", SWITCH_PRIOR, 0),
        read: |r, rec| {
            let id = rec.id(0)?;
            let [mean, information] = rec.nums(1)?;
            if information <= 0.0 {
                return Err(
                    rec.out_of_range(2, "the information of a switch prior must be positive")
                );
            }
            r.switch_prior(rec, id, mean, information);
            Ok(())
        },
        holds: |item| matches!(item, Item::SwitchPrior(..)),
        write: |item, w| match item {
            Item::SwitchPrior(id, mean, information) => {
                write!(w, " {id} {} {}", Num(*mean), Num(*information))
            }
            _ => Ok(()),
        },
    },
    TagSpec {
        layout: Layout::new(G2O, "EDGE_SE2_SWITCHABLE", EDGE2_SWITCHABLE, 6),
        read: |r, rec| {
            let (from, to) = (rec.id(0)?, rec.id(1)?);
            let switch = rec.id(2)?;
            let [x, y, theta] = rec.nums(3)?;
            let info = upper_triangle(3, &rec.info_numbers()?);
            let z = Measurement::Se2(Se2::new(x, y, theta));
            let robust = Some(RobustTag::Switchable { switch });
            r.edge(rec, from, to, z, info, robust)
        },
        holds: |item| switchable_edge(item, |m| matches!(m, Measurement::Se2(_))),
        write: |item, w| g2o_edge(item, w, is_switchable),
    },
    TagSpec {
        // Vertigo's name; g2o's is the alias.
        layout: Layout::new(G2O, "EDGE_SE3_SWITCHABLE", EDGE3Q_SWITCHABLE, 21)
            .also(&["EDGE_SE3:QUAT_SWITCHABLE"]),
        read: |r, rec| {
            let (from, to) = (rec.id(0)?, rec.id(1)?);
            let switch = rec.id(2)?;
            let pose = r.pose_quaternion(rec, 3)?;
            let info = upper_triangle(6, &rec.info_numbers()?);
            let robust = Some(RobustTag::Switchable { switch });
            let z = Measurement::Se3(pose);
            r.edge(rec, from, to, z, info, robust)
        },
        holds: |item| switchable_edge(item, |m| matches!(m, Measurement::Se3(_))),
        write: |item, w| g2o_edge(item, w, is_switchable),
    },
    TagSpec {
        layout: Layout::new(G2O, "EDGE_SE2_MAXMIX", EDGE2_MAXMIX, 6),
        read: |r, rec| {
            let (from, to) = (rec.id(0)?, rec.id(1)?);
            let weight = rec.num(2)?;
            if !(weight > 0.0 && weight <= 1.0) {
                return Err(rec.out_of_range(2, "the null-hypothesis weight must be in (0, 1]"));
            }
            let [x, y, theta] = rec.nums(3)?;
            let info = upper_triangle(3, &rec.info_numbers()?);
            let z = Measurement::Se2(Se2::new(x, y, theta));
            let robust = Some(RobustTag::MaxMixture { weight });
            r.edge(rec, from, to, z, info, robust)
        },
        holds: |item| {
            matches!(item, Item::Edge(e) if matches!(
                (e.robust, &e.measurement),
                (Some(RobustTag::MaxMixture { .. }), Measurement::Se2(_))
            ))
        },
        write: |item, w| {
            g2o_edge(item, w, |e| {
                matches!(e.robust, Some(RobustTag::MaxMixture { .. }))
            })
        },
    },
    TagSpec {
        layout: Layout::new(G2O, "PARAMS_SE3OFFSET", POSE3Q, 0),
        read: |r, rec| r.params_offset(rec),
        holds: |item| matches!(item, Item::IdentityOffset),
        write: |_, w| write!(w, " 0 0 0 0 0 0 0 1"),
    },
    TagSpec {
        layout: Layout::variadic(BOTH, "FIX"),
        read: |r, rec| r.fix(rec),
        holds: |item| matches!(item, Item::Fix(_)),
        write: |item, w| match item {
            Item::Fix(id) => write!(w, " {id}"),
            _ => Ok(()),
        },
    },
    TagSpec {
        layout: Layout::new(TORO_ISAM, "VERTEX2", POSE2, 0).also(&["VERTEX"]),
        // The same record in both formats: id x y θ.
        read: read_pose2,
        holds: |item| matches!(item, Item::Vertex(_, Vertex::Se2(_))),
        write: write_pose2,
    },
    TagSpec {
        layout: Layout::new(TORO, "EDGE2", EDGE2, 6).also(&["EDGE"]),
        read: |r, rec| {
            let (from, to) = (rec.id(0)?, rec.id(1)?);
            let [x, y, theta] = rec.nums(2)?;
            let info = toro2_information(&rec.info_numbers()?);
            let z = Measurement::Se2(Se2::new(x, y, theta));
            r.edge(rec, from, to, z, info, None)
        },
        holds: |item| plain_edge(item, |m| matches!(m, Measurement::Se2(_))),
        write: |item, w| match item {
            Item::Edge(
                e @ Edge {
                    measurement: Measurement::Se2(p),
                    ..
                },
            ) => {
                let i = &e.information;
                write!(w, " {} {}", e.from, e.to)?;
                nums(w, &xyt(p))?;
                let toro = [
                    i[(0, 0)],
                    i[(0, 1)],
                    i[(1, 1)],
                    i[(2, 2)],
                    i[(0, 2)],
                    i[(1, 2)],
                ];
                nums(w, &toro)
            }
            _ => Ok(()),
        },
    },
    TagSpec {
        layout: Layout::new(TORO_ISAM, "VERTEX3", POSE3E, 0),
        read: |r, rec| {
            let id = rec.id(0)?;
            r.vertex(rec, id, Vertex::Se3(pose_euler(rec, 1)?))
        },
        holds: |item| matches!(item, Item::Vertex(_, Vertex::Se3(_))),
        write: |item, w| match item {
            Item::Vertex(id, Vertex::Se3(p)) => id_then(w, *id, &euler_pose(p)),
            _ => Ok(()),
        },
    },
    TagSpec {
        layout: Layout::new(TORO, "EDGE3", EDGE3E, 21),
        read: |r, rec| {
            let (from, to) = (rec.id(0)?, rec.id(1)?);
            let pose = pose_euler(rec, 2)?;
            let info = euler_to_g2o_information(rec, upper_triangle(6, &rec.info_numbers()?))?;
            r.edge(rec, from, to, Measurement::Se3(pose), info, None)
        },
        holds: |item| plain_edge(item, |m| matches!(m, Measurement::Se3(_))),
        write: |item, w| match item {
            Item::Edge(
                e @ Edge {
                    measurement: Measurement::Se3(p),
                    ..
                },
            ) => {
                write!(w, " {} {}", e.from, e.to)?;
                nums(w, &euler_pose(p))?;
                nums(
                    w,
                    &upper_triangle_of(&g2o_to_toro3_information(&e.information)),
                )
            }
            _ => Ok(()),
        },
    },
    TagSpec {
        layout: Layout::new(ISAM, "EDGE2", EDGE2, 6).also(&["ODOMETRY"]),
        read: |r, rec| {
            let (from, to) = (rec.id(0)?, rec.id(1)?);
            let [x, y, theta] = rec.nums(2)?;
            let info = square_root_information(3, &rec.info_numbers()?);
            let z = Measurement::Se2(Se2::new(x, y, theta));
            r.edge(rec, from, to, z, info, None)
        },
        holds: read_only,
        write: |_, _| Ok(()),
    },
    TagSpec {
        layout: Layout::new(ISAM, "EDGE3", EDGE3E, 21),
        // The square root is per (x, y, z, roll, pitch, yaw), the order of the record's
        // fields (iSAM's own Pose3d runs yaw, pitch, roll and reverses the block to match).
        read: |r, rec| {
            let (from, to) = (rec.id(0)?, rec.id(1)?);
            let pose = pose_euler(rec, 2)?;
            let info = square_root_information(6, &rec.info_numbers()?);
            let info = euler_to_g2o_information(rec, info)?;
            r.edge(rec, from, to, Measurement::Se3(pose), info, None)
        },
        holds: read_only,
        write: |_, _| Ok(()),
    },
    TagSpec {
        // Landmark `to` seen from pose `from`, in its frame; iSAM numbers landmarks apart from
        // poses, so the reader renumbers them after the poses at the end.
        layout: Layout::new(ISAM, "LANDMARK", EDGE_XY, 3),
        read: |r, rec| {
            let (from, to) = (rec.id(0)?, rec.id(1)?);
            let [x, y] = rec.nums(2)?;
            let info = square_root_information(2, &rec.info_numbers()?);
            let z = Measurement::Point2(Vector2::new(x, y));
            r.edge(rec, from, to, z, info, None)
        },
        holds: read_only,
        write: |_, _| Ok(()),
    },
];

/// `id x y θ`: a planar pose (g2o `VERTEX_SE2`, TORO `VERTEX2`).
fn read_pose2(r: &mut Reader<'_>, rec: &Record<'_>) -> Result<(), FileError> {
    let id = rec.id(0)?;
    let [x, y, theta] = rec.nums(1)?;
    r.vertex(rec, id, Vertex::Se2(Se2::new(x, y, theta)))
}

fn write_pose2(item: &Item<'_>, w: &mut dyn Write) -> io::Result<()> {
    match item {
        Item::Vertex(id, Vertex::Se2(p)) => id_then(w, *id, &xyt(p)),
        _ => Ok(()),
    }
}

/// Writes ` id` and the numbers.
fn id_then(w: &mut dyn Write, id: u64, values: &[f64]) -> io::Result<()> {
    write!(w, " {id}")?;
    nums(w, values)
}

/// iSAM files are read, not written: no item is stored in one.
fn read_only(_: &Item<'_>) -> bool {
    false
}

/// Whether `item` is an edge without a robust tag whose measurement passes `kind`.
fn plain_edge(item: &Item<'_>, kind: fn(&Measurement) -> bool) -> bool {
    matches!(item, Item::Edge(e) if e.robust.is_none() && kind(&e.measurement))
}

/// Whether `item` is a switchable edge whose measurement passes `kind`.
fn switchable_edge(item: &Item<'_>, kind: fn(&Measurement) -> bool) -> bool {
    matches!(item, Item::Edge(e) if is_switchable(e) && kind(&e.measurement))
}

fn is_switchable(e: &Edge) -> bool {
    matches!(e.robust, Some(RobustTag::Switchable { .. }))
}

/// Writes a g2o edge's fields: `from to`, the switch id or null-hypothesis weight of a robust
/// edge, the measurement (a landmark in space after its sensor offset, always 0), and the
/// upper triangle of the information. Nothing for an item that is not an edge passing
/// `accepts`.
fn g2o_edge(item: &Item<'_>, w: &mut dyn Write, accepts: fn(&Edge) -> bool) -> io::Result<()> {
    let Item::Edge(e) = item else { return Ok(()) };
    if !accepts(e) {
        return Ok(());
    }
    write!(w, " {} {}", e.from, e.to)?;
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
    nums(w, &upper_triangle_of(&e.information))
}

/// Fills a symmetric n×n matrix from the upper triangle listed row by row (g2o's order).
pub(super) fn upper_triangle(n: usize, values: &[f64]) -> DMatrix<f64> {
    let mut m = DMatrix::zeros(n, n);
    let mut k = 0;
    for i in 0..n {
        for j in i..n {
            m[(i, j)] = values[k];
            m[(j, i)] = values[k];
            k += 1;
        }
    }
    m
}

/// TORO's `EDGE2` information, listed as xx, xy, yy, θθ, xθ, yθ, as g2o's (x, y, θ) matrix.
pub(super) fn toro2_information(v: &[f64]) -> DMatrix<f64> {
    upper_triangle(3, &[v[0], v[1], v[4], v[2], v[5], v[3]])
}

/// The information RᵀR of iSAM's square-root information R, the n×n upper triangle listed row
/// by row (iSAM's `SqrtInformation` noise: Σ⁻¹ = RᵀR), mirrored from its upper triangle so
/// that it is exactly symmetric.
pub(super) fn square_root_information(n: usize, values: &[f64]) -> DMatrix<f64> {
    let mut r = DMatrix::zeros(n, n);
    let mut k = 0;
    for i in 0..n {
        for j in i..n {
            r[(i, j)] = values[k];
            k += 1;
        }
    }
    let rtr = r.transpose() * &r;
    DMatrix::from_fn(n, n, |i, j| if i <= j { rtr[(i, j)] } else { rtr[(j, i)] })
}

/// The upper triangle of `m`, row by row: the inverse of [`upper_triangle`].
fn upper_triangle_of(m: &DMatrix<f64>) -> Vec<f64> {
    let n = m.nrows();
    let mut out = Vec::with_capacity(n * (n + 1) / 2);
    for i in 0..n {
        for j in i..n {
            out.push(m[(i, j)]);
        }
    }
    out
}

/// x y z roll pitch yaw from field `start` on, with TORO's R = Rz(yaw) · Ry(pitch) · Rx(roll)
/// (the rotation about x is applied first).
fn pose_euler(rec: &Record<'_>, start: usize) -> Result<Se3, FileError> {
    let [x, y, z, roll, pitch, yaw] = rec.nums(start)?;
    let q = UnitQuaternion::from_euler_angles(roll, pitch, yaw);
    Ok(Se3::from_parts(
        So3::from_unit_quaternion(q),
        Vector3::new(x, y, z),
    ))
}

/// x y z roll pitch yaw with TORO's R = Rz(yaw) · Ry(pitch) · Rx(roll).
fn euler_pose(p: &Se3) -> [f64; 6] {
    let t = p.translation();
    let (roll, pitch, yaw) = p.rotation().quaternion().euler_angles();
    [t.x, t.y, t.z, roll, pitch, yaw]
}

/// TORO's 3D information is per (x, y, z, roll, pitch, yaw); g2o's rotation coordinates are
/// the quaternion's vector part, about half the small-angle (roll, pitch, yaw). With
/// e_toro = D e_g2o, D = diag(1, 1, 1, 2, 2, 2), the g2o information is D I D: rotation block
/// ×4, mixed blocks ×2. Scaling by powers of two is exact, so the conversion round-trips.
fn toro3_to_g2o_information(m: &mut DMatrix<f64>) {
    for i in 0..6 {
        for j in 0..6 {
            let f = if i >= 3 { 2.0 } else { 1.0 } * if j >= 3 { 2.0 } else { 1.0 };
            m[(i, j)] *= f;
        }
    }
}

/// A 3D information per (x, y, z, roll, pitch, yaw), as TORO's and iSAM's records give it, in
/// g2o's coordinates ([`toro3_to_g2o_information`]); an error when that overflows.
fn euler_to_g2o_information(
    rec: &Record<'_>,
    mut info: DMatrix<f64>,
) -> Result<DMatrix<f64>, FileError> {
    toro3_to_g2o_information(&mut info);
    if !info.iter().all(|v| v.is_finite()) {
        return Err(rec.error(
            Some("information".into()),
            FileErrorKind::Inconsistent(
                "the information overflows when converted from roll-pitch-yaw to g2o's \
                 quaternion coordinates (×4)"
                    .into(),
            ),
        ));
    }
    Ok(info)
}

/// The inverse of [`toro3_to_g2o_information`].
fn g2o_to_toro3_information(m: &DMatrix<f64>) -> DMatrix<f64> {
    DMatrix::from_fn(6, 6, |i, j| {
        let f = if i >= 3 { 0.5 } else { 1.0 } * if j >= 3 { 0.5 } else { 1.0 };
        m[(i, j)] * f
    })
}
