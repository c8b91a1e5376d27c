//! The calibration data set format: raw sensor streams, the initial calibration guesses and
//! the minimum covariances, and optionally the ground truth, in one directory.
//!
//! ```text
//! DIR/dataset.json      the header: time step, sensors, initial guesses, Σ_min, truth
//! DIR/<sensor>.csv      one stream per sensor, a header line naming the columns
//! DIR/groundtruth.csv   optional: pose,t,x,y,theta (2D) or pose,t,x,y,z,qx,qy,qz,qw (3D)
//! ```
//!
//! Poses are numbered 0..`poses`, pose k at time k·`dt`. A sensor's `kind` names one of the
//! registered [sensor models](super::model::SensorModel) ([`BUILT_IN`](super::models::BUILT_IN)),
//! which fixes its columns and parameters. The streams, by sensor kind:
//!
//! | kind | columns | what |
//! | --- | --- | --- |
//! | `wheel-encoders` | step,dphi_left,dphi_right | wheel angle increments \[rad\] from pose `step` to `step`+1 |
//! | `scan-odometry` | from,to,dx,dy,dtheta | the sensor frame's motion from pose `from` to `to` (odometry or loop closure) |
//! | `absolute-position` | pose,x,y (2D) or pose,x,y,z (3D) | an antenna's position \[m\] at pose `pose` |
//! | `gyroscope` | step,wx,wy,wz | mean turn rate [rad/s] from pose `step` to `step`+1 |
//! | `accelerometer` | pose,fx,fy,fz | specific force [m/s²] in the body frame at pose `pose` (1..poses−1) |
//! | `odometer` | step,v,omega | body forward velocity [m/s] and turn rate [rad/s], averaged over the step from pose `step` to `step`+1 (2D) |
//! | `landmark-range-bearing` | pose,lx,ly,range,bearing | a known landmark's position \[m\] (world frame), its measured range \[m\] and bearing \[rad\] from pose `pose` (2D) |
//!
//! Each sensor's calibration parameters have fixed names (see [`SensorKind::parameters`]; a
//! `landmark-range-bearing` sensor has none, so it can neither borrow a calibration nor drift);
//! the header gives their initial guesses, the nominal noise σ of the sensor's residual (used
//! when covariances are not estimated) and the minimum σ (Σ_min, the lower bound when they
//! are). A sensor may borrow another's calibration (`calibration_of`: loop closures seen by
//! the scan sensor share its extrinsic), and a parameter set may drift (`random_walk`).
//!
//! Every error names the file, the 1-based line and the field; writing goes through
//! temporary files renamed into place.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::model::SensorModel;
use super::models;
use crate::io::{FileError, FileErrorKind, write_atomically};

/// The `format` value of a header.
pub const FORMAT: &str = "sextant-calibration/1";

/// What a sensor measures, which fixes its stream's columns and its calibration parameters:
/// a handle on its [`SensorModel`], written in a header by the model's name.
#[derive(Clone, Copy)]
pub struct SensorKind(&'static dyn SensorModel);

// The built-in kinds by their former enum names, so that code naming them keeps compiling; a
// new sensor needs none of these (`SensorKind::new(&MyModel)` is its kind).
#[allow(non_upper_case_globals)]
impl SensorKind {
    /// Differential-drive wheel encoders.
    pub const WheelEncoders: Self = Self(&models::WheelEncoderModel);
    /// Scan (LiDAR or visual) odometry of a sensor mounted off-centre.
    pub const ScanOdometry: Self = Self(&models::ScanOdometryModel);
    /// Absolute positions (GNSS-like) of an antenna at a lever arm.
    pub const AbsolutePosition: Self = Self(&models::AbsolutePositionModel);
    /// A 3-axis gyroscope.
    pub const Gyroscope: Self = Self(&models::GyroscopeModel);
    /// A 3-axis accelerometer.
    pub const Accelerometer: Self = Self(&models::AccelerometerModel);
    /// A velocity odometer (commanded or measured v, ω) with a velocity scale and a turn-rate
    /// bias as calibration.
    pub const Odometer: Self = Self(&models::OdometerModel);
    /// Range and bearing to landmarks whose positions are known; no calibration.
    pub const LandmarkRangeBearing: Self = Self(&models::LandmarkModel);
}

impl SensorKind {
    /// The kind of `model`.
    pub const fn new(model: &'static dyn SensorModel) -> Self {
        Self(model)
    }

    /// Its model.
    pub fn model(self) -> &'static dyn SensorModel {
        self.0
    }

    /// Its name in a header (`wheel-encoders`, …).
    pub fn name(self) -> &'static str {
        self.0.name()
    }

    /// The calibration parameters' names, in the order of the calibration variable.
    pub fn parameters(self, three_d: bool) -> &'static [&'static str] {
        self.0.parameters(three_d)
    }

    /// The stream's columns.
    pub fn columns(self, three_d: bool) -> &'static [&'static str] {
        self.0.columns(three_d)
    }

    /// How many leading columns are pose indices.
    pub fn index_columns(self) -> usize {
        self.0.index_columns()
    }

    /// The dimension of the sensor's residual.
    pub fn residual_dim(self, three_d: bool) -> usize {
        self.0.residual_dim(three_d)
    }
}

