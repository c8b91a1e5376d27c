//! Converters from real robots' raw logs to calibration data sets ([`Dataset`]).
//!
//! # OptiOdom (differential drive, wheel-encoder ticks, motion capture)
//!
//! [`optiodom`] reads one run of an OptiOdom directory (Sousa et al., "OptiOdom: a generic
//! approach for odometry calibration of wheeled mobile robots", JIRS 105, 2022), e.g.
//! `calibration/optiodom/diff_square_231220200045/`:
//!
//! | file | columns | used for |
//! | --- | --- | --- |
//! | `<id>_metadata.csv` | `key,value[,value]` lines: `ngear`, `encRes`, `Li`, `Di` (L, R), `N` | tick conversion, initial guesses, the number of runs |
//! | `<id>_run-NN_odo.csv` | `t,ticks_left,ticks_right` (UTF-8 BOM on line 1), 20 Hz | the wheel increments |
//! | `<id>_run-NN.csv` | `t,x,y,theta,ticks_right,ticks_left`, 20 Hz, the authors' synchronised file | the ground truth |
//!
//! - **Ticks to wheel angles.** `encRes` is the encoder resolution in ticks per *motor*
//!   revolution (64) and `ngear` the gearbox ratio, motor revolutions per wheel revolution
//!   (43.7), so one tick turns the wheel by 2π / (encRes · ngear) = 2π / 2796.8 = 2.247 mrad,
//!   and Δφ = ticks · 2π / (encRes · ngear) \[rad\]. With the nominal radius (`Di` / 2 = 0.042 m)
//!   a tick is 9.44e-5 m of travel, the value the data set's README checks against the lap
//!   length. The numbers are read from the metadata file, not hard-coded.
//! - **Which ticks belong to which step.** The raw file logs the ticks counted in each 50 ms
//!   control cycle; the ticks on row i are taken as the motion from sample i − 1 to sample i
//!   (row 0's, before the first pose, are dropped). Matching the per-step heading changes
//!   and distances against the ground truth's supports this to within a sample: this
//!   association fits best on run 2 and within 3 % of the best (the ticks one sample later)
//!   on run 1.
//! - **The column-order quirk.** The synchronised file's columns 5 and 6 are the raw file's
//!   right and left ticks, in that order (swapped with respect to `_odo.csv`). The ticks are
//!   taken from the raw file and every row is checked against the synchronised file's swapped
//!   columns; a mismatch is an error naming both lines, so the two files cannot silently
//!   disagree on which wheel is which.
//! - **Ground truth.** The raw Motive export (`_opti.csv`, 100 Hz, Y up) is of the marker
//!   rigid body; turning it into the robot-centre pose needs the static takes
//!   (`*_robot-center.csv`), which are not in the copy. The authors' synchronised file has
//!   the robot's pose already (presumably from those takes; the lever arm that
//!   `calibration_real` estimates between it and the wheel model's axle centre is a few mm at
//!   most), resampled at the encoder samples and expressed in the frame of the first pose
//!   (its first row is (0, 0, 0)), so that is what is read: pose 0 of the data set
//!   *is* the origin of the ground truth, which matches the solver's dead reckoning (the first
//!   pose at the origin). The ATE is taken after an SE(2) alignment anyway. θ is unwrapped in
//!   the file (it ends near ±2π); SE(2) does not care.
//! - **Poses.** One per native sample (dt = 0.05 s), or one every k samples when `dt` is k
//!   times the native step, the ticks summed over the k samples.
//! - **Initial guesses** r_left = `Di`\[L\] / 2, r_right = `Di`\[R\] / 2, baseline = `Li`
//!   (0.042, 0.042, 0.2 m).
//! - **Noise.** The nominal σ of the wheel residual (forward, lateral, heading) per 50 ms step
//!   is [`OPTIODOM_SIGMA`] = (0.5 mm, 0.5 mm, 2 mrad): about five ticks of travel and four
//!   ticks of wheel difference, an allowance for slip and backlash on a robot that moves about
//!   5 mm per step. It grows with √k for longer steps. Σ_min is [`OPTIODOM_MIN_SIGMA`] =
//!   (0.1 mm, 0.1 mm, 0.5 mrad), the tick quantisation (one tick is 0.094 mm of travel and
//!   0.47 mrad of heading with the nominal geometry), which does not shrink or grow with the
//!   step.
//!
//! Wheel encoders alone do not observe their own calibration: any (r_l, r_r, b) has a
//! trajectory (its dead reckoning) that meets every wheel residual exactly.
//! [`with_truth_positions`] adds a few ground-truth positions as an absolute-position sensor,
//! the experiment that shows what a little exteroception makes observable.
//!
//! # MRCLAM (velocity odometry, range-bearing to landmarks, Vicon)
//!
//! [`mrclam`] reads one robot of a UTIAS MRCLAM data set directory (Leung et al., IJRR 30(8),
//! 2011), e.g. `calibration/mrclam/MRCLAM_Dataset6/`. Every file is whitespace-separated text
//! with `#` comment lines; times are Unix seconds:
//!
//! | file | columns |
//! | --- | --- |
//! | `Barcodes.dat` | subject barcode |
//! | `Landmark_Groundtruth.dat` | subject x y σx σy |
//! | `RobotN_Odometry.dat` | t v ω (commanded forward velocity [m/s] and turn rate [rad/s], ~70 Hz) |
//! | `RobotN_Groundtruth.dat` | t x y θ (Vicon, ~65 Hz) |
//! | `RobotN_Measurement.dat` | t barcode range bearing |
//!
//! - **Window.** From the later of the first odometry and the first ground-truth sample to the
//!   earlier of the last ones (odometry is not extrapolated, the ground truth not either),
//!   optionally cut to `max_seconds`. Pose k is at t₀ + k·dt.
//! - **Odometry.** Each record is a command, held until the next record (zero-order hold; the
//!   logs have pauses of up to ~1 s, over which the last command is held). The `odometer` row
//!   of step k is the average of v and ω over [t_k, t_k + dt], the exact integral of the held
//!   commands divided by dt.
//! - **Measurements.** The second column is a barcode, mapped to a subject with
//!   `Barcodes.dat`; subjects 1–5 are robots and are skipped (they are not landmarks with a
//!   known position), as are barcodes that `Barcodes.dat` does not list and subjects without
//!   a landmark ground truth. Each measurement goes to the pose nearest in time (at most
//!   dt/2 away; 0.05 s at dt = 0.1 s, a bearing error of up to 0.02 rad at the usual
//!   highest turn command, 0.41 rad/s, which the nominal bearing σ allows for). The skipped
//!   counts are listed in the header's `scenario`.
//! - **Frame.** The ground truth at t₀ is taken as the origin: the ground truth and the
//!   landmarks are expressed in the frame of the robot's first pose, so that the solver's dead
//!   reckoning (which starts at the origin, and holds pose 0 there when no absolute position
//!   anchors the problem) is consistent with the landmarks. This uses the ground truth for the
//!   initial pose only, as is usual with MRCLAM.
//! - **Ground truth** at pose times is interpolated linearly between the two Vicon samples
//!   around it (the heading along the shorter arc); a pose whose samples are more than
//!   [`MRCLAM_MAX_TRUTH_GAP`] apart has none.
//! - **Initial guesses** velocity_scale 1, yaw_rate_bias 0.
//! - **Noise.** Odometer σ per 0.1 s step [`MRCLAM_ODOMETER_SIGMA`] = (3 mm, 2 mm, 10 mrad),
//!   scaled by √(dt / 0.1 s), about the per-step spread of the commands against the Vicon
//!   steps on robots 1 and 2 of data set 6 (2 mm, 1 mm, 10–14 mrad).
//!   Landmarks [`MRCLAM_LANDMARK_SIGMA`] = (0.15 m, 0.03 rad), about the spread of the
//!   measurements against the ground truth (range 0.12–0.19 m, bearing 0.012–0.02 rad); data
//!   set 6 has no gross outliers on these two robots (the largest errors are 0.7 m and
//!   0.1 rad), so no robust kernel is needed.
//!
//! Every error names the file, the 1-based line and the field.

