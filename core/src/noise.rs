//! Gaussian noise models: how a residual is whitened before it enters the least-squares cost.

use nalgebra::DMatrix;

/// Why a noise model could not be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum NoiseError {
    /// A matrix that is not square or of the wrong size.
    #[error("the {what} matrix is {rows}×{cols}, expected a square matrix")]
    NotSquare {
        /// "information" or "covariance".
        what: &'static str,
        /// Rows.
        rows: usize,
        /// Columns.
        cols: usize,
    },
    /// A matrix that is not symmetric.
    #[error(
        "the {what} matrix is not symmetric (entries ({row}, {col}) and ({col}, {row}) differ by {difference:e})"
    )]
    NotSymmetric {
        /// "information" or "covariance".
        what: &'static str,
        /// Row of the worst pair.
        row: usize,
        /// Column of the worst pair.
        col: usize,
        /// Their difference.
        difference: f64,
    },
    /// A matrix that is not positive definite.
    #[error("the {what} matrix is not positive definite")]
    NotPositiveDefinite {
        /// "information" or "covariance".
        what: &'static str,
    },
    /// A NaN or infinite entry.
    #[error("the {what} has a non-finite entry")]
    NonFinite {
        /// What was given.
        what: &'static str,
    },
    /// A standard deviation or information that is not positive.
    #[error("{what} {index} is {value}, it must be positive")]
    NotPositive {
        /// "sigma" or "information".
        what: &'static str,
        /// Its index.
        index: usize,
        /// Its value.
        value: f64,
    },
}

#[derive(Clone, Debug, PartialEq)]
enum Kind {
    Unit(usize),
    Isotropic {
        dim: usize,
        inv_sigma: f64,
    },
    Diagonal(Vec<f64>),
    /// Upper-triangular R with RᵀR = Ω, its rows packed: row i holds R[i, i..n].
    Full {
        dim: usize,
        packed: Vec<f64>,
    },
}

/// A Gaussian noise model N(0, Σ), stored as the square-root information R (RᵀR = Σ⁻¹ = Ω),
/// which whitens a residual r to R r so that ‖R r‖² = rᵀΩr.
///
/// ```
/// use sextant_core::NoiseModel;
/// use nalgebra::DMatrix;
/// let info = DMatrix::from_row_slice(2, 2, &[4.0, 1.0, 1.0, 3.0]);
/// let noise = NoiseModel::from_information(info.clone()).unwrap();
/// let mut r = [1.0, -2.0];
/// noise.whiten(&mut r);
/// let chi2 = r[0] * r[0] + r[1] * r[1];
/// assert!((chi2 - (4.0 - 4.0 + 12.0)).abs() < 1e-12); // rᵀΩr
/// assert!(NoiseModel::from_information(DMatrix::from_row_slice(2, 2, &[1.0, 2.0, 0.0, 1.0])).is_err());
/// ```
#[derive(Clone, Debug, PartialEq)]
pub struct NoiseModel {
    kind: Kind,
}

fn check_matrix(m: &DMatrix<f64>, what: &'static str) -> Result<(), NoiseError> {
    if !m.is_square() {
        return Err(NoiseError::NotSquare {
            what,
            rows: m.nrows(),
            cols: m.ncols(),
        });
    }
    // On the column-major values: every edge of a pose graph comes through here.
    let values = m.as_slice();
    if !values.iter().all(|v| v.is_finite()) {
        return Err(NoiseError::NonFinite { what });
    }
    let scale = values
        .iter()
        .fold(0.0_f64, |a, v| a.max(v.abs()))
        .max(f64::MIN_POSITIVE);
    let n = m.nrows();
    let mut worst = (0, 0, 0.0);
    for c in 0..n {
        for r in 0..c {
            let d = (values[r + c * n] - values[c + r * n]).abs();
            if d > worst.2 {
                worst = (r, c, d);
            }
        }
    }
    if worst.2 > 1e-9 * scale {
        return Err(NoiseError::NotSymmetric {
            what,
            row: worst.0,
            col: worst.1,
            difference: worst.2,
        });
    }
    Ok(())
}

fn positive(values: &[f64], what: &'static str) -> Result<(), NoiseError> {
    match values
        .iter()
        .enumerate()
        .find(|(_, v)| !(v.is_finite() && **v > 0.0))
    {
        Some((index, &value)) => Err(NoiseError::NotPositive { what, index, value }),
        None => Ok(()),
    }
}

