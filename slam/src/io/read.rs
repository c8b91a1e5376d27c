//! The g2o and TORO readers: one tokenizer, one record table per format, and the checks that
//! need the whole file (edge ends, FIX ids) at the end.

use std::collections::{BTreeMap, HashMap};

use nalgebra::{DMatrix, Quaternion, UnitQuaternion, Vector2, Vector3};
use sextant_manifolds::{LieGroup, Se2, Se3, So3};

use super::error::{FileError, FileErrorKind, Warning};
use super::{Format, Loaded, ReadOptions};
use crate::graph::{
    Edge, Measurement, PoseGraph, RobustTag, Switch, Vertex, describe_spectrum,
    is_positive_definite, repair_information,
};

/// Quaternions whose squared norm is within this of 1 are taken exactly as written. A
/// quaternion normalised in f64 and printed with full precision has |‖q‖² − 1| of a few 1e-16,
/// so this keeps written-then-read quaternions bit for bit (normalising again could move the
/// last bit), while anything further from unit length is normalised.
const UNIT_NORM2_TOLERANCE: f64 = 1e-14;

/// Quaternions whose norm differs from 1 by more than this are normalised with a warning.
/// Files printed with 6 significant digits (iostream's default, used by most tools that write
/// g2o) are off by up to about 1e-6 (sphere2500.g2o: 7.8e-7), which is rounding, not a problem
/// worth a warning; 1e-5 is ten times that.
pub const QUATERNION_WARN_TOLERANCE: f64 = 1e-5;

/// How many warnings of one kind are listed before the rest are summarised in one line.
const WARNINGS_PER_KIND: usize = 20;

/// How often, in bytes, the progress callback is called.
const PROGRESS_STEP: usize = 1 << 16;

/// Checks that the bytes are text and returns them as such (without a UTF-8 byte-order mark).
pub(crate) fn as_text<'a>(bytes: &'a [u8], name: &str) -> Result<&'a str, FileError> {
    let binary = |what, offset: usize| {
        let line = 1 + bytes[..offset].iter().filter(|&&b| b == b'\n').count();
        FileError::new(name, line, None, FileErrorKind::Binary { what, offset })
    };
    if let Some(offset) = bytes.iter().position(|&b| b == 0) {
        return Err(binary("a NUL byte", offset));
    }
    let text = std::str::from_utf8(bytes).map_err(|e| binary("invalid UTF-8", e.valid_up_to()))?;
    Ok(text.strip_prefix('\u{feff}').unwrap_or(text))
}

/// The lines of `text` with their 1-based numbers and end offsets, comments removed. Lines end
/// at `\n` (a `\r` before it is whitespace like any other); a file with `\r` but no `\n` is
/// taken to use old Mac line ends.
pub(crate) fn lines(text: &str) -> impl Iterator<Item = (usize, usize, &str)> {
    let sep = if !text.contains('\n') && text.contains('\r') {
        '\r'
    } else {
        '\n'
    };
    let mut offset = 0;
    text.split(sep).enumerate().map(move |(i, line)| {
        offset += line.len() + 1;
        let content = match line.find('#') {
            Some(k) => &line[..k],
            None => line,
        };
        (i + 1, offset, content)
    })
}

/// Where a record's fields are, by name, for the messages.
struct Layout {
    tag: &'static str,
    /// The fields before the information matrix.
    head: &'static [&'static str],
    /// How many numbers of information follow.
    info: usize,
}

impl Layout {
    fn len(&self) -> usize {
        self.head.len() + self.info
    }
}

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

/// One line's fields, with the messages' vocabulary.
struct Record<'a> {
    name: &'a str,
    line: usize,
    tag: &'a str,
    fields: Vec<&'a str>,
    layout: &'static Layout,
}