use std::collections::BTreeMap;
use std::f64::consts::PI;
use std::path::{Path, PathBuf};

use crate::SlamError;
use crate::calib::dataset::{
    Dataset, FORMAT, Header, Row, SensorKind, SensorSpec, TruthRow, invalid,
};
use crate::io::{FileError, FileErrorKind};

/// The nominal σ of the OptiOdom wheel residual (forward \[m\], lateral \[m\], heading \[rad\]) per
/// 50 ms step (see the [module docs](self)).
pub const OPTIODOM_SIGMA: [f64; 3] = [5e-4, 5e-4, 2e-3];

/// Σ_min's σ of the OptiOdom wheel residual: the tick quantisation.
pub const OPTIODOM_MIN_SIGMA: [f64; 3] = [1e-4, 1e-4, 5e-4];

/// The nominal σ of the MRCLAM odometer residual (forward \[m\], lateral \[m\], heading \[rad\]) per
/// 0.1 s step; scaled by √(dt / 0.1 s).
pub const MRCLAM_ODOMETER_SIGMA: [f64; 3] = [3e-3, 2e-3, 1e-2];

/// Σ_min's σ of the MRCLAM odometer residual per 0.1 s step; scaled like the nominal one.
pub const MRCLAM_ODOMETER_MIN_SIGMA: [f64; 3] = [5e-4, 5e-4, 2e-3];

/// The nominal σ of an MRCLAM range-bearing residual (range \[m\], bearing \[rad\]).
pub const MRCLAM_LANDMARK_SIGMA: [f64; 2] = [0.15, 0.03];

/// Σ_min's σ of an MRCLAM range-bearing residual.
pub const MRCLAM_LANDMARK_MIN_SIGMA: [f64; 2] = [0.02, 0.005];

/// The longest interval between two Vicon samples over which the MRCLAM ground truth is
/// interpolated \[s\] (the data set's longest dropout is about 0.33 s).
pub const MRCLAM_MAX_TRUTH_GAP: f64 = 1.0;

// ---------------------------------------------------------------------------------------------
// Reading text files field by field

fn bad_argument(message: String) -> SlamError {
    SlamError::Core(sextant_core::Error::InvalidOption(message))
}

/// A file's text without a UTF-8 byte-order mark.
fn read_text(path: &Path) -> Result<String, FileError> {
    let text = std::fs::read_to_string(path).map_err(|e| FileError::io(path, "cannot read", e))?;
    Ok(match text.strip_prefix('\u{feff}') {
        Some(rest) => rest.to_owned(),
        None => text,
    })
}

/// How a file separates its fields.
#[derive(Clone, Copy)]
enum Separator {
    Comma,
    Whitespace,
}

/// One record: its 1-based line and its fields, checked to be exactly `names.len()`.
struct Record<'t> {
    line: usize,
    fields: Vec<&'t str>,
}

