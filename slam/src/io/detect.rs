//! Which format a file is in: by its extension, else by its records. TORO and iSAM share the
//! tags `EDGE2` and `EDGE3` with different numbers after the measurement (TORO's information
//! in its own order, iSAM's row-major upper-triangular square root of it), so between those
//! two the numbers decide, as GTSAM's `load2D` does: the layout under which the first edge's
//! matrix is positive definite.

use std::path::Path;

use super::Format;
use super::read::{finite_number, lines};
use super::records::{square_root_information, toro2_information, upper_triangle};
use crate::graph::is_positive_definite;

/// The format of `text` (read from `path`), and why, when the choice is iSAM made from the
/// numbers (the warning [`read_graph`](super::read_graph) gives).
pub(super) fn detect(path: &Path, text: &str) -> (Format, Option<String>) {
    let ext = path
        .extension()
        .map(|e| e.to_string_lossy().to_ascii_lowercase());
    match ext.as_deref() {
        Some("g2o") => return (Format::G2o, None),
        Some("graph") => return (Format::Toro, None),
        _ => {}
    }
    let first_tag = lines(text).find_map(|(_, _, content)| content.split_whitespace().next());
    match first_tag {
        Some(
            "VERTEX2" | "EDGE2" | "VERTEX3" | "EDGE3" | "VERTEX" | "EDGE" | "EQUIV" | "ODOMETRY"
            | "LANDMARK",
        ) => toro_or_isam(text),
        _ => (Format::G2o, None),
    }
}

/// What the records of a file that starts with a TORO or iSAM tag say.
#[derive(Default)]
struct Evidence<'a> {
    /// Whether it has TORO's vertices (iSAM files have none).
    vertices: bool,
    /// The first tag that only one of the two formats has: the format, line and tag.
    own_tag: Option<(Format, usize, &'a str)>,
    /// The first `EDGE2` or `EDGE3`: its line, tag and fields.
    first_edge: Option<(usize, &'a str, Vec<&'a str>)>,
}

impl<'a> Evidence<'a> {
    fn of(text: &'a str) -> Self {
        let mut evidence = Evidence::default();
        for (line, _, content) in lines(text) {
            let mut fields = content.split_whitespace();
            let Some(tag) = fields.next() else { continue };
            match tag {
                "VERTEX2" | "VERTEX3" | "VERTEX" => evidence.vertices = true,
                "EDGE" | "EQUIV" => {
                    evidence.own_tag.get_or_insert((Format::Toro, line, tag));
                }
                "ODOMETRY" | "LANDMARK" => {
                    evidence.own_tag.get_or_insert((Format::Isam, line, tag));
                }
                "EDGE2" | "EDGE3" if evidence.first_edge.is_none() => {
                    evidence.first_edge = Some((line, tag, fields.collect()));
                }
                _ => {}
            }
        }
        evidence
    }
}

/// TORO or iSAM: a tag of only one of them decides; else the first `EDGE2`/`EDGE3` is read
/// under both layouts, and the one whose matrix is positive definite wins. When both are,
/// TORO wins if the file has vertices and iSAM if not (its files have none); when neither is,
/// or the record is malformed, TORO, whose reader then reports the line. A choice of iSAM
/// comes with the sentence that reports it.
fn toro_or_isam(text: &str) -> (Format, Option<String>) {
    const SQUARE_ROOT: &str = "the row-major upper-triangular square-root information";
    let evidence = Evidence::of(text);
    match evidence.own_tag {
        Some((Format::Isam, line, tag)) => {
            let why = format!(
                "read as iSAM text (`{tag}` on line {line} is an iSAM record; the numbers after \
                 each measurement are {SQUARE_ROOT})"
            );
            return (Format::Isam, Some(why));
        }
        Some((format, ..)) => return (format, None),
        None => {}
    }
    let Some((line, tag, fields)) = &evidence.first_edge else {
        return (Format::Toro, None);
    };
    let Some((toro, isam)) = positive_definite_under_both(tag, fields) else {
        return (Format::Toro, None);
    };
    let why = match (toro, isam) {
        (false, true) => {
            format!("under TORO's order line {line}'s matrix is not positive definite")
        }
        (true, true) if !evidence.vertices => format!(
            "line {line}'s numbers are positive definite under both TORO's and iSAM's layouts, \
             and the file has no VERTEX records, which iSAM files lack; name it .graph to read \
             it as TORO"
        ),
        _ => return (Format::Toro, None),
    };
    let why = format!("read as iSAM text ({tag} numbers are {SQUARE_ROOT}; {why})");
    (Format::Isam, Some(why))
}

/// Whether an `EDGE2`'s or `EDGE3`'s numbers make a positive definite information under
/// TORO's layout and under iSAM's; `None` when they are not all there and finite.
fn positive_definite_under_both(tag: &str, fields: &[&str]) -> Option<(bool, bool)> {
    // ids, the measurement, the matrix's numbers
    let (head, n) = if tag == "EDGE2" { (5, 3) } else { (8, 6) };
    let count = n * (n + 1) / 2;
    let numbers = fields
        .get(head..head + count)?
        .iter()
        .map(|text| finite_number(text).ok())
        .collect::<Option<Vec<f64>>>()?;
    let toro = if n == 3 {
        toro2_information(&numbers)
    } else {
        // The conversion to g2o's coordinates (D I D, D diagonal and invertible) keeps it
        // positive definite or not.
        upper_triangle(n, &numbers)
    };
    let isam = square_root_information(n, &numbers);
    Some((is_positive_definite(&toro), is_positive_definite(&isam)))
}