impl PartialEq for SensorKind {
    fn eq(&self, other: &Self) -> bool {
        self.name() == other.name()
    }
}

impl Eq for SensorKind {}

impl std::fmt::Debug for SensorKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0.label())
    }
}

impl Serialize for SensorKind {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(self.name())
    }
}

impl<'de> Deserialize<'de> for SensorKind {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let name = String::deserialize(d)?;
        models::find(&name).ok_or_else(|| {
            let known: Vec<String> = models::BUILT_IN
                .iter()
                .map(|k| format!("`{}`", k.name()))
                .collect();
            serde::de::Error::custom(format!(
                "unknown variant `{name}`, expected one of {}",
                known.join(", ")
            ))
        })
    }
}

/// A calibration parameter set that drifts: one copy per segment of `segment` seconds,
/// successive copies tied by a random walk of `sigma` per √s.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct RandomWalk {
    /// The random walk's standard deviation per √second, in each parameter's unit.
    pub sigma: f64,
    /// The segment length \[s\].
    pub segment: f64,
}

/// One sensor of a data set.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SensorSpec {
    /// Its name (unique), which is also its stream's file stem.
    pub name: String,
    /// What it measures.
    pub kind: SensorKind,
    /// The nominal σ of each residual component (what `plain` and `calib` weight with).
    pub sigma: Vec<f64>,
    /// The minimum σ of each component: Σ_min when covariances are estimated.
    pub min_sigma: Vec<f64>,
    /// Initial guesses of its calibration parameters by name: all of them for a sensor with
    /// its own calibration (`gyro_scale` is s in the factor 1 + s, nominally 0).
    #[serde(default)]
    pub calibration: BTreeMap<String, f64>,
    /// Use the calibration variable of this other sensor instead of its own.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub calibration_of: Option<String>,
    /// Time-varying calibration.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub random_walk: Option<RandomWalk>,
}

impl SensorSpec {
    /// The initial guess of parameter `name` (0 when the header has none, which a checked
    /// header only allows for a sensor that borrows another's calibration).
    pub fn initial(&self, name: &str) -> f64 {
        self.calibration.get(name).copied().unwrap_or(0.0)
    }
}

/// The header, `dataset.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Header {
    /// [`FORMAT`].
    pub format: String,
    /// What generated it (a simulator scenario, or the name of a real run).
    pub scenario: String,
    /// Whether poses are in SE(3).
    pub three_d: bool,
    /// The time between poses \[s\].
    pub dt: f64,
    /// How many poses.
    pub poses: usize,
    /// The sensors.
    pub sensors: Vec<SensorSpec>,
    /// The calibration the data was generated with, if known, by parameter name (a drifting
    /// parameter's value at the start).
    #[serde(default)]
    pub true_calibration: BTreeMap<String, f64>,
    /// Drift rates of true parameters [unit/s], if any.
    #[serde(default)]
    pub true_drift: BTreeMap<String, f64>,
    /// Rows known to be false (simulated outliers), by sensor name: 0-based row indices.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub outliers: BTreeMap<String, Vec<usize>>,
}