/// The records of `text`, skipping blank lines and `#` comments, each with exactly one field
/// per name in `names` (what `tag` calls the record, for messages).
fn records<'t>(
    path: &Path,
    text: &'t str,
    sep: Separator,
    names: &[&str],
    tag: &str,
) -> Result<Vec<Record<'t>>, FileError> {
    let mut out = Vec::new();
    for (i, l) in text.lines().enumerate() {
        let line = i + 1;
        let l = l.trim();
        if l.is_empty() || l.starts_with('#') {
            continue;
        }
        let fields: Vec<&str> = match sep {
            Separator::Comma => l.split(',').map(str::trim).collect(),
            Separator::Whitespace => l.split_whitespace().collect(),
        };
        if fields.len() < names.len() {
            return Err(FileError::new(
                &path.display().to_string(),
                line,
                names.get(fields.len()).map(|n| (*n).to_owned()),
                FileErrorKind::MissingField {
                    tag: tag.to_owned(),
                    found: fields.len(),
                    expected: names.len(),
                },
            ));
        }
        if fields.len() > names.len() {
            return Err(invalid(
                path,
                line,
                None,
                format!(
                    "{} fields; {tag} has {} ({})",
                    fields.len(),
                    names.len(),
                    names.join(", ")
                ),
            ));
        }
        out.push(Record { line, fields });
    }
    if out.is_empty() {
        return Err(FileError::whole(path, FileErrorKind::Empty));
    }
    Ok(out)
}

/// Field `k` (named `names[k]`) of `r` as a finite number.
fn number(path: &Path, r: &Record<'_>, names: &[&str], k: usize) -> Result<f64, FileError> {
    let text = r.fields[k];
    let field = Some(names[k].to_owned());
    let name = path.display().to_string();
    let v: f64 = text.parse().map_err(|_| {
        FileError::new(
            &name,
            r.line,
            field.clone(),
            FileErrorKind::NotANumber {
                text: text.to_owned(),
            },
        )
    })?;
    if !v.is_finite() {
        return Err(FileError::new(
            &name,
            r.line,
            field,
            FileErrorKind::NotFinite {
                text: text.to_owned(),
            },
        ));
    }
    Ok(v)
}

/// Field `k` of `r` as an integer (a tick count, a subject, a barcode).
fn integer(path: &Path, r: &Record<'_>, names: &[&str], k: usize) -> Result<i64, FileError> {
    r.fields[k].parse().map_err(|_| {
        invalid(
            path,
            r.line,
            Some(names[k]),
            format!("`{}` is not an integer", r.fields[k]),
        )
    })
}

/// Checks that the times (column 0, named `t`) of consecutive records do not go back.
fn check_times(path: &Path, times: &[(usize, f64)]) -> Result<(), FileError> {
    for w in times.windows(2) {
        if w[1].1 < w[0].1 {
            return Err(invalid(
                path,
                w[1].0,
                Some("t"),
                format!(
                    "{} is before the previous record's {} (line {}): the file must be in time order",
                    w[1].1, w[0].1, w[0].0
                ),
            ));
        }
    }
    Ok(())
}

/// The angle `a` wrapped to [−π, π).
fn wrap(a: f64) -> f64 {
    (a + PI).rem_euclid(2.0 * PI) - PI
}

fn header(scenario: String, dt: f64, poses: usize, sensors: Vec<SensorSpec>) -> Header {
    Header {
        format: FORMAT.to_owned(),
        scenario,
        three_d: false,
        dt,
        poses,
        sensors,
        true_calibration: BTreeMap::new(),
        true_drift: BTreeMap::new(),
        outliers: BTreeMap::new(),
    }
}

fn calibration(pairs: &[(&str, f64)]) -> BTreeMap<String, f64> {
    pairs.iter().map(|(k, v)| ((*k).to_owned(), *v)).collect()
}

// ---------------------------------------------------------------------------------------------
// OptiOdom

/// The nominal geometry and the encoders of an OptiOdom data set, from `<id>_metadata.csv`.
#[derive(Clone, Debug, PartialEq)]
pub struct OptiodomMetadata {
    /// The data set id, the file names' prefix (`231220200045`).
    pub id: String,
    /// `ngear`: motor revolutions per wheel revolution.
    pub gear_ratio: f64,
    /// `encRes`: encoder ticks per motor revolution.
    pub ticks_per_revolution: f64,
    /// `Li`: the nominal wheelbase \[m\].
    pub wheelbase: f64,
    /// `Di`: the nominal wheel diameters (left, right) \[m\].
    pub wheel_diameters: [f64; 2],
    /// `N`: the number of runs.
    pub runs: usize,
}

impl OptiodomMetadata {
    /// The wheel's turn per encoder tick, 2π / (`encRes` · `ngear`) \[rad\].
    pub fn radians_per_tick(&self) -> f64 {
        2.0 * PI / (self.ticks_per_revolution * self.gear_ratio)
    }

    /// The path of run `run`'s synchronised file, `<id>_run-NN.csv`, in `dir`.
    pub fn run_path(&self, dir: &Path, run: usize) -> PathBuf {
        dir.join(format!("{}_run-{run:02}.csv", self.id))
    }

    /// The path of run `run`'s raw encoder file, `<id>_run-NN_odo.csv`, in `dir`.
    pub fn odo_path(&self, dir: &Path, run: usize) -> PathBuf {
        dir.join(format!("{}_run-{run:02}_odo.csv", self.id))
    }
}

/// The id of the one `<id>_metadata.csv` in `dir`.
fn metadata_id(dir: &Path) -> Result<String, SlamError> {
    let entries = std::fs::read_dir(dir).map_err(|e| FileError::io(dir, "cannot list", e))?;
    let mut found = Vec::new();
    for e in entries {
        let e = e.map_err(|e| FileError::io(dir, "cannot list", e))?;
        let name = e.file_name().to_string_lossy().into_owned();
        if let Some(id) = name.strip_suffix("_metadata.csv") {
            found.push(id.to_owned());
        }
    }
    found.sort();
    match found.as_slice() {
        [one] => Ok(one.clone()),
        _ => Err(invalid(
            dir,
            0,
            None,
            format!(
                "{} files named `<id>_metadata.csv` ({found:?}): an OptiOdom directory has one",
                found.len()
            ),
        )
        .into()),
    }
}

