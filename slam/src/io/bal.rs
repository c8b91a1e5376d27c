//! Bundle-adjustment-in-the-large (BAL) files (Agarwal, Snavely, Seitz & Szeliski 2010,
//! "Bundle adjustment in the large"; the format of the BAL project page).
//!
//! Numbers separated by any whitespace, line breaks included:
//!
//! ```text
//! num_cameras num_points num_observations
//! camera point x y          (num_observations times; 0-based indices, pixels)
//! ω_x ω_y ω_z t_x t_y t_z f k1 k2   (num_cameras times, usually one number a line)
//! X Y Z                     (num_points times)
//! ```
//!
//! Pixels have their origin at the image centre with y up. The camera model is
//! [`sextant_factors::Snavely`]: P = R(ω) X + t, p = −P/P_z,
//! x = f · (1 + k1‖p‖² + k2‖p‖⁴) · p.
//!
//! # The `-pre` files
//!
//! The data sets' README says only that the `-pre` files are already normalised
//! (pre-processed); this reader applies no normalisation of its own, so costs are in the
//! file's units. Measured on the two files in `../shared/datasets/bal/`: focal lengths are
//! 395–411 px (Ladybug, 49 cameras) and 1430–1572 px (the Dubrovnik cut); k1 and k2 are tiny
//! (|k1| < 1e-6, |k2| < 3e-12, where ‖p‖ is below about 1.5); 31812 of Ladybug's 31843
//! observations have their point in front of the camera (P_z < 0) and all 19 of Dubrovnik's;
//! the observations are sorted by point; Ladybug's points have median (−0.73, 0.11, −3.14)
//! with median absolute deviations 0.32, 0.30, 0.89, a scene a few units across rather than
//! one rescaled to a fixed spread; the initial costs ½Σ‖r‖² are 850912.46 (Ladybug) and
//! 2764.22 (Dubrovnik).
//!
//! Errors name the file, the line and the field: `num_points`, `observation[k].camera`,
//! `camera[i].f` (the fields ω_x … k2 are `rx ry rz tx ty tz f k1 k2`), `point[j].z`.

use std::io::Write;
use std::path::Path;

use nalgebra::{Vector2, Vector3};
use sextant_factors::SnavelyCamera;

use super::error::{FileError, FileErrorKind};
use super::{as_text, lines, write_atomically};

/// One observation: camera `camera` sees point `point` at `pixel`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BalObservation {
    /// 0-based camera index.
    pub camera: usize,
    /// 0-based point index.
    pub point: usize,
    /// The measured pixel (origin at the image centre, y up).
    pub pixel: Vector2<f64>,
}

/// A bundle adjustment problem as a BAL file holds it.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct BalProblem {
    /// The cameras' nine parameters each (see [`SnavelyCamera`]).
    pub cameras: Vec<SnavelyCamera>,
    /// The points.
    pub points: Vec<Vector3<f64>>,
    /// The observations, in file order.
    pub observations: Vec<BalObservation>,
}

/// The names of a camera's nine numbers in messages.
const CAMERA_FIELDS: [&str; 9] = ["rx", "ry", "rz", "tx", "ty", "tz", "f", "k1", "k2"];
const POINT_FIELDS: [&str; 3] = ["x", "y", "z"];

/// The numbers of a file with the line each is on.
struct Tokens<'a> {
    name: &'a str,
    tokens: Vec<(usize, &'a str)>,
    next: usize,
    last_line: usize,
}

impl<'a> Tokens<'a> {
    fn new(text: &'a str, name: &'a str) -> Self {
        let mut tokens = Vec::new();
        let mut last_line = 0;
        for (line, _, content) in lines(text) {
            last_line = line;
            tokens.extend(content.split_whitespace().map(|t| (line, t)));
        }
        Self {
            name,
            tokens,
            next: 0,
            last_line,
        }
    }

    fn remaining(&self) -> usize {
        self.tokens.len() - self.next
    }

    /// The next token, or an error naming `field` at the end of the file.
    fn take(&mut self, field: &dyn Fn() -> String) -> Result<(usize, &'a str), FileError> {
        let Some(&token) = self.tokens.get(self.next) else {
            return Err(FileError::new(
                self.name,
                self.last_line,
                Some(field()),
                FileErrorKind::Invalid {
                    message: "the file ends here, before this field".into(),
                },
            ));
        };
        self.next += 1;
        Ok(token)
    }

    fn float(&mut self, field: &dyn Fn() -> String) -> Result<f64, FileError> {
        let (line, text) = self.take(field)?;
        let err = |kind| FileError::new(self.name, line, Some(field()), kind);
        let value: f64 = text.parse().map_err(|_| {
            err(FileErrorKind::NotANumber {
                text: text.to_owned(),
            })
        })?;
        if !value.is_finite() {
            return Err(err(FileErrorKind::NotFinite {
                text: text.to_owned(),
            }));
        }
        Ok(value)
    }