impl Record<'_> {
    fn field_name(&self, k: usize) -> String {
        match self.layout.head.get(k) {
            Some(name) => (*name).to_owned(),
            None => format!("information[{}]", k - self.layout.head.len()),
        }
    }

    fn error(&self, field: Option<String>, kind: FileErrorKind) -> FileError {
        FileError::new(self.name, self.line, field, kind)
    }

    fn field_error(&self, k: usize, kind: FileErrorKind) -> FileError {
        self.error(Some(self.field_name(k)), kind)
    }

    fn text(&self, k: usize, name: String, expected: usize) -> Result<&str, FileError> {
        self.fields.get(k).copied().ok_or_else(|| {
            self.error(
                Some(name),
                FileErrorKind::MissingField {
                    tag: self.tag.to_owned(),
                    found: self.fields.len(),
                    expected,
                },
            )
        })
    }

    fn id(&self, k: usize) -> Result<u64, FileError> {
        let text = self.text(k, self.field_name(k), self.layout.len())?;
        text.parse().map_err(|_| {
            self.field_error(
                k,
                FileErrorKind::BadId {
                    text: text.to_owned(),
                },
            )
        })
    }

    fn num(&self, k: usize) -> Result<f64, FileError> {
        let text = self.text(k, self.field_name(k), self.layout.len())?;
        let kind = match text.parse::<f64>() {
            Ok(v) if v.is_finite() => return Ok(v),
            Ok(_) => FileErrorKind::NotFinite {
                text: text.to_owned(),
            },
            Err(_) => FileErrorKind::NotANumber {
                text: text.to_owned(),
            },
        };
        Err(self.field_error(k, kind))
    }

    fn out_of_range(&self, k: usize, range: &'static str) -> FileError {
        let text = self.fields.get(k).copied().unwrap_or_default().to_owned();
        self.field_error(k, FileErrorKind::OutOfRange { text, range })
    }

    fn nums<const N: usize>(&self, start: usize) -> Result<[f64; N], FileError> {
        let mut out = [0.0; N];
        for (i, v) in out.iter_mut().enumerate() {
            *v = self.num(start + i)?;
        }
        Ok(out)
    }

    /// The information numbers, in file order.
    fn info_numbers(&self) -> Result<Vec<f64>, FileError> {
        let start = self.layout.head.len();
        (start..start + self.layout.info)
            .map(|k| self.num(k))
            .collect()
    }
}

/// Fills a symmetric n×n matrix from the upper triangle listed row by row (g2o's order).
fn upper_triangle(n: usize, values: &[f64]) -> DMatrix<f64> {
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

/// Warnings, at most [`WARNINGS_PER_KIND`] of each kind listed, the rest counted.
#[derive(Default)]
struct Warnings {
    list: Vec<Warning>,
    counts: BTreeMap<&'static str, usize>,
}

impl Warnings {
    fn push(&mut self, kind: &'static str, file: &str, line: usize, message: String) {
        let count = self.counts.entry(kind).or_insert(0);
        *count += 1;
        if *count <= WARNINGS_PER_KIND {
            self.list.push(Warning {
                file: file.to_owned(),
                line,
                message,
            });
        }
    }

    fn finish(mut self, file: &str) -> Vec<Warning> {
        self.list.sort_by_key(|w| w.line);
        for (kind, count) in self.counts {
            if count > WARNINGS_PER_KIND {
                self.list.push(Warning {
                    file: file.to_owned(),
                    line: 0,
                    message: format!(
                        "{} more warnings about {kind} not listed ({count} in all)",
                        count - WARNINGS_PER_KIND
                    ),
                });
            }
        }
        self.list
    }
}

/// The reader's state across lines.
struct Reader<'a> {
    name: &'a str,
    format: Format,
    opts: &'a ReadOptions,
    graph: PoseGraph,
    vertex_lines: HashMap<u64, usize>,
    /// FIX ids with their line and position on it.
    fix_lines: Vec<(u64, usize, usize)>,
    /// g2o `PARAMS_SE3OFFSET`: id → (offset, line).
    offsets: HashMap<u64, (Se3, usize)>,
    /// The first vertex or edge record: whether it is 3D, its line and tag.
    dimension: Option<(bool, usize, String)>,
    /// Unknown tags: tag → (first line, count).
    unknown: BTreeMap<String, (usize, usize)>,
    /// `EDGE_SWITCH_PRIOR` records, attached to their switches at the end because g2o allows
    /// records in any order: (switch id, mean, information, line).
    switch_priors: Vec<(u64, f64, f64, usize)>,
    warnings: Warnings,
    repaired: usize,
}

pub(crate) fn parse(
    text: &str,
    name: &str,
    format: Format,
    opts: &ReadOptions,
    progress: &mut dyn FnMut(u64, u64),
) -> Result<Loaded, FileError> {
    if let Some(offset) = text.bytes().position(|b| b == 0) {
        let line = 1 + text.as_bytes()[..offset]
            .iter()
            .filter(|&&b| b == b'\n')
            .count();
        return Err(FileError::new(
            name,
            line,
            None,
            FileErrorKind::Binary {
                what: "a NUL byte",
                offset,
            },
        ));
    }
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let mut reader = Reader {
        name,
        format,
        opts,
        graph: PoseGraph::new(),
        vertex_lines: HashMap::new(),
        fix_lines: Vec::new(),
        offsets: HashMap::new(),
        dimension: None,
        unknown: BTreeMap::new(),
        switch_priors: Vec::new(),
        warnings: Warnings::default(),
        repaired: 0,
    };
    let total = text.len() as u64;
    let mut next_report = PROGRESS_STEP;
    for (line, end, content) in lines(text) {
        if end >= next_report {
            progress((end as u64).min(total), total);
            next_report = end + PROGRESS_STEP;
        }
        let mut tokens = content.split_whitespace();
        let Some(tag) = tokens.next() else { continue };
        reader.record(line, tag, tokens.collect())?;
    }
    let loaded = reader.finish()?;
    progress(total, total);
    Ok(loaded)
}