/// The `k`-th value of the metadata line `key` (lines by key: their line number and values),
/// which must be a positive number.
fn metadata_value(
    path: &Path,
    values: &BTreeMap<&str, (usize, Vec<&str>)>,
    key: &str,
    k: usize,
) -> Result<f64, FileError> {
    let (line, fields) = values
        .get(key)
        .ok_or_else(|| invalid(path, 0, Some(key), format!("no `{key}` line")))?;
    let field = if k == 0 {
        key.to_owned()
    } else {
        format!("{key}[{k}]")
    };
    let text = fields.get(k).ok_or_else(|| {
        invalid(
            path,
            *line,
            Some(&field),
            format!(
                "`{key}` has {} values, at least {} are needed",
                fields.len(),
                k + 1
            ),
        )
    })?;
    match text.parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 => Ok(v),
        Ok(_) => Err(invalid(
            path,
            *line,
            Some(&field),
            format!("`{text}` is not positive"),
        )),
        Err(_) => Err(FileError::new(
            &path.display().to_string(),
            *line,
            Some(field),
            FileErrorKind::NotANumber {
                text: (*text).to_owned(),
            },
        )),
    }
}

/// Reads the metadata of the OptiOdom data set in `dir` (the one `*_metadata.csv` there).
///
/// # Errors
/// A [`FileError`] when the directory cannot be listed, holds no or several metadata files, or
/// the file lacks `ngear`, `encRes`, `Li`, `Di` or `N`, or has a value that is not a positive
/// number (an integer for `N`).
pub fn optiodom_metadata(dir: &Path) -> Result<OptiodomMetadata, SlamError> {
    let id = metadata_id(dir)?;
    let path = dir.join(format!("{id}_metadata.csv"));
    let text = read_text(&path)?;
    // Lines are `key,value[,value],` with a varying number of fields, so they are split here
    // rather than by `records`.
    let mut values: BTreeMap<&str, (usize, Vec<&str>)> = BTreeMap::new();
    for (i, l) in text.lines().enumerate() {
        let mut fields = l.split(',').map(str::trim);
        if let Some(key) = fields.next().filter(|k| !k.is_empty()) {
            let rest: Vec<&str> = fields.filter(|f| !f.is_empty()).collect();
            values.insert(key, (i + 1, rest));
        }
    }
    let get = |key: &str, k: usize| metadata_value(&path, &values, key, k);
    let left = get("Di", 0)?;
    // One diameter stands for both wheels.
    let right = if values.get("Di").is_some_and(|(_, f)| f.len() > 1) {
        get("Di", 1)?
    } else {
        left
    };
    let runs = get("N", 0)?;
    if runs.fract() != 0.0 {
        let line = values.get("N").map_or(0, |v| v.0);
        return Err(invalid(
            &path,
            line,
            Some("N"),
            format!("`{runs}` is not a number of runs"),
        )
        .into());
    }
    Ok(OptiodomMetadata {
        id,
        gear_ratio: get("ngear", 0)?,
        ticks_per_revolution: get("encRes", 0)?,
        wheelbase: get("Li", 0)?,
        wheel_diameters: [left, right],
        runs: runs as usize,
    })
}

/// One OptiOdom sample: the raw file's ticks and the synchronised file's pose.
struct OdomSample {
    /// The raw file's line.
    odo_line: usize,
    /// The synchronised file's line.
    sync_line: usize,
    /// Left and right ticks.
    ticks: (f64, f64),
    /// Its time [s].
    t: f64,
    /// (x, y, θ).
    pose: Vec<f64>,
}

/// Reads run `run`'s synchronised and raw files, checking that they hold the same ticks;
/// returns the synchronised file's path and the samples.
fn optiodom_samples(
    meta: &OptiodomMetadata,
    dir: &Path,
    run: usize,
) -> Result<(PathBuf, Vec<OdomSample>), SlamError> {
    // The synchronised file: t, x, y, θ, then the raw file's right and left ticks.
    let sync_path = meta.run_path(dir, run);
    let sync_names = ["t", "x", "y", "theta", "ticks_right", "ticks_left"];
    let sync_text = read_text(&sync_path)?;
    let sync = records(
        &sync_path,
        &sync_text,
        Separator::Comma,
        &sync_names,
        "a synchronised row",
    )?;
    let odo_path = meta.odo_path(dir, run);
    let odo_names = ["t", "ticks_left", "ticks_right"];
    let odo_text = read_text(&odo_path)?;
    let odo = records(
        &odo_path,
        &odo_text,
        Separator::Comma,
        &odo_names,
        "an encoder row",
    )?;
    if odo.len() != sync.len() {
        return Err(invalid(
            &odo_path,
            0,
            None,
            format!(
                "{} rows, but {} has {}: the files do not belong together",
                odo.len(),
                sync_path.display(),
                sync.len()
            ),
        )
        .into());
    }
    let mut samples = Vec::with_capacity(sync.len());
    for (o, s) in odo.iter().zip(&sync) {
        let left = integer(&odo_path, o, &odo_names, 1)?;
        let right = integer(&odo_path, o, &odo_names, 2)?;
        let sync_right = integer(&sync_path, s, &sync_names, 4)?;
        let sync_left = integer(&sync_path, s, &sync_names, 5)?;
        if (left, right) != (sync_left, sync_right) {
            return Err(invalid(
                &odo_path,
                o.line,
                Some("ticks_left"),
                format!(
                    "ticks (left {left}, right {right}) differ from {}:{}'s (left = column 6: \
                     {sync_left}, right = column 5: {sync_right})",
                    sync_path.display(),
                    s.line
                ),
            )
            .into());
        }
        let t = number(&sync_path, s, &sync_names, 0)?;
        let pose = [1, 2, 3]
            .map(|k| number(&sync_path, s, &sync_names, k))
            .into_iter()
            .collect::<Result<Vec<f64>, _>>()?;
        samples.push(OdomSample {
            odo_line: o.line,
            sync_line: s.line,
            ticks: (left as f64, right as f64),
            t,
            pose,
        });
    }
    Ok((sync_path, samples))
}