/// One row of a stream: its pose indices and its values.
#[derive(Clone, Debug)]
pub struct Row {
    /// The pose indices (one, or two for scan odometry).
    pub poses: Vec<usize>,
    /// The measured values, in the columns' order.
    pub values: Vec<f64>,
    /// Its 1-based line in the file (0 when built in code; not compared).
    pub line: usize,
}

/// A ground-truth pose: (x, y, θ) in 2D, (x, y, z, qx, qy, qz, qw) in 3D.
#[derive(Clone, Debug, PartialEq)]
pub struct TruthRow {
    /// The pose index.
    pub pose: usize,
    /// Its time \[s\].
    pub t: f64,
    /// The pose's coordinates.
    pub values: Vec<f64>,
}

/// A whole data set.
#[derive(Clone, Debug, PartialEq)]
pub struct Dataset {
    /// The header.
    pub header: Header,
    /// The streams, in the order of `header.sensors`.
    pub streams: Vec<Vec<Row>>,
    /// The ground truth, if any.
    pub ground_truth: Option<Vec<TruthRow>>,
}

/// An [`FileErrorKind::Invalid`] error at `path`'s line `line` (0: the whole file), field
/// `field`.
pub(crate) fn invalid(path: &Path, line: usize, field: Option<&str>, message: String) -> FileError {
    FileError::new(
        &path.display().to_string(),
        line,
        field.map(str::to_owned),
        FileErrorKind::Invalid { message },
    )
}

fn truth_columns(three_d: bool) -> &'static [&'static str] {
    if three_d {
        &["pose", "t", "x", "y", "z", "qx", "qy", "qz", "qw"]
    } else {
        &["pose", "t", "x", "y", "theta"]
    }
}

/// Checks the header's own consistency (names, lengths, values).
fn check_header(h: &Header, path: &Path) -> Result<(), FileError> {
    let bad = |field: &str, message: String| Err(invalid(path, 0, Some(field), message));
    if h.format != FORMAT {
        return bad("format", format!("`{}` is not `{FORMAT}`", h.format));
    }
    if !(h.dt.is_finite() && h.dt > 0.0) {
        return bad("dt", format!("{} is not a positive time step", h.dt));
    }
    if h.poses < 2 {
        return bad("poses", format!("{} poses: at least 2 are needed", h.poses));
    }
    let mut names = std::collections::BTreeSet::new();
    for (i, s) in h.sensors.iter().enumerate() {
        let plain = |c: char| c.is_ascii_alphanumeric() || c == '_' || c == '-';
        if s.name.is_empty() || !s.name.chars().all(plain) {
            return bad(
                &at(i, "name"),
                format!("`{}` is not a plain file stem", s.name),
            );
        }
        if !names.insert(s.name.clone()) {
            return bad(&at(i, "name"), format!("`{}` names two sensors", s.name));
        }
        check_sensor(s, h.three_d).map_err(|(f, m)| invalid(path, 0, Some(&at(i, f)), m))?;
    }
    for (i, s) in h.sensors.iter().enumerate() {
        if let Some(other) = &s.calibration_of {
            match h.sensors.iter().find(|o| &o.name == other) {
                Some(o) if o.kind == s.kind && o.calibration_of.is_none() => {}
                _ => {
                    return bad(
                        &at(i, "calibration_of"),
                        format!("`{other}` is no sensor of the same kind with its own calibration"),
                    );
                }
            }
        }
    }
    Ok(())
}

/// The header field `f` of sensor `i`.
fn at(i: usize, f: &str) -> String {
    format!("sensors[{i}].{f}")
}

