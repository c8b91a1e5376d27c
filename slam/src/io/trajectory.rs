//! Trajectory files: TUM and KITTI for evaluation tools, and the "x y θ per line" ground-truth
//! files of the 2D datasets.

use std::io::Write;
use std::path::Path;

use nalgebra::{UnitQuaternion, Vector3};
use sextant_manifolds::{Se2, Se3, So3};

use super::error::{FileError, FileErrorKind};
use super::read::{as_text, finite_number, lines};
use super::write::{Num, atomically};

/// The planar pose as a pose in space: the same x, y at z = 0, rotated by θ about z.
pub fn se2_to_se3(p: &Se2) -> Se3 {
    let t = p.translation();
    let q = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), p.angle());
    Se3::from_parts(So3::from_unit_quaternion(q), Vector3::new(t.x, t.y, 0.0))
}

fn check_finite(path: &Path, k: usize, values: &[f64]) -> Result<(), FileError> {
    if values.iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(FileError::whole(
            path,
            FileErrorKind::Unwritable(format!("pose {k} is not finite")),
        ))
    }
}

/// Writes a trajectory in the TUM RGB-D format (as `evo` and the TUM tools read it): one line
/// `t x y z qx qy qz qw` per pose, with full f64 precision, atomically (see
/// [`write_graph`](super::write_graph)).
pub fn write_tum(poses: &[(f64, Se3)], path: &Path) -> Result<(), FileError> {
    for (k, (t, p)) in poses.iter().enumerate() {
        check_finite(path, k, &[*t])?;
        check_finite(path, k, &p.to_translation_quaternion())?;
    }
    atomically(path, |w: &mut dyn Write| {
        let io = |e| FileError::io(path, "cannot write", e);
        for (t, p) in poses {
            write!(w, "{}", Num(*t)).map_err(io)?;
            for v in p.to_translation_quaternion() {
                write!(w, " {}", Num(v)).map_err(io)?;
            }
            writeln!(w).map_err(io)?;
        }
        Ok(())
    })
}

/// Writes a trajectory in the KITTI odometry format: one line per pose with the 12 numbers of
/// the 3×4 matrix [R | t], row by row, atomically (see [`write_graph`](super::write_graph)).
pub fn write_kitti(poses: &[Se3], path: &Path) -> Result<(), FileError> {
    for (k, p) in poses.iter().enumerate() {
        check_finite(path, k, &p.to_translation_quaternion())?;
    }
    atomically(path, |w: &mut dyn Write| {
        let io = |e| FileError::io(path, "cannot write", e);
        for p in poses {
            let m = p.matrix();
            let mut first = true;
            for r in 0..3 {
                for c in 0..4 {
                    let sep = if first { "" } else { " " };
                    first = false;
                    write!(w, "{sep}{}", Num(m[(r, c)])).map_err(io)?;
                }
            }
            writeln!(w).map_err(io)?;
        }
        Ok(())
    })
}

/// Reads a file of planar poses, `x y θ` per line, the pose with id k on the k-th pose line
/// (0-based; blank lines and `#` comments are skipped), as the 2D ground-truth files
/// (`M3500_groundtruth_poses.txt`) are. For ground truth stored as a g2o file's vertices, use
/// [`read_graph`](super::read_graph) instead.
pub fn read_poses_xyt(path: &Path) -> Result<Vec<Se2>, FileError> {
    let name = path.display().to_string();
    let bytes = std::fs::read(path).map_err(|e| FileError::io(path, "cannot read", e))?;
    let text = as_text(&bytes, &name)?;
    let mut poses = Vec::new();
    const FIELDS: [&str; 3] = ["x", "y", "theta"];
    for (line, _, content) in lines(text) {
        let fields: Vec<&str> = content.split_whitespace().collect();
        if fields.is_empty() {
            continue;
        }
        let mut xyt = [0.0; 3];
        for (k, v) in xyt.iter_mut().enumerate() {
            let field = Some(FIELDS[k].to_owned());
            let Some(text) = fields.get(k) else {
                return Err(FileError::new(
                    &name,
                    line,
                    field,
                    FileErrorKind::MissingField {
                        tag: "a pose line".into(),
                        found: fields.len(),
                        expected: 3,
                    },
                ));
            };
            *v = finite_number(text).map_err(|kind| FileError::new(&name, line, field, kind))?;
        }
        if fields.len() > 3 {
            return Err(FileError::new(
                &name,
                line,
                None,
                FileErrorKind::Inconsistent(format!(
                    "a pose line has 3 numbers (x y θ), this one has {}",
                    fields.len()
                )),
            ));
        }
        let [x, y, theta] = xyt;
        poses.push(Se2::new(x, y, theta));
    }
    if poses.is_empty() {
        return Err(FileError::new(&name, 0, None, FileErrorKind::Empty));
    }
    Ok(poses)
}

/// The poses of a graph's vertices, by id, as poses in space (points are left out).
pub fn trajectory(
    vertices: &std::collections::BTreeMap<u64, crate::graph::Vertex>,
) -> Vec<(u64, Se3)> {
    use crate::graph::Vertex;
    vertices
        .iter()
        .filter_map(|(&id, v)| match v {
            Vertex::Se2(x) => Some((id, se2_to_se3(x))),
            Vertex::Se3(x) => Some((id, *x)),
            _ => None,
        })
        .collect()
}

/// Reads a trajectory from a g2o or TORO graph's vertices, or from "x y θ" lines (line k is
/// pose k), telling them apart by whether the first record starts with a letter.
pub fn read_trajectory(path: &Path) -> Result<Vec<(u64, Se3)>, FileError> {
    let head = std::fs::read(path).map_err(|e| FileError::io(path, "read", e))?;
    let first = String::from_utf8_lossy(&head[..head.len().min(4096)])
        .lines()
        .map(str::trim)
        .find(|l| !l.is_empty() && !l.starts_with('#'))
        .unwrap_or_default()
        .to_string();
    if first.starts_with(|c: char| c.is_ascii_alphabetic()) {
        let loaded = super::read_graph(path, &super::ReadOptions::default())?;
        Ok(trajectory(&loaded.graph.vertices))
    } else {
        Ok(read_poses_xyt(path)?
            .iter()
            .enumerate()
            .map(|(i, x)| (i as u64, se2_to_se3(x)))
            .collect())
    }
}