/// The mean time step of `samples` [s], checked to be uniform to 10 %.
fn uniform_step(sync_path: &Path, samples: &[OdomSample]) -> Result<f64, SlamError> {
    let n = samples.len();
    if n < 2 {
        return Err(invalid(
            sync_path,
            0,
            None,
            format!("{n} samples: at least 2 are needed"),
        )
        .into());
    }
    let native = (samples[n - 1].t - samples[0].t) / (n - 1) as f64;
    for w in samples.windows(2) {
        let step = w[1].t - w[0].t;
        if !(native > 0.0 && (step - native).abs() <= 0.1 * native) {
            return Err(invalid(
                sync_path,
                w[1].sync_line,
                Some("t"),
                format!(
                    "a step of {step} s after line {}, the mean step is {native} s: the samples \
                     must be uniform",
                    w[0].sync_line
                ),
            )
            .into());
        }
    }
    Ok(native)
}

/// Run `run` (1-based) of the OptiOdom data set in `dir` as a data set with poses every `dt`
/// seconds, a multiple of the native 0.05 s: wheel encoders and the ground truth (see the
/// [module docs](self) for the conversion).
///
/// # Errors
/// [`sextant_core::Error::InvalidOption`] for a run that the metadata does not list or a `dt`
/// that is not a positive multiple of the native step; a [`FileError`] naming the file, line
/// and field for anything wrong in the files, including raw ticks that disagree with the
/// synchronised file's and time steps that are not uniform.
pub fn optiodom(dir: &Path, run: usize, dt: f64) -> Result<Dataset, SlamError> {
    let meta = optiodom_metadata(dir)?;
    if run == 0 || run > meta.runs {
        return Err(bad_argument(format!(
            "run {run}: the metadata lists runs 1 to {}",
            meta.runs
        )));
    }
    let (sync_path, samples) = optiodom_samples(&meta, dir, run)?;
    let n = samples.len();
    let native = uniform_step(&sync_path, &samples)?;
    let ratio = dt / native;
    let k = ratio.round();
    if !(dt.is_finite() && k >= 1.0 && (ratio - k).abs() <= 1e-3) {
        return Err(bad_argument(format!(
            "dt = {dt} s is not a positive multiple of the native step {native:.6} s"
        )));
    }
    let k = k as usize;
    let poses = (n - 1) / k + 1;
    let per_tick = meta.radians_per_tick();
    let wheels: Vec<Row> = (0..poses - 1)
        .map(|j| {
            // Row i's ticks are the motion from sample i − 1 to sample i.
            let (l, r) = samples[j * k + 1..=(j + 1) * k]
                .iter()
                .fold((0.0, 0.0), |(a, b), s| (a + s.ticks.0, b + s.ticks.1));
            Row {
                poses: vec![j],
                values: vec![l * per_tick, r * per_tick],
                line: samples[(j + 1) * k].odo_line,
            }
        })
        .collect();
    let t0 = samples[0].t;
    let ground_truth = (0..poses)
        .map(|j| {
            let s = &samples[j * k];
            TruthRow {
                pose: j,
                t: s.t - t0,
                values: s.pose.clone(),
            }
        })
        .collect();
    let grow = (k as f64).sqrt();
    let sensor = SensorSpec {
        name: "wheels".into(),
        kind: SensorKind::WheelEncoders,
        sigma: OPTIODOM_SIGMA.iter().map(|s| s * grow).collect(),
        min_sigma: OPTIODOM_MIN_SIGMA.to_vec(),
        calibration: calibration(&[
            ("r_left", meta.wheel_diameters[0] / 2.0),
            ("r_right", meta.wheel_diameters[1] / 2.0),
            ("baseline", meta.wheelbase),
        ]),
        calibration_of: None,
        random_walk: None,
    };
    Ok(Dataset {
        header: header(
            format!("optiodom {} run-{run:02}", meta.id),
            // The requested step, which matches k native steps to 0.1 %: the files' times
            // carry rounding noise (0.04999999999995 s) that is no property of the robot.
            dt,
            poses,
            vec![sensor],
        ),
        streams: vec![wheels],
        ground_truth: Some(ground_truth),
    })
}