impl<'a> Reader<'a> {
    fn record(&mut self, line: usize, tag: &'a str, fields: Vec<&'a str>) -> Result<(), FileError> {
        let layout = match (self.format, tag) {
            (Format::G2o, "VERTEX_SE2") => &Layout {
                tag: "VERTEX_SE2",
                head: POSE2,
                info: 0,
            },
            (Format::G2o, "EDGE_SE2") => &Layout {
                tag: "EDGE_SE2",
                head: EDGE2,
                info: 6,
            },
            (Format::G2o, "VERTEX_SE3:QUAT") => &Layout {
                tag: "VERTEX_SE3:QUAT",
                head: POSE3Q,
                info: 0,
            },
            (Format::G2o, "EDGE_SE3:QUAT") => &Layout {
                tag: "EDGE_SE3:QUAT",
                head: EDGE3Q,
                info: 21,
            },
            (Format::G2o, "VERTEX_XY") => &Layout {
                tag: "VERTEX_XY",
                head: POINT2,
                info: 0,
            },
            (Format::G2o, "EDGE_SE2_XY") => &Layout {
                tag: "EDGE_SE2_XY",
                head: EDGE_XY,
                info: 3,
            },
            (Format::G2o, "VERTEX_TRACKXYZ") => &Layout {
                tag: "VERTEX_TRACKXYZ",
                head: POINT3,
                info: 0,
            },
            (Format::G2o, "EDGE_SE3_TRACKXYZ") => &Layout {
                tag: "EDGE_SE3_TRACKXYZ",
                head: EDGE_XYZ,
                info: 6,
            },
            (Format::G2o, "VERTEX_SWITCH") => &Layout {
                tag: "VERTEX_SWITCH",
                head: SWITCH,
                info: 0,
            },
            (Format::G2o, "EDGE_SWITCH_PRIOR") => &Layout {
                tag: "EDGE_SWITCH_PRIOR",
                head: SWITCH_PRIOR,
                info: 0,
            },
            (Format::G2o, "EDGE_SE2_SWITCHABLE") => &Layout {
                tag: "EDGE_SE2_SWITCHABLE",
                head: EDGE2_SWITCHABLE,
                info: 6,
            },
            // Vertigo's name and g2o's for the same record.
            (Format::G2o, "EDGE_SE3_SWITCHABLE" | "EDGE_SE3:QUAT_SWITCHABLE") => &Layout {
                tag: "EDGE_SE3_SWITCHABLE",
                head: EDGE3Q_SWITCHABLE,
                info: 21,
            },
            (Format::G2o, "EDGE_SE2_MAXMIX") => &Layout {
                tag: "EDGE_SE2_MAXMIX",
                head: EDGE2_MAXMIX,
                info: 6,
            },
            (Format::G2o, "PARAMS_SE3OFFSET") => &Layout {
                tag: "PARAMS_SE3OFFSET",
                head: POSE3Q,
                info: 0,
            },
            (Format::Toro, "VERTEX2" | "VERTEX") => &Layout {
                tag: "VERTEX2",
                head: POSE2,
                info: 0,
            },
            (Format::Toro, "EDGE2" | "EDGE") => &Layout {
                tag: "EDGE2",
                head: EDGE2,
                info: 6,
            },
            (Format::Toro, "VERTEX3") => &Layout {
                tag: "VERTEX3",
                head: POSE3E,
                info: 0,
            },
            (Format::Toro, "EDGE3") => &Layout {
                tag: "EDGE3",
                head: EDGE3E,
                info: 21,
            },
            (_, "FIX") => &Layout {
                tag: "FIX",
                head: &[],
                info: 0,
            },
            _ => {
                let entry = self.unknown.entry(tag.to_owned()).or_insert((line, 0));
                entry.1 += 1;
                return Ok(());
            }
        };
        let rec = Record {
            name: self.name,
            line,
            tag,
            fields,
            layout,
        };
        match layout.tag {
            "FIX" => return self.fix(&rec),
            "PARAMS_SE3OFFSET" => return self.params_offset(&rec),
            _ => {}
        }
        match layout.tag {
            "VERTEX_SE2" | "VERTEX2" => {
                let id = rec.id(0)?;
                let [x, y, theta] = rec.nums(1)?;
                self.vertex(&rec, id, Vertex::Se2(Se2::new(x, y, theta)))?;
            }
            "VERTEX_SE3:QUAT" => {
                let id = rec.id(0)?;
                let pose = self.pose_quaternion(&rec, 1)?;
                self.vertex(&rec, id, Vertex::Se3(pose))?;
            }
            "VERTEX3" => {
                let id = rec.id(0)?;
                let pose = pose_euler(&rec, 1)?;
                self.vertex(&rec, id, Vertex::Se3(pose))?;
            }
            "VERTEX_XY" => {
                let id = rec.id(0)?;
                let [x, y] = rec.nums(1)?;
                self.vertex(&rec, id, Vertex::Point2(Vector2::new(x, y)))?;
            }
            "VERTEX_TRACKXYZ" => {
                let id = rec.id(0)?;
                let [x, y, z] = rec.nums(1)?;
                self.vertex(&rec, id, Vertex::Point3(Vector3::new(x, y, z)))?;
            }
            "EDGE_SE2" => {
                let (from, to) = (rec.id(0)?, rec.id(1)?);
                let [x, y, theta] = rec.nums(2)?;
                let info = upper_triangle(3, &rec.info_numbers()?);
                self.edge(
                    &rec,
                    from,
                    to,
                    Measurement::Se2(Se2::new(x, y, theta)),
                    info,
                    None,
                )?;
            }
            "EDGE2" => {
                let (from, to) = (rec.id(0)?, rec.id(1)?);
                let [x, y, theta] = rec.nums(2)?;
                // TORO lists xx, xy, yy, θθ, xθ, yθ.
                let v = rec.info_numbers()?;
                let info = upper_triangle(3, &[v[0], v[1], v[4], v[2], v[5], v[3]]);
                self.edge(
                    &rec,
                    from,
                    to,
                    Measurement::Se2(Se2::new(x, y, theta)),
                    info,
                    None,
                )?;
            }
            "EDGE_SE3:QUAT" => {
                let (from, to) = (rec.id(0)?, rec.id(1)?);
                let pose = self.pose_quaternion(&rec, 2)?;
                let info = upper_triangle(6, &rec.info_numbers()?);
                self.edge(&rec, from, to, Measurement::Se3(pose), info, None)?;
            }
            "EDGE3" => {
                let (from, to) = (rec.id(0)?, rec.id(1)?);
                let pose = pose_euler(&rec, 2)?;
                let mut info = upper_triangle(6, &rec.info_numbers()?);
                toro3_to_g2o_information(&mut info);
                if !info.iter().all(|v| v.is_finite()) {
                    return Err(rec.error(
                        Some("information".into()),
                        FileErrorKind::Inconsistent(
                            "the information overflows when converted from roll-pitch-yaw to \
                             g2o's quaternion coordinates (×4)"
                                .into(),
                        ),
                    ));
                }
                self.edge(&rec, from, to, Measurement::Se3(pose), info, None)?;
            }
            "EDGE_SE2_XY" => {
                let (from, to) = (rec.id(0)?, rec.id(1)?);
                let [x, y] = rec.nums(2)?;
                let info = upper_triangle(2, &rec.info_numbers()?);
                self.edge(
                    &rec,
                    from,
                    to,
                    Measurement::Point2(Vector2::new(x, y)),
                    info,
                    None,
                )?;
            }
            "EDGE_SE3_TRACKXYZ" => {
                let (from, to) = (rec.id(0)?, rec.id(1)?);
                let offset = rec.id(2)?;
                let [x, y, z] = rec.nums(3)?;
                let mut point = Vector3::new(x, y, z);
                let mut info = upper_triangle(3, &rec.info_numbers()?);
                self.apply_offset(&rec, offset, &mut point, &mut info)?;
                self.edge(&rec, from, to, Measurement::Point3(point), info, None)?;
            }
            "VERTEX_SWITCH" => {
                let id = rec.id(0)?;
                let [value] = rec.nums(1)?;
                self.switch(&rec, id, value)?;
            }
            "EDGE_SWITCH_PRIOR" => {
                let id = rec.id(0)?;
                let [mean, information] = rec.nums(1)?;
                if information <= 0.0 {
                    return Err(
                        rec.out_of_range(2, "the information of a switch prior must be positive")
                    );
                }
                self.switch_priors.push((id, mean, information, rec.line));
            }
            "EDGE_SE2_SWITCHABLE" => {
                let (from, to) = (rec.id(0)?, rec.id(1)?);
                let switch = rec.id(2)?;
                let [x, y, theta] = rec.nums(3)?;
                let info = upper_triangle(3, &rec.info_numbers()?);
                self.edge(
                    &rec,
                    from,
                    to,
                    Measurement::Se2(Se2::new(x, y, theta)),
                    info,
                    Some(RobustTag::Switchable { switch }),
                )?;
            }
            "EDGE_SE3_SWITCHABLE" => {
                let (from, to) = (rec.id(0)?, rec.id(1)?);
                let switch = rec.id(2)?;
                let pose = self.pose_quaternion(&rec, 3)?;
                let info = upper_triangle(6, &rec.info_numbers()?);
                self.edge(
                    &rec,
                    from,
                    to,
                    Measurement::Se3(pose),
                    info,
                    Some(RobustTag::Switchable { switch }),
                )?;
            }
            "EDGE_SE2_MAXMIX" => {
                let (from, to) = (rec.id(0)?, rec.id(1)?);
                let weight = rec.num(2)?;
                if !(weight > 0.0 && weight <= 1.0) {
                    return Err(rec.out_of_range(2, "the null-hypothesis weight must be in (0, 1]"));
                }
                let [x, y, theta] = rec.nums(3)?;
                let info = upper_triangle(3, &rec.info_numbers()?);
                self.edge(
                    &rec,
                    from,
                    to,
                    Measurement::Se2(Se2::new(x, y, theta)),
                    info,
                    Some(RobustTag::MaxMixture { weight }),
                )?;
            }
            _ => {}
        }
        self.extra_fields(&rec);
        Ok(())
    }