impl NoiseModel {
    /// Σ = I: the residual is already whitened.
    pub fn unit(dim: usize) -> Self {
        Self {
            kind: Kind::Unit(dim),
        }
    }

    /// Σ = σ² I.
    pub fn isotropic(dim: usize, sigma: f64) -> Result<Self, NoiseError> {
        positive(&[sigma], "sigma")?;
        Ok(Self {
            kind: Kind::Isotropic {
                dim,
                inv_sigma: sigma.recip(),
            },
        })
    }

    /// Σ = diag(σᵢ²).
    pub fn from_sigmas(sigmas: &[f64]) -> Result<Self, NoiseError> {
        positive(sigmas, "sigma")?;
        Ok(Self {
            kind: Kind::Diagonal(sigmas.iter().map(|s| s.recip()).collect()),
        })
    }

    /// Ω = diag(ωᵢ).
    pub fn from_diagonal_information(information: &[f64]) -> Result<Self, NoiseError> {
        positive(information, "information")?;
        Ok(Self {
            kind: Kind::Diagonal(information.iter().map(|w| w.sqrt()).collect()),
        })
    }

    /// A full information matrix Ω (symmetric positive definite), whitened by its Cholesky
    /// factor.
    pub fn from_information(information: DMatrix<f64>) -> Result<Self, NoiseError> {
        const WHAT: &str = "information";
        check_matrix(&information, WHAT)?;
        let n = information.nrows();
        // Row i of R = Lᵀ is column i of L from its diagonal down, so R's packed rows are
        // L's lower columns: Ω's lower triangle, factorised in place.
        let values = information.as_slice();
        let mut packed = Vec::with_capacity(n * (n + 1) / 2);
        for c in 0..n {
            packed.extend_from_slice(&values[c * n + c..(c + 1) * n]);
        }
        packed_cholesky(&mut packed, n).ok_or(NoiseError::NotPositiveDefinite { what: WHAT })?;
        Ok(Self {
            kind: Kind::Full { dim: n, packed },
        })
    }

    /// A full covariance matrix Σ (symmetric positive definite).
    pub fn from_covariance(covariance: DMatrix<f64>) -> Result<Self, NoiseError> {
        const WHAT: &str = "covariance";
        check_matrix(&covariance, WHAT)?;
        let chol = covariance
            .cholesky()
            .ok_or(NoiseError::NotPositiveDefinite { what: WHAT })?;
        // Ω = Σ⁻¹ = L⁻ᵀL⁻¹, so R = L⁻¹ is lower-triangular; refactor Ω for an upper R.
        let information = chol.inverse();
        let sym = (&information + information.transpose()) * 0.5;
        Self::from_information(sym).map_err(|_| NoiseError::NotPositiveDefinite { what: WHAT })
    }

    /// The residual dimension.
    pub fn dim(&self) -> usize {
        match &self.kind {
            Kind::Unit(d) | Kind::Isotropic { dim: d, .. } => *d,
            Kind::Diagonal(v) => v.len(),
            Kind::Full { dim, .. } => *dim,
        }
    }

    /// The square-root information R (RᵀR = Ω), upper-triangular.
    pub fn sqrt_information(&self) -> DMatrix<f64> {
        match &self.kind {
            Kind::Unit(d) => DMatrix::identity(*d, *d),
            Kind::Isotropic { dim, inv_sigma } => DMatrix::identity(*dim, *dim) * *inv_sigma,
            Kind::Diagonal(v) => DMatrix::from_diagonal(&nalgebra::DVector::from_column_slice(v)),
            Kind::Full { dim, packed } => {
                let mut r = DMatrix::zeros(*dim, *dim);
                let mut p = packed.iter();
                for i in 0..*dim {
                    for k in i..*dim {
                        r[(i, k)] = p.next().copied().unwrap_or_default();
                    }
                }
                r
            }
        }
    }

    /// The information matrix Ω.
    pub fn information(&self) -> DMatrix<f64> {
        let r = self.sqrt_information();
        r.transpose() * r
    }

