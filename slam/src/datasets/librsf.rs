//! libRSF's text format: one measurement per line, as the datasets of libRSF (the robust
//! sensor fusion library of TU Chemnitz, <https://github.com/TUC-ProAut/libRSF>) store them.
//!
//! ```no_run
//! use std::path::Path;
//! use sextant_slam::datasets::librsf::read_librsf;
//!
//! let data = read_librsf(Path::new("Ranging_Simulation/M3500_heavy-tailed_Input.txt"))?;
//! println!("{} odometry, {} ranges", data.odometry.len(), data.ranges.len());
//! # Ok::<(), sextant_slam::io::FileError>(())
//! ```
//!
//! # Records
//!
//! The first token of a line names the record; the numbers after it are separated by any
//! whitespace (the files pad their lines with trailing blanks). The layouts are those of the
//! datasets' `readme.txt` (Ranging_Simulation and SLAM), whose column numbers count the type
//! as column 1:
//!
//! | type | fields | struct |
//! | --- | --- | --- |
//! | `odom2` | time \[s\], vx, vy [m/s], turn rate [rad/s], their three variances | [`Odometry2`] |
//! | `range2` | time \[s\], range \[m\], range variance \[m²\], module x, module y \[m\], module id, and a further number the readme does not list | [`Range2`] |
//! | `loop` | time of the first pose, time of the second pose \[s\], similarity in [0, 1] | [`LoopCandidate`] |
//! | `point2` | time \[s\], x, y \[m\], 2×2 covariance row-major (zeros in these files) | [`Point2`] |
//! | `angle` | three numbers, undocumented | [`Angle`] |
//!
//! What the readmes do not document, and how it is kept:
//! - `range2` lines in the ranging files have a 7th number (column 8), 0 on every line; the
//!   readme lists 6. Both lengths are accepted and the 7th is kept raw in
//!   [`Range2::column8`].
//! - The readme calls the range a "pseudorange" but lists no clock bias or offset term, and
//!   libRSF's own range factor (`RangeFactor.h`) is the plain distance to the module; nothing
//!   here models a bias.
//! - The ground-truth files (`*_GT.txt`) also hold `angle` records, which neither readme
//!   mentions. Their three numbers are kept raw in [`Angle::values`]. (In the files the first
//!   matches the `point2` timestamps and the second looks like a heading in radians, but that
//!   is an observation, not documentation.)
//!
//! # What the reader checks
//!
//! Every problem is a [`FileError`] naming the file, the 1-based line and the field (by the
//! names in the tables of each struct's docs), never a panic: an unknown record type
//! ([`FileErrorKind::Invalid`], field `type`), a line with too few numbers
//! ([`FileErrorKind::MissingField`], naming the first missing field) or too many
//! ([`FileErrorKind::Invalid`], naming the first extra column), a field that is not a number
//! ([`FileErrorKind::NotANumber`]) or not a finite one ([`FileErrorKind::NotFinite`]), and
//! [`FileErrorKind::OutOfRange`] for a negative variance, a module id that is not a
//! non-negative integer, or a similarity outside [0, 1]. A file without records is
//! [`FileErrorKind::Empty`]; NUL bytes or invalid UTF-8 are [`FileErrorKind::Binary`]. `#`
//! starts a comment, as in the other readers (libRSF's files have none). Records are kept in
//! file order; nothing is sorted or matched by time here.
//!
//! # Licences
//!
//! The reader holds no data. The Ranging_Simulation set is CC BY-SA 4.0 (T. Pfeifer, TU
//! Chemnitz); the SLAM set is CC BY-NC-SA 4.0 (P. Neubert, S. Schubert, TU Chemnitz; cite
//! Neubert, Schubert & Protzel, RA-L 2019), so it is read from where it lies, never copied.

use std::path::Path;

use nalgebra::Vector2;

use crate::io::{FileError, FileErrorKind, as_text, decoded_text, finite_number, lines};

/// A 2D odometry measurement (`odom2`): velocities in the robot frame and their variances.
///
/// Fields as errors name them: `time`, `vx`, `vy`, `turn_rate`, `var_vx`, `var_vy`,
/// `var_turn_rate`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Odometry2 {
    /// The 1-based line it was read from.
    pub line: usize,
    /// Time stamp \[s\].
    pub time: f64,
    /// Velocity along the robot's x axis [m/s].
    pub vx: f64,
    /// Velocity along the robot's y axis [m/s].
    pub vy: f64,
    /// Turn rate [rad/s].
    pub turn_rate: f64,
    /// Variances of vx [m²/s²], vy [m²/s²] and the turn rate [rad²/s²] (the readme's
    /// "covariance", its diagonal), each ≥ 0.
    pub variance: [f64; 3],
}

