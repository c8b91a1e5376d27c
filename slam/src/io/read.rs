//! The g2o, TORO and iSAM readers: one tokenizer, the record table of [`super::records`], and the
//! checks that need the whole file (edge ends, FIX ids) at the end.

use std::collections::{BTreeMap, HashMap};

use nalgebra::{DMatrix, Quaternion, UnitQuaternion, Vector3};
use sextant_manifolds::{LieGroup, Se3, So3};

use super::error::{FileError, FileErrorKind, Warning};
use super::records::{self, Layout};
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

/// Checks text that is already decoded (so [`as_text`] was not called on it) for NUL bytes,
/// and returns it without a UTF-8 byte-order mark.
pub(crate) fn decoded_text<'a>(text: &'a str, name: &str) -> Result<&'a str, FileError> {
    as_text(text.as_bytes(), name)
}

/// A field that must be a finite number.
pub(crate) fn finite_number(text: &str) -> Result<f64, FileErrorKind> {
    match text.parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        Ok(_) => Err(FileErrorKind::NotFinite {
            text: text.to_owned(),
        }),
        Err(_) => Err(FileErrorKind::NotANumber {
            text: text.to_owned(),
        }),
    }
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

/// One line's fields, with the messages' vocabulary.
pub(super) struct Record<'a> {
    name: &'a str,
    pub(super) line: usize,
    /// The tag as the file spells it.
    pub(super) tag: &'a str,
    pub(super) fields: Vec<&'a str>,
    layout: &'static Layout,
}

