//! Trajectory accuracy: absolute trajectory error after alignment, and relative pose error
//! (Sturm et al. 2012, "A benchmark for the evaluation of RGB-D SLAM systems", IROS, §VI).

use nalgebra::{Matrix2, Matrix3, Vector3};
use sextant_manifolds::{LieGroup, Se3, So3};

/// How the estimate is aligned to the ground truth before the absolute error is taken.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Alignment {
    /// No alignment (both are in the same frame, e.g. anchored at the same first pose).
    None,
    /// A rotation about z and a translation (planar trajectories).
    Se2,
    /// A rigid motion. The default.
    #[default]
    Se3,
    /// A similarity: rigid motion and scale (monocular trajectories).
    Sim3,
}

/// Summary statistics of a set of errors.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Stats {
    /// Root mean square.
    pub rmse: f64,
    /// Mean.
    pub mean: f64,
    /// Median.
    pub median: f64,
    /// Maximum.
    pub max: f64,
    /// How many errors.
    pub count: usize,
}

impl Stats {
    /// The statistics of `errors` (all zero for none).
    pub fn of(errors: &[f64]) -> Self {
        if errors.is_empty() {
            return Self::default();
        }
        let n = errors.len() as f64;
        let mut sorted = errors.to_vec();
        sorted.sort_by(f64::total_cmp);
        let mid = sorted.len() / 2;
        let median = if sorted.len() % 2 == 1 {
            sorted[mid]
        } else {
            0.5 * (sorted[mid - 1] + sorted[mid])
        };
        Self {
            rmse: (errors.iter().map(|e| e * e).sum::<f64>() / n).sqrt(),
            mean: errors.iter().sum::<f64>() / n,
            median,
            max: sorted[sorted.len() - 1],
            count: errors.len(),
        }
    }
}

/// A similarity transform p ↦ s R p + t.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Similarity {
    /// Scale s.
    pub scale: f64,
    /// Rotation R.
    pub rotation: Matrix3<f64>,
    /// Translation t.
    pub translation: Vector3<f64>,
}

impl Similarity {
    /// The identity.
    pub fn identity() -> Self {
        Self {
            scale: 1.0,
            rotation: Matrix3::identity(),
            translation: Vector3::zeros(),
        }
    }
    /// Applies the transform to a point.
    pub fn apply(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.rotation * p * self.scale + self.translation
    }
}

/// The similarity that best maps `from` onto `to` in the least-squares sense (Umeyama 1991,
/// "Least-squares estimation of transformation parameters between two point patterns",
/// IEEE TPAMI 13(4)), rigid unless `with_scale`, a rotation about z only if `planar`.
pub fn umeyama(
    from: &[Vector3<f64>],
    to: &[Vector3<f64>],
    with_scale: bool,
    planar: bool,
) -> Similarity {
    let n = from.len().min(to.len());
    if n == 0 {
        return Similarity::identity();
    }
    let nf = n as f64;
    let mu_x: Vector3<f64> = from[..n].iter().sum::<Vector3<f64>>() / nf;
    let mu_y: Vector3<f64> = to[..n].iter().sum::<Vector3<f64>>() / nf;
    let mut cov = Matrix3::zeros();
    let mut var_x = 0.0;
    for (x, y) in from[..n].iter().zip(&to[..n]) {
        let (dx, dy) = (x - mu_x, y - mu_y);
        cov += dy * dx.transpose();
        var_x += if planar {
            dx.xy().norm_squared()
        } else {
            dx.norm_squared()
        };
    }
    cov /= nf;
    var_x /= nf;
    let (rotation, trace_ds) = if planar {
        let c2: Matrix2<f64> = cov.fixed_view::<2, 2>(0, 0).into_owned();
        let (r2, t) = rotation_from(&c2);
        let mut r = Matrix3::identity();
        r.fixed_view_mut::<2, 2>(0, 0).copy_from(&r2);
        (r, t)
    } else {
        rotation_from(&cov)
    };
    let scale = if with_scale && var_x > 0.0 {
        trace_ds / var_x
    } else {
        1.0
    };
    let translation = mu_y - rotation * mu_x * scale;
    Similarity {
        scale,
        rotation,
        translation,
    }
}

/// R = U S Vᵀ from the SVD of the D × D cross-covariance, with S fixing a reflection, and
/// tr(DS).
fn rotation_from<const D: usize>(
    cov: &nalgebra::SMatrix<f64, D, D>,
) -> (nalgebra::SMatrix<f64, D, D>, f64) {
    let svd = nalgebra::DMatrix::from_column_slice(D, D, cov.as_slice()).svd(true, true);
    let (Some(u), Some(vt)) = (svd.u, svd.v_t) else {
        return (nalgebra::SMatrix::identity(), 0.0);
    };
    let mut s = nalgebra::DMatrix::<f64>::identity(D, D);
    if u.determinant() * vt.determinant() < 0.0 {
        s[(D - 1, D - 1)] = -1.0;
    }
    let trace: f64 = (0..D).map(|i| svd.singular_values[i] * s[(i, i)]).sum();
    let r = u * s * vt;
    (nalgebra::SMatrix::from_column_slice(r.as_slice()), trace)
}