    /// r ← R r.
    pub fn whiten(&self, r: &mut [f64]) {
        match &self.kind {
            Kind::Unit(_) => {}
            Kind::Isotropic { inv_sigma, .. } => r.iter_mut().for_each(|v| *v *= inv_sigma),
            Kind::Diagonal(w) => r.iter_mut().zip(w).for_each(|(v, w)| *v *= w),
            Kind::Full { packed, .. } => match r.len() {
                // The residual sizes of planar and spatial pose graphs, with their loops
                // unrolled: the generic walk cost a 2D pose graph's linearisation a quarter
                // of its instructions.
                3 => upper_times::<3>(packed, r),
                6 => upper_times::<6>(packed, r),
                _ => upper_times_dyn(packed, r),
            },
        }
    }

    /// J ← R J for a column-major Jacobian with `self.dim()` rows.
    pub fn whiten_jacobian(&self, jacobian: &mut [f64]) {
        let m = self.dim();
        // The unit model (every reprojection of a bundle adjustment) changes nothing: skip
        // the walk over J's columns.
        if m == 0 || matches!(self.kind, Kind::Unit(_)) {
            return;
        }
        match &self.kind {
            Kind::Full { packed, .. } if m == 3 => jacobian
                .chunks_exact_mut(3)
                .for_each(|c| upper_times::<3>(packed, c)),
            Kind::Full { packed, .. } if m == 6 => jacobian
                .chunks_exact_mut(6)
                .for_each(|c| upper_times::<6>(packed, c)),
            _ => jacobian.chunks_exact_mut(m).for_each(|c| self.whiten(c)),
        }
    }
}

/// The Cholesky factor L (LLᵀ = A) of the n × n symmetric A, in place: `packed` holds A's
/// lower triangle by columns (column c: rows c..n) and gets L's. `None` when a pivot is not
/// positive. Left-looking by columns, in the order of operations of nalgebra's
/// `Cholesky::new` (Golub & Van Loan, *Matrix Computations*, 4th ed., Algorithm 4.2.1), so
/// the factors are the same to the bit; without its three matrices per call, which cost a
/// pose graph's problem build a fifth of its instructions.
fn packed_cholesky(packed: &mut [f64], n: usize) -> Option<()> {
    // Column c starts after the n − k entries of each earlier column k.
    let start = |c: usize| c * n - c * c.saturating_sub(1) / 2;
    for j in 0..n {
        let (done, rest) = packed.split_at_mut(start(j));
        let column = rest.get_mut(..n - j)?;
        for k in 0..j {
            // Column k's rows j..n.
            let lk = done.get(start(k) + j - k..start(k) + n - k)?;
            let ljk = lk[0];
            for (v, &l) in column.iter_mut().zip(lk) {
                *v -= ljk * l;
            }
        }
        let pivot = column[0];
        if pivot.is_nan() || pivot <= 0.0 {
            return None;
        }
        let root = pivot.sqrt();
        column[0] = root;
        for v in &mut column[1..] {
            *v /= root;
        }
    }
    Some(())
}

/// v ← R v for the upper-triangular R whose rows are packed (row i holds R[i, i..]). Row i
/// reads entries ≥ i only, so a top-down pass can overwrite v in place.
fn upper_times_dyn(packed: &[f64], v: &mut [f64]) {
    let mut rest = packed;
    for i in 0..v.len() {
        let (row, tail) = rest.split_at(v.len() - i);
        rest = tail;
        v[i] = row.iter().zip(&v[i..]).map(|(a, b)| a * b).sum();
    }
}