/// Checks one sensor's fields but its name; on failure, the field and what is wrong with it.
fn check_sensor(s: &SensorSpec, three_d: bool) -> Result<(), (&'static str, String)> {
    let dim = s.kind.residual_dim(three_d);
    for (field, v) in [("sigma", &s.sigma), ("min_sigma", &s.min_sigma)] {
        if v.len() != dim {
            let message = format!("{} values; a {:?} residual has {dim}", v.len(), s.kind);
            return Err((field, message));
        }
        if let Some(x) = v.iter().find(|x| !(x.is_finite() && **x > 0.0)) {
            return Err((field, format!("{x} is not a positive σ")));
        }
    }
    let params = s.kind.parameters(three_d);
    for (name, value) in &s.calibration {
        if !params.contains(&name.as_str()) {
            let message = format!("`{name}` is not a parameter of {:?} ({params:?})", s.kind);
            return Err(("calibration", message));
        }
        if !value.is_finite() {
            return Err(("calibration", format!("{name} = {value} is not finite")));
        }
    }
    if s.calibration_of.is_none()
        && let Some(missing) = params.iter().find(|p| !s.calibration.contains_key(**p))
    {
        let message = format!("no initial guess of `{missing}` (the parameters are {params:?})");
        return Err(("calibration", message));
    }
    if let Some(w) = &s.random_walk
        && !(w.sigma.is_finite() && w.sigma > 0.0 && w.segment.is_finite() && w.segment > 0.0)
    {
        return Err(("random_walk", "sigma and segment must be positive".into()));
    }
    // A sensor without parameters has no calibration variable to share or to copy per
    // segment; accepting either would silently mean nothing.
    if params.is_empty() && s.random_walk.is_some() {
        let message = format!("{:?} has no calibration to drift", s.kind);
        return Err(("random_walk", message));
    }
    if params.is_empty() && s.calibration_of.is_some() {
        let message = format!("{:?} has no calibration to borrow", s.kind);
        return Err(("calibration_of", message));
    }
    Ok(())
}

/// Reads a CSV stream with the columns `columns`, of which the first `indices` are pose
/// indices below `poses`.
fn read_csv(
    path: &Path,
    columns: &[&str],
    indices: usize,
    poses: usize,
) -> Result<Vec<Row>, FileError> {
    let text = std::fs::read_to_string(path).map_err(|e| FileError::io(path, "cannot read", e))?;
    let name = path.display().to_string();
    let mut lines = text.lines().enumerate();
    let header = loop {
        match lines.next() {
            Some((_, l)) if l.trim().is_empty() || l.starts_with('#') => continue,
            Some((i, l)) => break (i + 1, l),
            None => return Err(FileError::new(&name, 0, None, FileErrorKind::Empty)),
        }
    };
    let found: Vec<&str> = header.1.split(',').map(str::trim).collect();
    if found != columns {
        return Err(invalid(
            path,
            header.0,
            None,
            format!(
                "the header is `{}`, it must be `{}`",
                header.1,
                columns.join(",")
            ),
        ));
    }
    let mut rows = Vec::new();
    for (i, l) in lines {
        let line = i + 1;
        if l.trim().is_empty() || l.starts_with('#') {
            continue;
        }
        let fields: Vec<&str> = l.split(',').map(str::trim).collect();
        if fields.len() != columns.len() {
            return Err(FileError::new(
                &name,
                line,
                columns.get(fields.len()).map(|c| (*c).to_owned()),
                FileErrorKind::MissingField {
                    tag: "the row".into(),
                    found: fields.len(),
                    expected: columns.len(),
                },
            ));
        }
        let mut row = Row {
            poses: Vec::with_capacity(indices),
            values: Vec::with_capacity(columns.len() - indices),
            line,
        };
        for (k, (f, c)) in fields.iter().zip(columns).enumerate() {
            let field = Some((*c).to_owned());
            if k < indices {
                match f.parse::<usize>() {
                    Ok(p) if p < poses => row.poses.push(p),
                    _ => {
                        return Err(invalid(
                            path,
                            line,
                            Some(c),
                            format!("`{f}` is not a pose index below {poses}"),
                        ));
                    }
                }
            } else {
                let v: f64 = f.parse().map_err(|_| {
                    FileError::new(
                        &name,
                        line,
                        field.clone(),
                        FileErrorKind::NotANumber {
                            text: (*f).to_owned(),
                        },
                    )
                })?;
                if !v.is_finite() {
                    return Err(FileError::new(
                        &name,
                        line,
                        field,
                        FileErrorKind::NotFinite {
                            text: (*f).to_owned(),
                        },
                    ));
                }
                row.values.push(v);
            }
        }
        rows.push(row);
    }
    Ok(rows)
}