    fn extra_fields(&mut self, rec: &Record<'_>) {
        let n = rec.layout.len();
        if rec.fields.len() > n {
            self.warnings.push("extra fields", self.name, rec.line, {
                let extra = rec.fields.len() - n;
                format!(
                    "{} has {n} fields; {extra} more after `{}` ignored",
                    rec.tag,
                    rec.field_name(n.saturating_sub(1))
                )
            });
        }
    }

    fn check_dimension(&mut self, rec: &Record<'_>, is_3d: bool) -> Result<(), FileError> {
        match &self.dimension {
            None => {
                self.dimension = Some((is_3d, rec.line, rec.tag.to_owned()));
                Ok(())
            }
            Some((d, line, tag)) if *d != is_3d => Err(rec.error(
                None,
                FileErrorKind::Inconsistent(format!(
                    "{} is a {} record, but the graph is {} (`{tag}` on line {line}); mixed 2D and \
                     3D graphs are not supported",
                    rec.tag,
                    if is_3d { "3D" } else { "2D" },
                    if *d { "3D" } else { "2D" },
                )),
            )),
            Some(_) => Ok(()),
        }
    }

    fn vertex(&mut self, rec: &Record<'_>, id: u64, vertex: Vertex) -> Result<(), FileError> {
        self.check_dimension(rec, vertex.is_3d())?;
        if let Some(&first_line) = self.vertex_lines.get(&id) {
            return Err(rec.field_error(0, FileErrorKind::DuplicateVertex { id, first_line }));
        }
        self.vertex_lines.insert(id, rec.line);
        self.graph.vertices.insert(id, vertex);
        Ok(())
    }