/// `data` with an absolute-position sensor `name` added: the ground truth's position at pose 0
/// and then at the first pose at least `every` seconds after the previous one, with the
/// nominal σ `sigma` and Σ_min's σ `min_sigma` \[m\] on each axis, and a lever-arm guess of 0.
///
/// This is the "a little ground truth" experiment: a 2D data set whose only other sensor is
/// wheel encoders does not observe its calibration, a few positions do.
///
/// # Errors
/// [`sextant_core::Error::InvalidOption`] for a 3D data set, one without ground truth, a name
/// already taken, or an `every`, `sigma` or `min_sigma` that is not positive.
pub fn with_truth_positions(
    data: &Dataset,
    name: &str,
    every: f64,
    sigma: f64,
    min_sigma: f64,
) -> Result<Dataset, SlamError> {
    if data.header.three_d {
        return Err(bad_argument(
            "with_truth_positions: 2D data sets only".into(),
        ));
    }
    let Some(truth) = &data.ground_truth else {
        return Err(bad_argument(
            "with_truth_positions: the data set has no ground truth".into(),
        ));
    };
    if data.header.sensors.iter().any(|s| s.name == name) {
        return Err(bad_argument(format!(
            "with_truth_positions: `{name}` names a sensor already"
        )));
    }
    if ![every, sigma, min_sigma]
        .iter()
        .all(|v| v.is_finite() && *v > 0.0)
    {
        return Err(bad_argument(format!(
            "with_truth_positions: every = {every}, sigma = {sigma}, min_sigma = {min_sigma} must be positive"
        )));
    }
    let mut rows = Vec::new();
    let mut next = f64::NEG_INFINITY;
    for t in truth {
        if t.t >= next - 1e-9 {
            rows.push(Row {
                poses: vec![t.pose],
                values: t.values[..2].to_vec(),
                line: 0,
            });
            next = t.t + every;
        }
    }
    let mut out = data.clone();
    out.header.scenario = format!("{} + positions every {every} s", data.header.scenario);
    out.header.sensors.push(SensorSpec {
        name: name.to_owned(),
        kind: SensorKind::AbsolutePosition,
        sigma: vec![sigma; 2],
        min_sigma: vec![min_sigma; 2],
        calibration: calibration(&[("lever_x", 0.0), ("lever_y", 0.0)]),
        calibration_of: None,
        random_walk: None,
    });
    out.streams.push(rows);
    Ok(out)
}

// ---------------------------------------------------------------------------------------------
// MRCLAM

/// A time-stamped sample of a stream: its line, time and `N` values.
struct Sample<const N: usize> {
    line: usize,
    t: f64,
    values: [f64; N],
}

/// Reads a whitespace file of `t` and `N` numbers per record (`names`, `t` first), in time
/// order.
fn read_samples<const N: usize>(
    path: &Path,
    names: &[&str],
    tag: &str,
) -> Result<Vec<Sample<N>>, FileError> {
    let text = read_text(path)?;
    let rows = records(path, &text, Separator::Whitespace, names, tag)?;
    let mut out = Vec::with_capacity(rows.len());
    for r in &rows {
        let mut values = [0.0; N];
        for (k, v) in values.iter_mut().enumerate() {
            *v = number(path, r, names, k + 1)?;
        }
        out.push(Sample {
            line: r.line,
            t: number(path, r, names, 0)?,
            values,
        });
    }
    let times: Vec<(usize, f64)> = out.iter().map(|s| (s.line, s.t)).collect();
    check_times(path, &times)?;
    Ok(out)
}

/// ∫ of a zero-order-hold signal (v, ω): `cumulative[i]` is the integral from the first
/// sample to sample i; [`Self::at`] extends it to any time in the samples' span.
struct Held<'s> {
    samples: &'s [Sample<2>],
    cumulative: Vec<[f64; 2]>,
}

impl<'s> Held<'s> {
    fn new(samples: &'s [Sample<2>]) -> Self {
        let mut cumulative = Vec::with_capacity(samples.len());
        let mut acc = [0.0, 0.0];
        cumulative.push(acc);
        for w in samples.windows(2) {
            let span = w[1].t - w[0].t;
            acc = [
                acc[0] + w[0].values[0] * span,
                acc[1] + w[0].values[1] * span,
            ];
            cumulative.push(acc);
        }
        Self {
            samples,
            cumulative,
        }
    }

    /// The integrals of (v, ω) from the first sample to `t`, which must not be before it (the
    /// window starts at or after the first sample).
    fn at(&self, t: f64) -> [f64; 2] {
        let i = self.samples.partition_point(|s| s.t <= t).saturating_sub(1);
        let s = &self.samples[i];
        let c = self.cumulative[i];
        [
            c[0] + s.values[0] * (t - s.t),
            c[1] + s.values[1] * (t - s.t),
        ]
    }
}

/// The ground truth (x, y, θ) at `t`, interpolated between the samples around it; `None`
/// outside their span or across a gap longer than [`MRCLAM_MAX_TRUTH_GAP`].
fn truth_at(truth: &[Sample<3>], t: f64) -> Option<[f64; 3]> {
    let j = truth.partition_point(|s| s.t <= t);
    let a = truth.get(j.checked_sub(1)?)?;
    let Some(b) = truth.get(j) else {
        return (a.t == t).then_some(a.values);
    };
    let span = b.t - a.t;
    if span > MRCLAM_MAX_TRUTH_GAP {
        return None;
    }
    let s = if span > 0.0 { (t - a.t) / span } else { 0.0 };
    let [xa, ya, ta] = a.values;
    let [xb, yb, tb] = b.values;
    Some([
        xa + (xb - xa) * s,
        ya + (yb - ya) * s,
        wrap(ta + wrap(tb - ta) * s),
    ])
}

/// `Barcodes.dat`: subject by barcode.
fn read_barcodes(path: &Path) -> Result<BTreeMap<i64, i64>, FileError> {
    let names = ["subject", "barcode"];
    let text = read_text(path)?;
    let mut subject_of: BTreeMap<i64, (i64, usize)> = BTreeMap::new();
    for r in records(
        path,
        &text,
        Separator::Whitespace,
        &names,
        "a barcode record",
    )? {
        let subject = integer(path, &r, &names, 0)?;
        let barcode = integer(path, &r, &names, 1)?;
        if let Some((other, line)) = subject_of.insert(barcode, (subject, r.line)) {
            return Err(invalid(
                path,
                r.line,
                Some("barcode"),
                format!("barcode {barcode} is also subject {other}'s (line {line})"),
            ));
        }
    }
    Ok(subject_of.into_iter().map(|(b, (s, _))| (b, s)).collect())
}