/// A range to a UWB module at a known position (`range2`).
///
/// Fields as errors name them: `time`, `range`, `var_range`, `module_x`, `module_y`,
/// `module_id`, `column8`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Range2 {
    /// The 1-based line it was read from.
    pub line: usize,
    /// Time stamp \[s\].
    pub time: f64,
    /// The measured range (the readme's "pseudorange mean") \[m\].
    pub range: f64,
    /// Its variance (the readme's "pseudorange covariance") \[m²\], ≥ 0.
    pub variance: f64,
    /// The module's position \[m\].
    pub module: Vector2<f64>,
    /// The module's id.
    pub module_id: u64,
    /// The number after the id, which the readme does not list (0 on every line of the
    /// ranging files); `None` when the line ends after the id as the readme has it.
    pub column8: Option<f64>,
}

/// A place-recognition loop-closure candidate (`loop`): the two poses' times and how similar
/// the places looked. Candidates include false positives; the record claims nothing about
/// their relative pose.
///
/// Fields as errors name them: `time`, `time_ref`, `similarity`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LoopCandidate {
    /// The 1-based line it was read from.
    pub line: usize,
    /// Time stamp of the first connected pose \[s\].
    pub time: f64,
    /// Time stamp of the second connected pose \[s\].
    pub time_ref: f64,
    /// Similarity score in [0, 1], 1 the most similar.
    pub similarity: f64,
}

/// A 2D position with its covariance (`point2`), the ground truth of the datasets.
///
/// Fields as errors name them: `time`, `x`, `y`, `cov_xx`, `cov_xy`, `cov_yx`, `cov_yy`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Point2 {
    /// The 1-based line it was read from.
    pub line: usize,
    /// Time stamp \[s\].
    pub time: f64,
    /// The position \[m\].
    pub position: Vector2<f64>,
    /// The 2×2 covariance, row-major \[m²\]; zeros in the published ground truths. The diagonal
    /// (variances) is ≥ 0.
    pub covariance: [f64; 4],
}

/// An `angle` record, which the readmes do not document: its three numbers as written.
///
/// Fields as errors name them: `value[0]`, `value[1]`, `value[2]`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Angle {
    /// The 1-based line it was read from.
    pub line: usize,
    /// The numbers, raw.
    pub values: [f64; 3],
}

/// Everything in a libRSF file, by record type, each in file order.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LibRsfData {
    /// `odom2` records.
    pub odometry: Vec<Odometry2>,
    /// `range2` records.
    pub ranges: Vec<Range2>,
    /// `loop` records.
    pub loops: Vec<LoopCandidate>,
    /// `point2` records.
    pub points: Vec<Point2>,
    /// `angle` records.
    pub angles: Vec<Angle>,
}

impl LibRsfData {
    /// The number of records of all types.
    pub fn len(&self) -> usize {
        self.odometry.len()
            + self.ranges.len()
            + self.loops.len()
            + self.points.len()
            + self.angles.len()
    }