impl Record<'_> {
    fn field_name(&self, k: usize) -> String {
        match self.layout.head.get(k) {
            Some(name) => (*name).to_owned(),
            None => format!("information[{}]", k - self.layout.head.len()),
        }
    }

    pub(super) fn error(&self, field: Option<String>, kind: FileErrorKind) -> FileError {
        FileError::new(self.name, self.line, field, kind)
    }

    pub(super) fn field_error(&self, k: usize, kind: FileErrorKind) -> FileError {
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

    pub(super) fn id(&self, k: usize) -> Result<u64, FileError> {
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

    pub(super) fn num(&self, k: usize) -> Result<f64, FileError> {
        let text = self.text(k, self.field_name(k), self.layout.len())?;
        finite_number(text).map_err(|kind| self.field_error(k, kind))
    }

    pub(super) fn out_of_range(&self, k: usize, range: &'static str) -> FileError {
        let text = self.fields.get(k).copied().unwrap_or_default().to_owned();
        self.field_error(k, FileErrorKind::OutOfRange { text, range })
    }

    pub(super) fn nums<const N: usize>(&self, start: usize) -> Result<[f64; N], FileError> {
        let mut out = [0.0; N];
        for (i, v) in out.iter_mut().enumerate() {
            *v = self.num(start + i)?;
        }
        Ok(out)
    }

    /// The information numbers, in file order.
    pub(super) fn info_numbers(&self) -> Result<Vec<f64>, FileError> {
        let start = self.layout.head.len();
        (start..start + self.layout.info)
            .map(|k| self.num(k))
            .collect()
    }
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
pub(super) struct Reader<'a> {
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
    let text = decoded_text(text, name)?;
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
        let Some(spec) = records::spec_of(self.format, tag) else {
            let entry = self.unknown.entry(tag.to_owned()).or_insert((line, 0));
            entry.1 += 1;
            return Ok(());
        };
        let rec = Record {
            name: self.name,
            line,
            tag,
            fields,
            layout: &spec.layout,
        };
        (spec.read)(self, &rec)?;
        if !spec.layout.variadic {
            self.extra_fields(&rec);
        }
        Ok(())
    }

    /// An `EDGE_SWITCH_PRIOR`, kept until the end because g2o allows records in any order.
    pub(super) fn switch_prior(&mut self, rec: &Record<'_>, id: u64, mean: f64, information: f64) {
        self.switch_priors.push((id, mean, information, rec.line));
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

    pub(super) fn vertex(
        &mut self,
        rec: &Record<'_>,
        id: u64,
        vertex: Vertex,
    ) -> Result<(), FileError> {
        self.check_dimension(rec, vertex.is_3d())?;
        if let Some(&first_line) = self.vertex_lines.get(&id) {
            return Err(rec.field_error(0, FileErrorKind::DuplicateVertex { id, first_line }));
        }
        self.vertex_lines.insert(id, rec.line);
        self.graph.vertices.insert(id, vertex);
        Ok(())
    }

    /// A switch variable; its id shares the vertices' id space, so it must not repeat one.
    pub(super) fn switch(
        &mut self,
        rec: &Record<'_>,
        id: u64,
        value: f64,
    ) -> Result<(), FileError> {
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

    pub(super) fn edge(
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
        // iSAM numbers landmarks apart from poses: `LANDMARK 3 3` joins two vertices.
        let apart = self.format == Format::Isam && !measurement.is_between_poses();
        if from == to && !apart {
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

    pub(super) fn fix(&mut self, rec: &Record<'_>) -> Result<(), FileError> {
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

    pub(super) fn params_offset(&mut self, rec: &Record<'_>) -> Result<(), FileError> {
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
        Ok(())
    }

    /// Folds a g2o sensor offset into an `EDGE_SE3_TRACKXYZ` measurement, which g2o expresses
    /// in the sensor frame (pose ∘ offset): in the pose frame the point is offset · p and the
    /// information R I Rᵀ.
    pub(super) fn apply_offset(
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
    pub(super) fn pose_quaternion(
        &mut self,
        rec: &Record<'_>,
        start: usize,
    ) -> Result<Se3, FileError> {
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
            nothing_read(name, format, &unknown, fix_lines.is_empty())?;
        }
        if format == Format::Isam
            && let Some((line, message)) = number_isam_landmarks(&mut graph, name)?
        {
            warnings.push("iSAM landmark ids", name, line, message);
        }
        attach_switch_priors(&mut graph, &switch_priors, name)?;
        check_switch_references(&graph, name)?;
        if graph.has_vertices() {
            check_edge_ends(&graph, name)?;
        } else {
            check_edge_roles(&graph, name)?;
        }
        check_fixes(&graph, &fix_lines, name)?;
        for (tag, (line, count)) in unknown {
            warnings.push(
                "unknown records",
                name,
                line,
                unknown_record(format, &tag, count),
            );
        }
        Ok(Loaded {
            graph,
            warnings: warnings.finish(name),
            repaired_information: repaired,
        })
    }
}

/// The error for a file without vertices, edges or switches: nothing but unknown records, or
/// nothing at all (a file of FIX lines only is left to the FIX check).
fn nothing_read(
    name: &str,
    format: Format,
    unknown: &BTreeMap<String, (usize, usize)>,
    no_fix: bool,
) -> Result<(), FileError> {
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
    if no_fix {
        return Err(FileError::new(name, 0, None, FileErrorKind::Empty));
    }
    Ok(())
}

/// iSAM numbers landmarks apart from poses, so each `LANDMARK`'s landmark l becomes vertex
/// N + 1 + l after the largest pose id N; in a file with vertices it also gets a `VERTEX_XY`
/// at its first observation (the pose's vertex ∘ the measurement). Returns the line of the
/// first `LANDMARK` and the warning that says so, if there is one.
fn number_isam_landmarks(
    graph: &mut PoseGraph,
    name: &str,
) -> Result<Option<(usize, String)>, FileError> {
    // Every point edge of an iSAM file is a LANDMARK.
    let is_landmark = |e: &Edge| matches!(e.measurement, Measurement::Point2(_));
    let Some(first_line) = graph.edges.iter().find(|e| is_landmark(e)).map(|e| e.line) else {
        return Ok(None);
    };
    let pose_ends = graph.edges.iter().flat_map(|e| {
        let to = if is_landmark(e) { e.from } else { e.to };
        [e.from, to]
    });
    let largest = graph
        .vertices
        .keys()
        .copied()
        .chain(pose_ends)
        .max()
        .unwrap_or(0);
    let base = largest.checked_add(1);
    for e in graph.edges.iter_mut().filter(|e| is_landmark(e)) {
        let Some(id) = base.and_then(|b| b.checked_add(e.to)) else {
            return Err(FileError::new(
                name,
                e.line,
                Some("to".into()),
                FileErrorKind::Inconsistent(format!(
                    "landmark {} cannot be numbered after the poses (the largest pose id is \
                     {largest}): the id overflows",
                    e.to
                )),
            ));
        };
        e.to = id;
    }
    let PoseGraph {
        vertices, edges, ..
    } = graph;
    if !vertices.is_empty() {
        for e in edges.iter() {
            if let (Measurement::Point2(z), Some(Vertex::Se2(x))) =
                (&e.measurement, vertices.get(&e.from))
            {
                let point = Vertex::Point2(x.act(z));
                vertices.entry(e.to).or_insert(point);
            }
        }
    }
    // No overflow: the loop above has returned an error if there was one.
    let base = largest + 1;
    Ok(Some((
        first_line,
        format!(
            "iSAM numbers landmarks apart from poses: landmark l is vertex {base} + l here (after \
             the largest pose id, {largest})"
        ),
    )))
}

/// In a file with vertices, every edge must join defined vertices of the right kinds.
fn check_edge_ends(graph: &PoseGraph, name: &str) -> Result<(), FileError> {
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
    Ok(())
}

/// Every FIX id (with its line and position on it) must name a vertex, not a switch.
fn check_fixes(
    graph: &PoseGraph,
    fix_lines: &[(u64, usize, usize)],
    name: &str,
) -> Result<(), FileError> {
    for &(id, line, k) in fix_lines {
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
    Ok(())
}

/// The warning for `count` records of the unknown `tag`, with a hint when it belongs to the
/// other format.
fn unknown_record(format: Format, tag: &str, count: usize) -> String {
    let more = if count > 1 {
        format!(" ({count} lines, the first here)")
    } else {
        String::new()
    };
    let hint = match (format, tag) {
        (Format::Toro, "EQUIV") => " (TORO's edge merging is not supported)",
        (Format::G2o, "VERTEX2" | "EDGE2" | "VERTEX3" | "EDGE3") => {
            " (a TORO record in a g2o file?)"
        }
        (Format::G2o | Format::Toro, "ODOMETRY" | "LANDMARK") => " (an iSAM record?)",
        (Format::Toro, t) if t.starts_with("VERTEX_") || t.starts_with("EDGE_") => {
            " (a g2o record in a TORO file?)"
        }
        (Format::Isam, t) if t.starts_with("VERTEX_") || t.starts_with("EDGE_") => {
            " (a g2o record in an iSAM file?)"
        }
        _ => "",
    };
    format!("unknown record `{tag}` ignored{more}{hint}")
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