/// `Landmark_Groundtruth.dat`: position by subject (the σ columns are checked, not used).
fn read_landmarks(path: &Path) -> Result<BTreeMap<i64, [f64; 2]>, FileError> {
    let names = ["subject", "x", "y", "sigma_x", "sigma_y"];
    let text = read_text(path)?;
    let mut landmarks = BTreeMap::new();
    for r in records(
        path,
        &text,
        Separator::Whitespace,
        &names,
        "a landmark record",
    )? {
        let subject = integer(path, &r, &names, 0)?;
        let position = [number(path, &r, &names, 1)?, number(path, &r, &names, 2)?];
        for k in 3..5 {
            number(path, &r, &names, k)?;
        }
        if landmarks.insert(subject, position).is_some() {
            return Err(invalid(
                path,
                r.line,
                Some("subject"),
                format!("subject {subject} is listed twice"),
            ));
        }
    }
    Ok(landmarks)
}

/// A range-bearing record: its line, time, barcode, range and bearing.
struct Measurement {
    line: usize,
    t: f64,
    barcode: i64,
    range: f64,
    bearing: f64,
}

/// `RobotN_Measurement.dat`.
fn read_measurements(path: &Path) -> Result<Vec<Measurement>, FileError> {
    let names = ["t", "barcode", "range", "bearing"];
    let text = read_text(path)?;
    let mut out = Vec::new();
    for r in records(
        path,
        &text,
        Separator::Whitespace,
        &names,
        "a measurement record",
    )? {
        let m = Measurement {
            line: r.line,
            t: number(path, &r, &names, 0)?,
            barcode: integer(path, &r, &names, 1)?,
            range: number(path, &r, &names, 2)?,
            bearing: number(path, &r, &names, 3)?,
        };
        if m.range <= 0.0 {
            return Err(invalid(
                path,
                r.line,
                Some("range"),
                format!("{} is not a positive range", m.range),
            ));
        }
        out.push(m);
    }
    let times: Vec<(usize, f64)> = out.iter().map(|m| (m.line, m.t)).collect();
    check_times(path, &times)?;
    Ok(out)
}

/// Checks [`mrclam`]'s arguments.
fn check_mrclam_arguments(
    robot: usize,
    dt: f64,
    max_seconds: Option<f64>,
) -> Result<(), SlamError> {
    if !(dt.is_finite() && dt > 0.0) {
        return Err(bad_argument(format!(
            "dt = {dt} s is not a positive time step"
        )));
    }
    if let Some(m) = max_seconds
        && !(m.is_finite() && m > 0.0)
    {
        return Err(bad_argument(format!(
            "max_seconds = {m} is not a positive duration"
        )));
    }
    if robot == 0 {
        return Err(bad_argument("MRCLAM robots are numbered from 1".into()));
    }
    Ok(())
}

/// The window the odometry and the ground truth both cover, at most `max_seconds` long: its
/// start time and its number of steps of `dt`.
fn window(
    odometry: &[Sample<2>],
    truth: &[Sample<3>],
    robot: usize,
    dt: f64,
    max_seconds: Option<f64>,
) -> Result<(f64, usize), SlamError> {
    // `records` refuses empty files, so both streams have a first and a last sample.
    let (Some(o0), Some(o1), Some(g0), Some(g1)) = (
        odometry.first(),
        odometry.last(),
        truth.first(),
        truth.last(),
    ) else {
        return Err(bad_argument("an MRCLAM stream is empty".into()));
    };
    let t0 = o0.t.max(g0.t);
    let mut t_end = o1.t.min(g1.t);
    if let Some(m) = max_seconds {
        t_end = t_end.min(t0 + m);
    }
    // A small tolerance keeps a window that is an exact multiple of dt from losing its last
    // pose to rounding.
    let steps = ((t_end - t0) / dt + 1e-9).floor();
    if steps.is_nan() || steps < 1.0 {
        return Err(bad_argument(format!(
            "robot {robot}: the odometry and the ground truth overlap for {:.3} s, less than one \
             step of {dt} s",
            (t_end - t0).max(0.0)
        )));
    }
    Ok((t0, steps as usize))
}

/// The world frame → the frame of the first pose: p' = R₀ᵀ (p − p₀), θ' = θ − θ₀.
struct StartFrame {
    start: [f64; 3],
    cos: f64,
    sin: f64,
}

impl StartFrame {
    fn new(start: [f64; 3]) -> Self {
        Self {
            start,
            cos: start[2].cos(),
            sin: start[2].sin(),
        }
    }

    fn to_start(&self, x: f64, y: f64) -> (f64, f64) {
        let (dx, dy) = (x - self.start[0], y - self.start[1]);
        (
            self.cos * dx + self.sin * dy,
            -self.sin * dx + self.cos * dy,
        )
    }
}

/// How many measurements [`landmark_rows`] skipped, by reason.
struct Skipped {
    robots: usize,
    unknown: usize,
    outside: usize,
}

/// The rows of the measurements of known landmarks within the window of `poses` poses from
/// `t0`, each at its nearest pose, the landmark in the first pose's frame.
fn landmark_rows(
    measurements: &[Measurement],
    subject_of: &BTreeMap<i64, i64>,
    landmarks: &BTreeMap<i64, [f64; 2]>,
    frame: &StartFrame,
    t0: f64,
    dt: f64,
    poses: usize,
) -> (Vec<Row>, Skipped) {
    let (mut robots, mut unknown, mut outside) = (0usize, 0usize, 0usize);
    let mut seen = Vec::new();
    for m in measurements {
        let Some(subject) = subject_of.get(&m.barcode) else {
            unknown += 1;
            continue;
        };
        if (1..=5).contains(subject) {
            robots += 1;
            continue;
        }
        let Some(l) = landmarks.get(subject) else {
            unknown += 1;
            continue;
        };
        let k = ((m.t - t0) / dt).round();
        if !(k >= 0.0 && k < poses as f64) {
            outside += 1;
            continue;
        }
        let (lx, ly) = frame.to_start(l[0], l[1]);
        seen.push(Row {
            poses: vec![k as usize],
            values: vec![lx, ly, m.range, m.bearing],
            line: m.line,
        });
    }

    (
        seen,
        Skipped {
            robots,
            unknown,
            outside,
        },
    )
}