/// The header's path in `dir`.
pub fn header_path(dir: &Path) -> PathBuf {
    dir.join("dataset.json")
}

/// The stream file of `sensor` in `dir`.
pub fn stream_path(dir: &Path, sensor: &SensorSpec) -> PathBuf {
    dir.join(format!("{}.csv", sensor.name))
}

/// The ground truth's path in `dir`.
pub fn truth_path(dir: &Path) -> PathBuf {
    dir.join("groundtruth.csv")
}

/// Reads the data set in `dir`.
pub fn read_dataset(dir: &Path) -> Result<Dataset, FileError> {
    let hp = header_path(dir);
    let text = std::fs::read_to_string(&hp).map_err(|e| FileError::io(&hp, "cannot read", e))?;
    let header: Header = serde_json::from_str(&text)
        .map_err(|e| invalid(&hp, e.line(), None, format!("not a data set header: {e}")))?;
    check_header(&header, &hp)?;
    let mut streams = Vec::with_capacity(header.sensors.len());
    for s in &header.sensors {
        let rows = read_csv(
            &stream_path(dir, s),
            s.kind.columns(header.three_d),
            s.kind.index_columns(),
            header.poses,
        )?;
        streams.push(rows);
    }
    let tp = truth_path(dir);
    let ground_truth = if tp.exists() {
        let rows = read_csv(&tp, truth_columns(header.three_d), 1, header.poses)?;
        Some(
            rows.into_iter()
                .map(|r| TruthRow {
                    pose: r.poses[0],
                    t: r.values[0],
                    values: r.values[1..].to_vec(),
                })
                .collect(),
        )
    } else {
        None
    };
    Ok(Dataset {
        header,
        streams,
        ground_truth,
    })
}

/// Writes `data` into `dir` (created if missing), every file atomically.
pub fn write_dataset(data: &Dataset, dir: &Path) -> Result<(), FileError> {
    std::fs::create_dir_all(dir).map_err(|e| FileError::io(dir, "cannot create", e))?;
    let hp = header_path(dir);
    check_header(&data.header, &hp)?;
    if data.streams.len() != data.header.sensors.len() {
        return Err(invalid(
            &hp,
            0,
            Some("sensors"),
            format!(
                "{} sensors but {} streams",
                data.header.sensors.len(),
                data.streams.len()
            ),
        ));
    }
    let json = serde_json::to_string_pretty(&data.header)
        .map_err(|e| invalid(&hp, 0, None, e.to_string()))?;
    write_atomically(&hp, |w: &mut dyn Write| writeln!(w, "{json}"))?;
    for (s, rows) in data.header.sensors.iter().zip(&data.streams) {
        write_csv(
            &stream_path(dir, s),
            s.kind.columns(data.header.three_d),
            rows,
        )?;
    }
    if let Some(truth) = &data.ground_truth {
        let rows: Vec<Row> = truth
            .iter()
            .map(|t| Row {
                poses: vec![t.pose],
                values: std::iter::once(t.t)
                    .chain(t.values.iter().copied())
                    .collect(),
                line: 0,
            })
            .collect();
        write_csv(&truth_path(dir), truth_columns(data.header.three_d), &rows)?;
    }
    Ok(())
}

fn write_csv(path: &Path, columns: &[&str], rows: &[Row]) -> Result<(), FileError> {
    write_atomically(path, |w: &mut dyn Write| {
        writeln!(w, "{}", columns.join(","))?;
        for r in rows {
            let mut first = true;
            for p in &r.poses {
                if !first {
                    w.write_all(b",")?;
                }
                write!(w, "{p}")?;
                first = false;
            }
            for v in &r.values {
                // `{:?}` prints the shortest text that reads back as the same f64.
                write!(w, ",{v:?}")?;
            }
            w.write_all(b"\n")?;
        }
        Ok(())
    })
}

impl PartialEq for Row {
    fn eq(&self, other: &Self) -> bool {
        self.poses == other.poses && self.values == other.values
    }
}