/// [`upper_times_dyn`] for a literal size `M`, which the compiler unrolls.
#[inline(always)]
fn upper_times<const M: usize>(packed: &[f64], v: &mut [f64]) {
    let (Some(packed), Some(v)) = (packed.get(..M * (M + 1) / 2), v.get_mut(..M)) else {
        return upper_times_dyn(packed, v);
    };
    let mut start = 0;
    for i in 0..M {
        let mut sum = 0.0;
        for k in i..M {
            sum += packed[start + k - i] * v[k];
        }
        v[i] = sum;
        start += M - i;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_packed_cholesky_is_nalgebras_to_the_bit() {
        for n in 1..=9 {
            let a = DMatrix::from_fn(n, n, |i, j| ((i * 5 + j * 11 + n) as f64 * 0.37).sin());
            let info = &a * a.transpose() + DMatrix::identity(n, n) * 0.1;
            let l = info.clone().cholesky().unwrap().l();
            let noise = NoiseModel::from_information(info.clone()).unwrap();
            let Kind::Full { packed, .. } = &noise.kind else {
                panic!("a full information is a full model");
            };
            let expected: Vec<f64> = (0..n)
                .flat_map(|c| (c..n).map(move |r| (r, c)))
                .map(|(r, c)| l[(r, c)])
                .collect();
            assert_eq!(packed, &expected, "n = {n}");
            assert_eq!(noise.sqrt_information(), l.transpose());
            // A pivot that turns non-positive at the last column is refused.
            let mut indefinite = info.clone();
            indefinite[(n - 1, n - 1)] -= l[(n - 1, n - 1)].powi(2) * 1.5;
            assert!(matches!(
                NoiseModel::from_information(indefinite),
                Err(NoiseError::NotPositiveDefinite { .. })
            ));
        }
    }

    #[test]
    fn unrolled_sizes_whiten_as_the_general_walk() {
        for m in [3, 6] {
            let a = DMatrix::from_fn(m, m, |i, j| ((i * 7 + j * 3) as f64 * 0.61).sin());
            let info = &a * a.transpose() + DMatrix::identity(m, m);
            let noise = NoiseModel::from_information(info.clone()).unwrap();
            let Kind::Full { packed, .. } = &noise.kind else {
                panic!("a full information is a full model");
            };
            let j: Vec<f64> = (0..2 * m).map(|k| (k as f64 * 0.3).cos()).collect();
            let mut general = j.clone();
            general
                .chunks_exact_mut(m)
                .for_each(|c| upper_times_dyn(packed, c));
            let mut unrolled = j.clone();
            noise.whiten_jacobian(&mut unrolled);
            assert_eq!(general, unrolled);
            let mut r = j[..m].to_vec();
            noise.whiten(&mut r);
            let v = nalgebra::DVector::from_column_slice(&j[..m]);
            let chi2: f64 = r.iter().map(|x| x * x).sum();
            let expected = (v.transpose() * &info * &v)[0];
            assert!((chi2 - expected).abs() < 1e-12 * expected);
        }
    }

    #[test]
    fn whitening_gives_the_mahalanobis_norm() {
        let cov = DMatrix::from_row_slice(3, 3, &[2.0, 0.3, 0.1, 0.3, 1.0, -0.2, 0.1, -0.2, 0.5]);
        let info = cov.clone().try_inverse().unwrap();
        let r = nalgebra::DVector::from_vec(vec![0.4, -1.0, 2.0]);
        let expected = (r.transpose() * &info * &r)[0];
        for noise in [
            NoiseModel::from_covariance(cov).unwrap(),
            NoiseModel::from_information(info.clone()).unwrap(),
        ] {
            let mut w = r.as_slice().to_vec();
            noise.whiten(&mut w);
            let chi2: f64 = w.iter().map(|v| v * v).sum();
            assert!((chi2 - expected).abs() < 1e-12 * expected);
            assert!((noise.information() - &info).amax() < 1e-10);
        }
        let mut w = [1.0, 2.0];
        NoiseModel::from_sigmas(&[0.5, 4.0]).unwrap().whiten(&mut w);
        assert_eq!(w, [2.0, 0.5]);
        let mut w = [1.0, 2.0];
        NoiseModel::from_diagonal_information(&[4.0, 0.25])
            .unwrap()
            .whiten(&mut w);
        assert_eq!(w, [2.0, 1.0]);
        let mut w = [1.0, 2.0];
        NoiseModel::isotropic(2, 0.1).unwrap().whiten(&mut w);
        assert!((w[1] - 20.0).abs() < 1e-12);
    }

    #[test]
    fn bad_matrices_are_rejected() {
        let asym = DMatrix::from_row_slice(2, 2, &[1.0, 0.5, 0.0, 1.0]);
        assert!(matches!(
            NoiseModel::from_information(asym),
            Err(NoiseError::NotSymmetric { row: 0, col: 1, .. })
        ));
        let indef = DMatrix::from_row_slice(2, 2, &[1.0, 2.0, 2.0, 1.0]);
        assert_eq!(
            NoiseModel::from_information(indef),
            Err(NoiseError::NotPositiveDefinite {
                what: "information"
            })
        );
        let nan = DMatrix::from_row_slice(1, 1, &[f64::NAN]);
        assert!(NoiseModel::from_covariance(nan).is_err());
        assert!(NoiseModel::from_sigmas(&[1.0, 0.0]).is_err());
        assert!(NoiseModel::isotropic(3, -1.0).is_err());
        assert!(NoiseModel::from_information(DMatrix::zeros(2, 3)).is_err());
    }
}