    /// A switch variable; its id shares the vertices' id space, so it must not repeat one.
    fn switch(&mut self, rec: &Record<'_>, id: u64, value: f64) -> Result<(), FileError> {
        if let Some(&first_line) = self.vertex_lines.get(&id) {
            return Err(rec.field_error(0, FileErrorKind::DuplicateVertex { id, first_line }));
        }
        self.vertex_lines.insert(id, rec.line);
        self.graph.switches.insert(
            id,
            Switch {
                value,
                prior: None,
                line: rec.line,
            },
        );
        Ok(())
    }

    fn edge(
        &mut self,
        rec: &Record<'_>,
        from: u64,
        to: u64,
        measurement: Measurement,
        mut information: DMatrix<f64>,
        robust: Option<RobustTag>,
    ) -> Result<(), FileError> {
        self.check_dimension(rec, measurement.is_3d())?;
        if !is_positive_definite(&information) {
            let detail = describe_spectrum(&information);
            if !self.opts.fix_information {
                return Err(rec.error(
                    Some("information".into()),
                    FileErrorKind::NotPositiveDefinite { detail },
                ));
            }
            repair_information(&mut information);
            if !is_positive_definite(&information) {
                return Err(rec.error(
                    Some("information".into()),
                    FileErrorKind::NotPositiveDefinite {
                        detail: format!("{detail}; the repair failed"),
                    },
                ));
            }
            self.repaired += 1;
            self.warnings.push(
                "repaired information matrices",
                self.name,
                rec.line,
                format!(
                    "the information matrix was not positive definite ({detail}); repaired by \
                     raising its eigenvalues to at least {:e} × the largest",
                    crate::graph::INFORMATION_FLOOR
                ),
            );
        }
        if from == to {
            self.warnings.push(
                "edges from a vertex to itself",
                self.name,
                rec.line,
                format!("the edge joins vertex {from} to itself"),
            );
        }
        self.graph.edges.push(Edge {
            from,
            to,
            measurement,
            information,
            robust,
            line: rec.line,
        });
        Ok(())
    }

