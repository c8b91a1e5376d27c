//! Errors and warnings of the readers and writers, each naming the file, the line and, where
//! it helps, the field.

use std::fmt;
use std::path::Path;

/// Why a file could not be read or written.
///
/// Displays as `path:line: field `name`: message`; the `:line` part is left out for problems
/// of the whole file (line 0: I/O, an empty file, a graph that cannot be written), and the
/// field part when no single field is at fault.
#[derive(Debug)]
pub struct FileError {
    /// The file's path, or the name given to [`parse_graph`](super::parse_graph).
    pub path: String,
    /// The 1-based line; 0 for a problem of the whole file.
    pub line: usize,
    /// The field at fault, e.g. `qw`, `information[4]` (the 5th number of the information
    /// matrix as the file lists them), `to`.
    pub field: Option<String>,
    /// What is wrong.
    pub kind: FileErrorKind,
}

impl FileError {
    pub(crate) fn new(path: &str, line: usize, field: Option<String>, kind: FileErrorKind) -> Self {
        Self {
            path: path.to_owned(),
            line,
            field,
            kind,
        }
    }

    pub(crate) fn whole(path: &Path, kind: FileErrorKind) -> Self {
        Self::new(&path.display().to_string(), 0, None, kind)
    }

    /// The operation `op` ("cannot read", "cannot create", ...) on `path` failed with
    /// `source`.
    pub fn io(path: &Path, op: &'static str, source: std::io::Error) -> Self {
        Self::whole(path, FileErrorKind::Io { op, source })
    }
}

impl fmt::Display for FileError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.path)?;
        if self.line > 0 {
            write!(f, ":{}", self.line)?;
        }
        f.write_str(": ")?;
        if let Some(field) = &self.field {
            write!(f, "field `{field}`: ")?;
        }
        write!(f, "{}", self.kind)
    }
}

impl std::error::Error for FileError {
    // The kind's message, including any I/O error's, is already part of Display, so the chain
    // stops here rather than printing it twice.
}

/// What is wrong with a file (see [`FileError`] for where).
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum FileErrorKind {
    /// Reading, writing or renaming failed.
    #[error("{op}: {source}")]
    Io {
        /// What was being done, e.g. "cannot read".
        op: &'static str,
        /// The operating system's error.
        source: std::io::Error,
    },
    /// The file has no records at all.
    #[error("the file is empty (no records, only blank lines or comments)")]
    Empty,
    /// Every record had a tag this format does not know.
    #[error(
        "no vertices or edges: all {count} records have tags that {format} does not know \
         (the first, `{tag}`, on line {line}); is this a {format} file?"
    )]
    NothingRecognised {
        /// The format the file was read as.
        format: &'static str,
        /// The first unknown tag.
        tag: String,
        /// Its line.
        line: usize,
        /// How many records were ignored.
        count: usize,
    },
    /// NUL bytes or invalid UTF-8: not a text file.
    #[error("not a text file: {what} at byte {offset}")]
    Binary {
        /// "a NUL byte" or "invalid UTF-8".
        what: &'static str,
        /// The 0-based byte offset in the file.
        offset: usize,
    },
    /// The record ends before this field.
    #[error("missing: the line ends after {found} fields, and {tag} has {expected}")]
    MissingField {
        /// The record's tag.
        tag: String,
        /// How many fields after the tag the line has.
        found: usize,
        /// How many the record needs.
        expected: usize,
    },
    /// A numeric field that does not parse.
    #[error("`{text}` is not a number")]
    NotANumber {
        /// The field as written.
        text: String,
    },
    /// NaN or ±∞.
    #[error("`{text}` is not a finite number")]
    NotFinite {
        /// The field as written.
        text: String,
    },
    /// A vertex id that is not a non-negative integer.
    #[error("`{text}` is not a vertex id (an integer from 0 to 18446744073709551615)")]
    BadId {
        /// The field as written.
        text: String,
    },
    /// An information matrix that is not symmetric positive definite.
    #[error(
        "the information matrix is not positive definite ({detail}); \
         ReadOptions::fix_information repairs such matrices"
    )]
    NotPositiveDefinite {
        /// What its eigenvalues are.
        detail: String,
    },
    /// An all-zero quaternion, which is no rotation.
    #[error("the quaternion (qx, qy, qz, qw) is zero")]
    ZeroQuaternion,
    /// A vertex id defined a second time.
    #[error("vertex {id} is defined twice (first on line {first_line})")]
    DuplicateVertex {
        /// The id.
        id: u64,
        /// Where it was first defined.
        first_line: usize,
    },
    /// An edge names a vertex that the file does not define (files with vertices only).
    #[error(
        "vertex {id} is not defined in this file (edges must join defined vertices when a file \
         has any)"
    )]
    UnknownVertex {
        /// The id.
        id: u64,
    },
    /// A number outside the range its field allows (a max-mixture weight outside (0, 1], a
    /// switch prior's information that is not positive).
    #[error("`{text}` is out of range: {range}")]
    OutOfRange {
        /// The field as written.
        text: String,
        /// What the field allows, e.g. "the weight must be in (0, 1]".
        range: &'static str,
    },
    /// A line of an outlier list ([`read_outliers`](crate::corrupt::read_outliers)) that is
    /// not an edge index.
    #[error("`{text}` is not an edge index (an integer from 0)")]
    BadIndex {
        /// The field as written.
        text: String,
    },
    /// A value that breaks the format's rules in a way no other kind names (a calibration
    /// data set's header, say).
    #[error("{message}")]
    Invalid {
        /// What is wrong.
        message: String,
    },
    /// A switchable edge or a switch prior names a switch that the file does not define.
    #[error("switch {id} is not defined in this file (there is no `VERTEX_SWITCH {id}`)")]
    UnknownSwitch {
        /// The switch id.
        id: u64,
    },
    /// A FIX names an id that is in no vertex (or, without vertices, in no edge).
    #[error("FIX names vertex {id}, which is not in the graph")]
    FixUnknown {
        /// The id.
        id: u64,
    },
    /// The record is well formed but does not fit the rest of the file (wrong vertex kind at
    /// an edge end, 2D mixed with 3D, a parameter defined twice, ...).
    #[error("{0}")]
    Inconsistent(String),
    /// The graph cannot be written in the requested format (or breaks a graph invariant).
    #[error("cannot write the graph: {0}")]
    Unwritable(String),
}

/// Something in a file that was accepted but deserves a look: an unknown record, an
/// unnormalised quaternion, a repaired information matrix, ignored trailing fields, ...
///
/// Displays as `file:line: message` (`file: message` for line 0, used by summaries).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Warning {
    /// The file's path or name.
    pub file: String,
    /// The 1-based line; 0 for a summary of several lines.
    pub line: usize,
    /// What was noticed.
    pub message: String,
}

impl fmt::Display for Warning {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.line > 0 {
            write!(f, "{}:{}: {}", self.file, self.line, self.message)
        } else {
            write!(f, "{}: {}", self.file, self.message)
        }
    }
}