/// Absolute and relative errors of a trajectory.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrajectoryErrors {
    /// Translational ATE \[m\] after alignment.
    pub ate: Stats,
    /// Translational RPE between consecutive poses \[m\].
    pub rpe_translation: Stats,
    /// Rotational RPE between consecutive poses \[rad\].
    pub rpe_rotation: Stats,
    /// The alignment applied to the estimate.
    pub alignment: Similarity,
}

/// Why two trajectories could not be compared.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum MetricsError {
    /// The trajectories differ in length, or are empty.
    #[error(
        "the estimate has {estimate} poses and the ground truth {truth}: they must match and not \
         be empty"
    )]
    Lengths {
        /// Poses in the estimate.
        estimate: usize,
        /// Poses in the ground truth.
        truth: usize,
    },
}

/// ATE and RPE of `estimate` against `truth` (same length and order).
pub fn evaluate(
    estimate: &[Se3],
    truth: &[Se3],
    alignment: Alignment,
) -> Result<TrajectoryErrors, MetricsError> {
    if estimate.len() != truth.len() || estimate.is_empty() {
        return Err(MetricsError::Lengths {
            estimate: estimate.len(),
            truth: truth.len(),
        });
    }
    let pe: Vec<Vector3<f64>> = estimate.iter().map(|x| *x.translation()).collect();
    let pt: Vec<Vector3<f64>> = truth.iter().map(|x| *x.translation()).collect();
    let align = match alignment {
        Alignment::None => Similarity::identity(),
        Alignment::Se2 => umeyama(&pe, &pt, false, true),
        Alignment::Se3 => umeyama(&pe, &pt, false, false),
        Alignment::Sim3 => umeyama(&pe, &pt, true, false),
    };
    let ate: Vec<f64> = pe
        .iter()
        .zip(&pt)
        .map(|(e, t)| (align.apply(e) - t).norm())
        .collect();
    let mut rpe_t = Vec::with_capacity(estimate.len());
    let mut rpe_r = Vec::with_capacity(estimate.len());
    for k in 1..estimate.len() {
        let de = estimate[k - 1].inverse().compose(&estimate[k]);
        let dt = truth[k - 1].inverse().compose(&truth[k]);
        let err = dt.inverse().compose(&de);
        rpe_t.push(err.translation().norm());
        rpe_r.push(So3::log(err.rotation()).norm());
    }
    Ok(TrajectoryErrors {
        ate: Stats::of(&ate),
        rpe_translation: Stats::of(&rpe_t),
        rpe_rotation: Stats::of(&rpe_r),
        alignment: align,
    })
}

/// Pairs the poses of `estimate` with those of `truth` by id, in `estimate`'s order; poses
/// without a partner are left out.
pub fn matched(estimate: &[(u64, Se3)], truth: &[(u64, Se3)]) -> (Vec<Se3>, Vec<Se3>) {
    let by_id: std::collections::BTreeMap<u64, Se3> = truth.iter().copied().collect();
    estimate
        .iter()
        .filter_map(|(id, x)| by_id.get(id).map(|t| (*x, *t)))
        .unzip()
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector6;

    #[test]
    fn umeyama_recovers_a_similarity() {
        let pts: Vec<Vector3<f64>> = (0..20)
            .map(|i| {
                Vector3::new(
                    (i as f64).sin() * 3.0,
                    (i as f64 * 0.7).cos(),
                    i as f64 * 0.1,
                )
            })
            .collect();
        let r = So3::exp(&Vector3::new(0.3, -0.5, 1.2)).matrix();
        let t = Vector3::new(1.0, -2.0, 0.5);
        let moved: Vec<Vector3<f64>> = pts.iter().map(|p| r * p * 2.5 + t).collect();
        let s = umeyama(&pts, &moved, true, false);
        assert!((s.scale - 2.5).abs() < 1e-12);
        assert!((s.rotation - r).amax() < 1e-12);
        assert!((s.translation - t).norm() < 1e-11);
        let rigid = umeyama(&pts, &moved, false, false);
        assert_eq!(rigid.scale, 1.0);
    }

    #[test]
    fn errors_of_a_moved_trajectory() {
        let truth: Vec<Se3> = (0..30)
            .map(|i| {
                Se3::exp(&Vector6::new(
                    i as f64,
                    (i as f64 * 0.3).sin(),
                    0.0,
                    0.0,
                    0.0,
                    i as f64 * 0.2,
                ))
            })
            .collect();
        let g = Se3::exp(&Vector6::new(5.0, -1.0, 0.0, 0.0, 0.0, 0.8));
        let moved: Vec<Se3> = truth.iter().map(|x| g.compose(x)).collect();
        let e = evaluate(&moved, &truth, Alignment::Se2).unwrap();
        assert!(e.ate.rmse < 1e-10, "{}", e.ate.rmse);
        assert!(e.rpe_translation.max < 1e-10 && e.rpe_rotation.max < 1e-10);
        let none = evaluate(&moved, &truth, Alignment::None).unwrap();
        assert!(none.ate.rmse > 1.0);
        assert!(evaluate(&moved[..3], &truth, Alignment::Se3).is_err());
        let stats = Stats::of(&[3.0, 1.0, 2.0, 4.0]);
        assert_eq!((stats.median, stats.max, stats.mean), (2.5, 4.0, 2.5));
        assert!((stats.rmse - 7.5f64.sqrt()).abs() < 1e-15);
    }
}