    fn fix(&mut self, rec: &Record<'_>) -> Result<(), FileError> {
        let name = |k: usize| format!("id[{k}]");
        if rec.fields.is_empty() {
            return Err(rec.error(
                Some(name(0)),
                FileErrorKind::MissingField {
                    tag: rec.tag.to_owned(),
                    found: 0,
                    expected: 1,
                },
            ));
        }
        for (k, text) in rec.fields.iter().enumerate() {
            let id = text.parse().map_err(|_| {
                rec.error(
                    Some(name(k)),
                    FileErrorKind::BadId {
                        text: (*text).to_owned(),
                    },
                )
            })?;
            self.fix_lines.push((id, rec.line, k));
            self.graph.fixed.insert(id);
        }
        Ok(())
    }

    fn params_offset(&mut self, rec: &Record<'_>) -> Result<(), FileError> {
        let id = rec.id(0)?;
        let offset = self.pose_quaternion(rec, 1)?;
        if let Some((_, first)) = self.offsets.get(&id) {
            return Err(rec.field_error(
                0,
                FileErrorKind::Inconsistent(format!(
                    "parameter {id} is defined twice (first on line {first})"
                )),
            ));
        }
        self.offsets.insert(id, (offset, rec.line));
        self.extra_fields(rec);
        Ok(())
    }

    /// Folds a g2o sensor offset into an `EDGE_SE3_TRACKXYZ` measurement, which g2o expresses
    /// in the sensor frame (pose ∘ offset): in the pose frame the point is offset · p and the
    /// information R I Rᵀ.
    fn apply_offset(
        &mut self,
        rec: &Record<'_>,
        id: u64,
        point: &mut Vector3<f64>,
        info: &mut DMatrix<f64>,
    ) -> Result<(), FileError> {
        let Some(&(offset, _)) = self.offsets.get(&id) else {
            self.warnings.push(
                "undefined sensor offsets",
                self.name,
                rec.line,
                format!(
                    "no PARAMS_SE3OFFSET {id} precedes this edge; the identity offset is assumed"
                ),
            );
            return Ok(());
        };
        let [tx, ty, tz, qx, qy, qz, _] = offset.to_translation_quaternion();
        if [tx, ty, tz, qx, qy, qz].iter().all(|&v| v == 0.0) {
            return Ok(());
        }
        *point = offset.act(point);
        let r = DMatrix::from_iterator(3, 3, offset.rotation().matrix().iter().copied());
        let rotated = &r * &*info * r.transpose();
        *info = DMatrix::from_fn(3, 3, |i, j| rotated[(i, j)] * 0.5 + rotated[(j, i)] * 0.5);
        if !point.iter().all(|v| v.is_finite()) {
            return Err(rec.error(
                None,
                FileErrorKind::Inconsistent(format!(
                    "the measurement overflows when moved out of sensor frame {id}"
                )),
            ));
        }
        self.warnings.push(
            "sensor offsets",
            self.name,
            rec.line,
            format!(
                "the sensor offset {id} is folded into the measurement (it is written back with \
                 offset 0)"
            ),
        );
        Ok(())
    }

    /// x y z qx qy qz qw from field `start` on.
    fn pose_quaternion(&mut self, rec: &Record<'_>, start: usize) -> Result<Se3, FileError> {
        let [x, y, z] = rec.nums(start)?;
        let q = rec.nums::<4>(start + 3)?;
        let rotation = self.quaternion(rec, q)?;
        Ok(Se3::from_parts(rotation, Vector3::new(x, y, z)))
    }