    /// A count or an index, below `limit` when one is given.
    fn index(
        &mut self,
        field: &dyn Fn() -> String,
        limit: Option<(usize, &'static str)>,
    ) -> Result<usize, FileError> {
        let (line, text) = self.take(field)?;
        let err = |kind| FileError::new(self.name, line, Some(field()), kind);
        let value: usize = text.parse().map_err(|_| {
            err(FileErrorKind::OutOfRange {
                text: text.to_owned(),
                range: "a count or an index is an integer from 0",
            })
        })?;
        match limit {
            Some((n, range)) if value >= n => Err(err(FileErrorKind::OutOfRange {
                text: text.to_owned(),
                range,
            })),
            _ => Ok(value),
        }
    }
}

/// Reads a BAL file.
///
/// # Errors
/// A [`FileError`] naming the file, line and field: I/O, not text, empty, a field that is not
/// a (finite) number, an index outside the header's counts, the file ending early or
/// continuing after the last point.
pub fn read_bal(path: &Path) -> Result<BalProblem, FileError> {
    let bytes = std::fs::read(path).map_err(|e| FileError::io(path, "cannot read", e))?;
    parse_bal(&bytes, &path.display().to_string())
}

/// Parses the contents of a BAL file; `name` is the file name used in messages.
///
/// # Errors
/// As [`read_bal`].
pub fn parse_bal(bytes: &[u8], name: &str) -> Result<BalProblem, FileError> {
    let text = as_text(bytes, name)?;
    let mut t = Tokens::new(text, name);
    if t.remaining() == 0 {
        return Err(FileError::new(name, 0, None, FileErrorKind::Empty));
    }
    let num_cameras = t.index(&|| "num_cameras".into(), None)?;
    let num_points = t.index(&|| "num_points".into(), None)?;
    let num_observations = t.index(&|| "num_observations".into(), None)?;
    // The header is untrusted: reserve no more than the numbers the file can hold.
    let room = t.remaining();
    let mut problem = BalProblem {
        cameras: Vec::with_capacity(num_cameras.min(room / 9)),
        points: Vec::with_capacity(num_points.min(room / 3)),
        observations: Vec::with_capacity(num_observations.min(room / 4)),
    };
    for k in 0..num_observations {
        let camera = t.index(
            &|| format!("observation[{k}].camera"),
            Some((
                num_cameras,
                "the camera index must be below the header's num_cameras",
            )),
        )?;
        let point = t.index(
            &|| format!("observation[{k}].point"),
            Some((
                num_points,
                "the point index must be below the header's num_points",
            )),
        )?;
        let x = t.float(&|| format!("observation[{k}].x"))?;
        let y = t.float(&|| format!("observation[{k}].y"))?;
        problem.observations.push(BalObservation {
            camera,
            point,
            pixel: Vector2::new(x, y),
        });
    }
    for i in 0..num_cameras {
        let mut camera = SnavelyCamera::zeros();
        for (k, field) in CAMERA_FIELDS.iter().enumerate() {
            camera[k] = t.float(&|| format!("camera[{i}].{field}"))?;
        }
        problem.cameras.push(camera);
    }
    for j in 0..num_points {
        let mut point = Vector3::zeros();
        for (k, field) in POINT_FIELDS.iter().enumerate() {
            point[k] = t.float(&|| format!("point[{j}].{field}"))?;
        }
        problem.points.push(point);
    }
    if let Some(&(line, text)) = t.tokens.get(t.next) {
        return Err(FileError::new(
            name,
            line,
            None,
            FileErrorKind::Invalid {
                message: format!(
                    "unexpected `{text}` after the last point (the header declares \
                     {num_cameras} cameras, {num_points} points, {num_observations} observations)"
                ),
            },
        ));
    }
    Ok(problem)
}

/// Writes `problem` as a BAL file, atomically (a temporary file renamed over `path`). Numbers
/// are written with 17 significant digits, so reading the file back gives the same values.
///
/// # Errors
/// A [`FileError`] for I/O.
pub fn write_bal(problem: &BalProblem, path: &Path) -> Result<(), FileError> {
    write_atomically(path, |out| write_bal_to(problem, out))
}

/// Writes `problem` in the BAL format to `out`.
///
/// # Errors
/// The writer's I/O error.
pub fn write_bal_to(problem: &BalProblem, out: &mut dyn Write) -> std::io::Result<()> {
    writeln!(
        out,
        "{} {} {}",
        problem.cameras.len(),
        problem.points.len(),
        problem.observations.len()
    )?;
    for o in &problem.observations {
        writeln!(
            out,
            "{} {} {:.16e} {:.16e}",
            o.camera, o.point, o.pixel.x, o.pixel.y
        )?;
    }
    for c in &problem.cameras {
        for v in c.iter() {
            writeln!(out, "{v:.16e}")?;
        }
    }
    for p in &problem.points {
        for v in p.iter() {
            writeln!(out, "{v:.16e}")?;
        }
    }
    Ok(())
}