/// MRCLAM's two sensors, their σ grown with √(dt / 0.1 s) where they are per step.
fn mrclam_sensors(dt: f64) -> Vec<SensorSpec> {
    let grow = (dt / 0.1).sqrt();
    let odometer_spec = SensorSpec {
        name: "odometer".into(),
        kind: SensorKind::Odometer,
        sigma: MRCLAM_ODOMETER_SIGMA.iter().map(|s| s * grow).collect(),
        min_sigma: MRCLAM_ODOMETER_MIN_SIGMA.iter().map(|s| s * grow).collect(),
        calibration: calibration(&[("velocity_scale", 1.0), ("yaw_rate_bias", 0.0)]),
        calibration_of: None,
        random_walk: None,
    };
    let landmark_spec = SensorSpec {
        name: "landmarks".into(),
        kind: SensorKind::LandmarkRangeBearing,
        sigma: MRCLAM_LANDMARK_SIGMA.to_vec(),
        min_sigma: MRCLAM_LANDMARK_MIN_SIGMA.to_vec(),
        calibration: BTreeMap::new(),
        calibration_of: None,
        random_walk: None,
    };
    vec![odometer_spec, landmark_spec]
}

/// Robot `robot` of the MRCLAM data set in `dataset_dir` as a data set with a pose every `dt`
/// seconds (0.1 s is a good choice: the commands are at most 0.086 m/s and mostly at most
/// 0.41 rad/s, so a step moves the robots under 1 cm and turns them up to 0.04 rad, and a
/// measurement is at most 0.05 s from its pose), over at most `max_seconds`
/// from the start: an `odometer` sensor, a `landmarks` range-bearing sensor and the ground
/// truth (see the [module docs](self) for the conversion).
///
/// # Errors
/// [`sextant_core::Error::InvalidOption`] for a `dt` or `max_seconds` that is not positive, a
/// robot number of 0 or a window with fewer than two poses; a [`FileError`] naming the file,
/// line and field for anything wrong in the files (a missing or non-numeric field, times out
/// of order, a barcode or landmark listed twice, a range that is not positive).
pub fn mrclam(
    dataset_dir: &Path,
    robot: usize,
    dt: f64,
    max_seconds: Option<f64>,
) -> Result<Dataset, SlamError> {
    check_mrclam_arguments(robot, dt, max_seconds)?;
    let dir = dataset_dir;
    let subject_of = read_barcodes(&dir.join("Barcodes.dat"))?;
    let landmarks = read_landmarks(&dir.join("Landmark_Groundtruth.dat"))?;
    let odometry: Vec<Sample<2>> = read_samples(
        &dir.join(format!("Robot{robot}_Odometry.dat")),
        &["t", "v", "omega"],
        "an odometry record",
    )?;
    let truth_path = dir.join(format!("Robot{robot}_Groundtruth.dat"));
    let truth: Vec<Sample<3>> = read_samples(
        &truth_path,
        &["t", "x", "y", "theta"],
        "a ground-truth record",
    )?;
    let measurements = read_measurements(&dir.join(format!("Robot{robot}_Measurement.dat")))?;

    let (t0, steps) = window(&odometry, &truth, robot, dt, max_seconds)?;
    let poses = steps + 1;
    let time = |k: usize| t0 + k as f64 * dt;

    let start = truth_at(&truth, t0).ok_or_else(|| {
        invalid(
            &truth_path,
            0,
            None,
            format!("no ground truth at the window's start t = {t0:.3}, for the first pose"),
        )
    })?;
    let frame = StartFrame::new(start);

    let held = Held::new(&odometry);
    let odometer: Vec<Row> = (0..steps)
        .map(|k| {
            let (a, b) = (held.at(time(k)), held.at(time(k + 1)));
            Row {
                poses: vec![k],
                values: vec![(b[0] - a[0]) / dt, (b[1] - a[1]) / dt],
                line: 0,
            }
        })
        .collect();

    let (
        seen,
        Skipped {
            robots,
            unknown,
            outside,
        },
    ) = landmark_rows(
        &measurements,
        &subject_of,
        &landmarks,
        &frame,
        t0,
        dt,
        poses,
    );

    let ground_truth: Vec<TruthRow> = (0..poses)
        .filter_map(|k| {
            let [x, y, theta] = truth_at(&truth, time(k))?;
            let (x, y) = frame.to_start(x, y);
            Some(TruthRow {
                pose: k,
                t: k as f64 * dt,
                values: vec![x, y, wrap(theta - start[2])],
            })
        })
        .collect();

    let set = dir.file_name().map_or_else(
        || dir.display().to_string(),
        |n| n.to_string_lossy().into_owned(),
    );
    let scenario = format!(
        "{set} robot {robot}: {:.1} s from Unix time {t0:.3}; {} landmark measurements (skipped: \
         {robots} of robots, {unknown} of unknown barcodes or landmarks, {outside} outside the \
         window)",
        steps as f64 * dt,
        seen.len()
    );
    Ok(Dataset {
        header: header(scenario, dt, poses, mrclam_sensors(dt)),
        streams: vec![odometer, seen],
        ground_truth: Some(ground_truth),
    })
}