    fn quaternion(&mut self, rec: &Record<'_>, q: [f64; 4]) -> Result<So3, FileError> {
        let [x, y, z, w] = q;
        let norm2 = x * x + y * y + z * z + w * w;
        if (norm2 - 1.0).abs() <= UNIT_NORM2_TOLERANCE {
            return Ok(So3::from_unit_quaternion(UnitQuaternion::new_unchecked(
                Quaternion::new(w, x, y, z),
            )));
        }
        // Scaled by the largest component first, so no square overflows or underflows.
        let scale = q.iter().fold(0.0f64, |a, v| a.max(v.abs()));
        if scale == 0.0 {
            return Err(rec.error(Some("quaternion".into()), FileErrorKind::ZeroQuaternion));
        }
        let s = Quaternion::new(w / scale, x / scale, y / scale, z / scale);
        let unit = s.norm();
        let norm = unit * scale;
        if (norm - 1.0).abs() > QUATERNION_WARN_TOLERANCE {
            self.warnings.push(
                "unnormalised quaternions",
                self.name,
                rec.line,
                format!("the quaternion has norm {norm}; it is normalised"),
            );
        }
        Ok(So3::from_unit_quaternion(UnitQuaternion::new_unchecked(
            s / unit,
        )))
    }

    fn finish(self) -> Result<Loaded, FileError> {
        let Reader {
            name,
            format,
            mut graph,
            fix_lines,
            unknown,
            switch_priors,
            mut warnings,
            repaired,
            ..
        } = self;
        if graph.vertices.is_empty()
            && graph.edges.is_empty()
            && graph.switches.is_empty()
            && switch_priors.is_empty()
        {
            if let Some((tag, &(line, _))) = unknown.iter().min_by_key(|(_, (line, _))| *line) {
                return Err(FileError::new(
                    name,
                    0,
                    None,
                    FileErrorKind::NothingRecognised {
                        format: format.name(),
                        tag: tag.clone(),
                        line,
                        count: unknown.values().map(|&(_, count)| count).sum(),
                    },
                ));
            }
            if fix_lines.is_empty() {
                return Err(FileError::new(name, 0, None, FileErrorKind::Empty));
            }
        }
        attach_switch_priors(&mut graph, &switch_priors, name)?;
        check_switch_references(&graph, name)?;
        if graph.has_vertices() {
            for e in &graph.edges {
                for (end, id) in [("from", e.from), ("to", e.to)] {
                    if !graph.vertices.contains_key(&id) {
                        return Err(FileError::new(
                            name,
                            e.line,
                            Some(end.into()),
                            FileErrorKind::UnknownVertex { id },
                        ));
                    }
                }
                if let Some(message) = graph.endpoint_problem(e) {
                    return Err(FileError::new(
                        name,
                        e.line,
                        None,
                        FileErrorKind::Inconsistent(message),
                    ));
                }
            }
        } else {
            check_edge_roles(&graph, name)?;
        }
        for &(id, line, k) in &fix_lines {
            if graph.switches.contains_key(&id) {
                return Err(FileError::new(
                    name,
                    line,
                    Some(format!("id[{k}]")),
                    FileErrorKind::Inconsistent(format!(
                        "FIX names switch {id}; fixing switch variables is not supported"
                    )),
                ));
            }
            if !graph.names(id) {
                return Err(FileError::new(
                    name,
                    line,
                    Some(format!("id[{k}]")),
                    FileErrorKind::FixUnknown { id },
                ));
            }
        }
        for (tag, (line, count)) in unknown {
            let more = if count > 1 {
                format!(" ({count} lines, the first here)")
            } else {
                String::new()
            };
            let hint = match (format, tag.as_str()) {
                (Format::Toro, "EQUIV") => " (TORO's edge merging is not supported)",
                (Format::G2o, "VERTEX2" | "EDGE2" | "VERTEX3" | "EDGE3") => {
                    " (a TORO record in a g2o file?)"
                }
                (Format::Toro, t) if t.starts_with("VERTEX_") || t.starts_with("EDGE_") => {
                    " (a g2o record in a TORO file?)"
                }
                _ => "",
            };
            warnings.push(
                "unknown records",
                name,
                line,
                format!("unknown record `{tag}` ignored{more}{hint}"),
            );
        }
        Ok(Loaded {
            graph,
            warnings: warnings.finish(name),
            repaired_information: repaired,
        })
    }
}