    /// Whether there are no records.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// Reads a libRSF text file (see the [module docs](self) for the records and the checks).
pub fn read_librsf(path: &Path) -> Result<LibRsfData, FileError> {
    let name = path.display().to_string();
    let bytes = std::fs::read(path).map_err(|e| FileError::io(path, "cannot read", e))?;
    let text = as_text(&bytes, &name)?;
    parse_librsf(text, path)
}

/// Parses libRSF text; `path_for_errors` names the file in errors.
pub fn parse_librsf(text: &str, path_for_errors: &Path) -> Result<LibRsfData, FileError> {
    let name = path_for_errors.display().to_string();
    let text = decoded_text(text, &name)?;
    let mut data = LibRsfData::default();
    for (line, _, content) in lines(text) {
        let mut tokens = content.split_whitespace();
        let Some(tag) = tokens.next() else { continue };
        let rec = Record {
            name: &name,
            line,
            tag,
            fields: tokens.collect(),
        };
        match tag {
            "odom2" => data.odometry.push(odom2(&rec)?),
            "range2" => data.ranges.push(range2(&rec)?),
            "loop" => data.loops.push(loop_candidate(&rec)?),
            "point2" => data.points.push(point2(&rec)?),
            "angle" => data.angles.push(angle(&rec)?),
            _ => {
                let message = format!(
                    "`{tag}` is not a libRSF record type this reader knows \
                     (odom2, range2, loop, point2, angle)"
                );
                return Err(rec.error(Some("type".into()), FileErrorKind::Invalid { message }));
            }
        }
    }
    if data.is_empty() {
        return Err(FileError::new(&name, 0, None, FileErrorKind::Empty));
    }
    Ok(data)
}

fn odom2(rec: &Record<'_>) -> Result<Odometry2, FileError> {
    rec.check_len(ODOM2, ODOM2.len())?;
    let [time, vx, vy, turn_rate] = rec.nums::<4>(ODOM2, 0)?;
    Ok(Odometry2 {
        line: rec.line,
        time,
        vx,
        vy,
        turn_rate,
        variance: [
            rec.variance(ODOM2, 4)?,
            rec.variance(ODOM2, 5)?,
            rec.variance(ODOM2, 6)?,
        ],
    })
}

fn range2(rec: &Record<'_>) -> Result<Range2, FileError> {
    // The readme lists 6 numbers, the ranging files have 7 (see the module docs).
    rec.check_len(RANGE2, RANGE2.len() - 1)?;
    let [time, range] = rec.nums::<2>(RANGE2, 0)?;
    let variance = rec.variance(RANGE2, 2)?;
    let [x, y] = rec.nums::<2>(RANGE2, 3)?;
    let module_id = rec.module_id(5)?;
    let column8 = if rec.fields.len() > 6 {
        Some(rec.num(RANGE2, 6)?)
    } else {
        None
    };
    Ok(Range2 {
        line: rec.line,
        time,
        range,
        variance,
        module: Vector2::new(x, y),
        module_id,
        column8,
    })
}

fn loop_candidate(rec: &Record<'_>) -> Result<LoopCandidate, FileError> {
    rec.check_len(LOOP, LOOP.len())?;
    let [time, time_ref, similarity] = rec.nums::<3>(LOOP, 0)?;
    if !(0.0..=1.0).contains(&similarity) {
        return Err(rec.out_of_range(LOOP, 2, "a similarity is in [0, 1]"));
    }
    Ok(LoopCandidate {
        line: rec.line,
        time,
        time_ref,
        similarity,
    })
}

fn point2(rec: &Record<'_>) -> Result<Point2, FileError> {
    rec.check_len(POINT2, POINT2.len())?;
    let [time, x, y, xx, xy, yx, yy] = rec.nums::<7>(POINT2, 0)?;
    for (k, v) in [(3, xx), (6, yy)] {
        if v < 0.0 {
            return Err(rec.out_of_range(POINT2, k, "a variance cannot be negative"));
        }
    }
    Ok(Point2 {
        line: rec.line,
        time,
        position: Vector2::new(x, y),
        covariance: [xx, xy, yx, yy],
    })
}

fn angle(rec: &Record<'_>) -> Result<Angle, FileError> {
    rec.check_len(ANGLE, ANGLE.len())?;
    Ok(Angle {
        line: rec.line,
        values: rec.nums::<3>(ANGLE, 0)?,
    })
}

const ODOM2: &[&str] = &[
    "time",
    "vx",
    "vy",
    "turn_rate",
    "var_vx",
    "var_vy",
    "var_turn_rate",
];
const RANGE2: &[&str] = &[
    "time",
    "range",
    "var_range",
    "module_x",
    "module_y",
    "module_id",
    "column8",
];
const LOOP: &[&str] = &["time", "time_ref", "similarity"];
const POINT2: &[&str] = &["time", "x", "y", "cov_xx", "cov_xy", "cov_yx", "cov_yy"];
const ANGLE: &[&str] = &["value[0]", "value[1]", "value[2]"];

/// One line's fields after the type.
struct Record<'a> {
    name: &'a str,
    line: usize,
    tag: &'a str,
    fields: Vec<&'a str>,
}

impl Record<'_> {
    fn error(&self, field: Option<String>, kind: FileErrorKind) -> FileError {
        FileError::new(self.name, self.line, field, kind)
    }

    /// At least `min` and at most `names.len()` fields.
    fn check_len(&self, names: &[&str], min: usize) -> Result<(), FileError> {
        let found = self.fields.len();
        if found < min {
            return Err(self.error(
                Some(names[found].to_owned()),
                FileErrorKind::MissingField {
                    tag: self.tag.to_owned(),
                    found,
                    expected: min,
                },
            ));
        }
        if found > names.len() {
            // Columns as the readmes number them: the type is column 1.
            let column = names.len() + 2;
            let message = format!(
                "{} has {} numbers after its type, this line has {found}",
                self.tag,
                names.len()
            );
            return Err(self.error(
                Some(format!("column {column}")),
                FileErrorKind::Invalid { message },
            ));
        }
        Ok(())
    }

    fn num(&self, names: &[&str], k: usize) -> Result<f64, FileError> {
        finite_number(self.fields[k]).map_err(|kind| self.error(Some(names[k].to_owned()), kind))
    }

    fn nums<const N: usize>(&self, names: &[&str], start: usize) -> Result<[f64; N], FileError> {
        let mut out = [0.0; N];
        for (i, v) in out.iter_mut().enumerate() {
            *v = self.num(names, start + i)?;
        }
        Ok(out)
    }

    fn variance(&self, names: &[&str], k: usize) -> Result<f64, FileError> {
        let v = self.num(names, k)?;
        if v < 0.0 {
            return Err(self.out_of_range(names, k, "a variance cannot be negative"));
        }
        Ok(v)
    }

    fn module_id(&self, k: usize) -> Result<u64, FileError> {
        let text = self.fields[k];
        if let Ok(id) = text.parse::<u64>() {
            return Ok(id);
        }
        // A number that is no id is out of range; anything else is not a number at all.
        self.num(RANGE2, k)?;
        Err(self.out_of_range(RANGE2, k, "a module id is an integer from 0"))
    }

    fn out_of_range(&self, names: &[&str], k: usize, range: &'static str) -> FileError {
        let text = self.fields.get(k).copied().unwrap_or_default().to_owned();
        self.error(
            Some(names[k].to_owned()),
            FileErrorKind::OutOfRange { text, range },
        )
    }
}