/// Gives each switch its `EDGE_SWITCH_PRIOR`, in file order: a prior of an undefined switch,
/// of a pose, or a second prior of the same switch is an error at the prior's line.
fn attach_switch_priors(
    graph: &mut PoseGraph,
    priors: &[(u64, f64, f64, usize)],
    name: &str,
) -> Result<(), FileError> {
    let mut first: HashMap<u64, usize> = HashMap::new();
    for &(id, mean, information, line) in priors {
        let error = |kind| FileError::new(name, line, Some("switch".into()), kind);
        if let Some(v) = graph.vertices.get(&id) {
            return Err(error(FileErrorKind::Inconsistent(format!(
                "{id} is a {}, not a switch (VERTEX_SWITCH)",
                v.g2o_tag()
            ))));
        }
        let Some(switch) = graph.switches.get_mut(&id) else {
            return Err(error(FileErrorKind::UnknownSwitch { id }));
        };
        if let Some(&before) = first.get(&id) {
            return Err(error(FileErrorKind::Inconsistent(format!(
                "switch {id} has a second prior (the first is on line {before})"
            ))));
        }
        first.insert(id, line);
        switch.prior = Some((mean, information));
    }
    Ok(())
}

/// Switch ids are not poses and poses are not switches: a switchable edge's switch must be a
/// `VERTEX_SWITCH`, and no edge may end at one.
fn check_switch_references(graph: &PoseGraph, name: &str) -> Result<(), FileError> {
    for e in &graph.edges {
        if !graph.switches.is_empty() {
            for (end, id) in [("from", e.from), ("to", e.to)] {
                if let Some(s) = graph.switches.get(&id) {
                    return Err(FileError::new(
                        name,
                        e.line,
                        Some(end.into()),
                        FileErrorKind::Inconsistent(format!(
                            "vertex {id} is a switch (the VERTEX_SWITCH on line {}), not a {}",
                            s.line,
                            if end == "from" {
                                e.measurement.from_tag()
                            } else {
                                e.measurement.to_tag()
                            }
                        )),
                    ));
                }
            }
        }
        if let Some(RobustTag::Switchable { switch }) = e.robust {
            if graph.switches.contains_key(&switch) {
                continue;
            }
            let kind = match graph.vertices.get(&switch) {
                Some(v) => FileErrorKind::Inconsistent(format!(
                    "{switch} is a {}, not a switch (VERTEX_SWITCH)",
                    v.g2o_tag()
                )),
                None => FileErrorKind::UnknownSwitch { id: switch },
            };
            return Err(FileError::new(name, e.line, Some("switch".into()), kind));
        }
    }
    Ok(())
}

/// In a file without vertices the edges alone say what each id is; they must agree.
fn check_edge_roles(graph: &PoseGraph, name: &str) -> Result<(), FileError> {
    // id → (is a pose, the edge's tag and line that said so)
    let mut roles: HashMap<u64, (bool, &'static str, usize)> = HashMap::new();
    for e in &graph.edges {
        let to_is_pose = e.measurement.is_between_poses();
        for (end, id, is_pose) in [("from", e.from, true), ("to", e.to, to_is_pose)] {
            match roles.get(&id) {
                Some(&(p, tag, line)) if p != is_pose => {
                    return Err(FileError::new(
                        name,
                        e.line,
                        Some(end.into()),
                        FileErrorKind::Inconsistent(format!(
                            "vertex {id} is a {} here but a {} in the {tag} on line {line}",
                            if is_pose { "pose" } else { "landmark" },
                            if p { "pose" } else { "landmark" },
                        )),
                    ));
                }
                Some(_) => {}
                None => {
                    roles.insert(id, (is_pose, e.measurement.g2o_tag(), e.line));
                }
            }
        }
    }
    Ok(())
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

/// TORO's 3D information is per (x, y, z, roll, pitch, yaw); g2o's rotation coordinates are
/// the quaternion's vector part, about half the small-angle (roll, pitch, yaw). With
/// e_toro = D e_g2o, D = diag(1, 1, 1, 2, 2, 2), the g2o information is D I D: rotation block
/// ×4, mixed blocks ×2. Scaling by powers of two is exact, so the conversion round-trips.
pub(crate) fn toro3_to_g2o_information(m: &mut DMatrix<f64>) {
    for i in 0..6 {
        for j in 0..6 {
            let f = if i >= 3 { 2.0 } else { 1.0 } * if j >= 3 { 2.0 } else { 1.0 };
            m[(i, j)] *= f;
        }
    }
}

/// The inverse of [`toro3_to_g2o_information`].
pub(crate) fn g2o_to_toro3_information(m: &DMatrix<f64>) -> DMatrix<f64> {
    DMatrix::from_fn(6, 6, |i, j| {
        let f = if i >= 3 { 0.5 } else { 1.0 } * if j >= 3 { 0.5 } else { 1.0 };
        m[(i, j)] * f
    })
}
