//! Symmetric banded matrices and their Cholesky factorization.
//!
//! The Gauss–Newton matrix of the trajectory problem is block-banded: the residuals of step `t`
//! touch `q_{t−1}, q_t, q_{t+1}`, so `JᵀJ` couples blocks up to two steps apart and its scalar
//! half-bandwidth is `3n − 1`. Factoring it costs `O(N·kd²) = O(T·n³)`, not the `O((T·n)³)` of a
//! dense solve.

/// A symmetric matrix of size `n` with half-bandwidth `kd`, lower band stored row by row:
/// `A[i][i − d]` at `data[i·(kd+1) + d]`.
#[derive(Debug, Clone, PartialEq)]
pub struct Band {
    pub n: usize,
    pub kd: usize,
    data: Vec<f64>,
}

/// The matrix was not positive definite at this pivot.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[error("matrix is not positive definite (pivot {0})")]
pub struct NotPositiveDefinite(pub usize);

impl Band {
    pub fn zeros(n: usize, kd: usize) -> Band {
        Band {
            n,
            kd,
            data: vec![0.0; n * (kd + 1)],
        }
    }

    pub fn fill_zero(&mut self) {
        self.data.iter_mut().for_each(|x| *x = 0.0);
    }

    /// `A[i][j]` for any `i, j` (zero outside the band).
    #[inline]
    pub fn get(&self, i: usize, j: usize) -> f64 {
        let (i, j) = if i >= j { (i, j) } else { (j, i) };
        let d = i - j;
        if d > self.kd {
            0.0
        } else {
            self.data[i * (self.kd + 1) + d]
        }
    }

    /// Adds `v` to `A[i][j]` (`i ≥ j`, inside the band).
    #[inline]
    pub fn add_lower(&mut self, i: usize, j: usize, v: f64) {
        debug_assert!(i >= j && i - j <= self.kd);
        self.data[i * (self.kd + 1) + (i - j)] += v;
    }

    #[inline]
    fn at(&self, i: usize, j: usize) -> f64 {
        self.data[i * (self.kd + 1) + (i - j)]
    }

    /// The trailing principal submatrix starting at `start`.
    pub fn trailing(&self, start: usize) -> Band {
        let n = self.n - start;
        let mut out = Band::zeros(n, self.kd);
        for i in 0..n {
            for d in 0..=self.kd.min(i) {
                out.data[i * (self.kd + 1) + d] = self.at(start + i, start + i - d);
            }
        }
        out
    }

    /// [`Band::trailing`] into `out` (of the right size and bandwidth), without allocating.
    pub fn trailing_into(&self, start: usize, out: &mut Band) {
        assert!(out.n == self.n - start && out.kd == self.kd);
        let w = self.kd + 1;
        out.data.copy_from_slice(&self.data[start * w..]);
        // The first rows of the trailing block have entries left of its first column: zero.
        for i in 0..self.kd.min(out.n) {
            for d in (i + 1)..=self.kd {
                out.data[i * w + d] = 0.0;
            }
        }
    }

    /// Makes `self` a copy of `other` (same size and bandwidth), without allocating.
    pub fn copy_from(&mut self, other: &Band) {
        assert!(self.n == other.n && self.kd == other.kd);
        self.data.copy_from_slice(&other.data);
    }

    /// `y = A x`; each `y_i` the sum over `j` ascending of `A[i][j] x_j` (as with
    /// [`Band::get`], without its branches).
    pub fn mul_vec(&self, x: &[f64], y: &mut [f64]) {
        let kd = self.kd;
        let w = kd + 1;
        for (i, yi) in y.iter_mut().enumerate() {
            let lo = i.saturating_sub(kd);
            let hi = (i + kd + 1).min(self.n);
            let left = (lo..i).map(|j| self.data[i * w + (i - j)] * x[j]);
            let right = (i..hi).map(|j| self.data[j * w + (j - i)] * x[j]);
            *yi = left.chain(right).sum();
        }
    }

    /// The same matrix with rows and columns in reverse order.
    pub fn reversed(&self) -> Band {
        let n = self.n;
        let mut out = Band::zeros(n, self.kd);
        for i in 0..n {
            for d in 0..=self.kd.min(i) {
                // A'[i][i−d] = A[n−1−i][n−1−i+d] = A[n−1−i+d][n−1−i] (symmetric, lower).
                out.data[i * (self.kd + 1) + d] = self.at(n - 1 - i + d, n - 1 - i);
            }
        }
        out
    }

    /// Adds `mu · max(A_ii, floor)` to each diagonal entry (Marquardt damping).
    pub fn damp(&mut self, mu: f64, floor: f64) {
        for i in 0..self.n {
            let k = i * (self.kd + 1);
            self.data[k] += mu * self.data[k].max(floor);
        }
    }

    /// `x = −A⁻¹ g` with the factor `L` this band holds after [`Band::cholesky`]: the Newton
    /// step for the gradient `g`.
    pub fn solve_negated(&self, g: &[f64], x: &mut [f64]) {
        for (x, g) in x.iter_mut().zip(g) {
            *x = -g;
        }
        self.solve(x);
    }

    /// [`Band::damp`] relative to another matrix's diagonal `d` (`diagonal_into`).
    pub fn damp_by(&mut self, mu: f64, d: &[f64], floor: f64) {
        for (i, di) in d.iter().enumerate().take(self.n) {
            self.data[i * (self.kd + 1)] += mu * di.max(floor);
        }
    }

    /// The diagonal into `d`.
    pub fn diagonal_into(&self, d: &mut [f64]) {
        for (i, di) in d.iter_mut().enumerate().take(self.n) {
            *di = self.data[i * (self.kd + 1)];
        }
    }

    /// In-place Cholesky `A = L Lᵀ`; afterwards the band holds `L`.
    ///
    /// Each entry is its sum of products in ascending `k`, one after the other (a chain of
    /// dependent subtractions, latency-bound); four rows of a column are computed side by side
    /// so that four such chains overlap, each in its own order, so the factor is the same to
    /// the bit as one row at a time.
    pub fn cholesky(&mut self) -> Result<(), NotPositiveDefinite> {
        let kd = self.kd;
        let w = kd + 1;
        let n = self.n;
        let d = &mut self.data;
        for j in 0..n {
            let j0 = j.saturating_sub(kd);
            let mut s = d[j * w];
            for k in j0..j {
                let l = d[j * w + (j - k)];
                s -= l * l;
            }
            if s.is_nan() || s <= 0.0 || !s.is_finite() {
                return Err(NotPositiveDefinite(j));
            }
            let ljj = s.sqrt();
            d[j * w] = ljj;
            let iend = (j + kd + 1).min(n);
            // Row i of column j: A[i][j] − Σ_{k0(i) ≤ k < j} L[i][k] L[j][k], k0(i) = i − kd.
            // L[i][k] sits at i·w + (i − k): ascending k is descending offset.
            let mut i = j + 1;
            while i + 4 <= iend {
                let kc = (i + 3).saturating_sub(kd);
                let mut acc = [0.0; 4];
                for (r, a) in acc.iter_mut().enumerate() {
                    let ir = i + r;
                    let mut v = d[ir * w + (ir - j)];
                    // The leading products this row has and the fourth does not.
                    for k in ir.saturating_sub(kd)..kc {
                        v -= d[ir * w + (ir - k)] * d[j * w + (j - k)];
                    }
                    *a = v;
                }
                let m = j - kc;
                let lj = &d[j * w + 1..j * w + 1 + m];
                let row = |r: usize| {
                    let ir = i + r;
                    &d[ir * w + (ir - j + 1)..ir * w + (ir - j + 1) + m]
                };
                let (l0, l1, l2, l3) = (row(0), row(1), row(2), row(3));
                for t in (0..m).rev() {
                    let x = lj[t];
                    acc[0] -= l0[t] * x;
                    acc[1] -= l1[t] * x;
                    acc[2] -= l2[t] * x;
                    acc[3] -= l3[t] * x;
                }
                for (r, a) in acc.iter().enumerate() {
                    let ir = i + r;
                    d[ir * w + (ir - j)] = a / ljj;
                }
                i += 4;
            }
            for i in i..iend {
                let k0 = i.saturating_sub(kd);
                let mut s = d[i * w + (i - j)];
                for k in k0..j {
                    s -= d[i * w + (i - k)] * d[j * w + (j - k)];
                }
                d[i * w + (i - j)] = s / ljj;
            }
        }
        Ok(())
    }

    /// `L[i][j]` of a factored band (`i ≥ j`).
    #[inline]
    pub fn l(&self, i: usize, j: usize) -> f64 {
        if i - j > self.kd {
            0.0
        } else {
            self.at(i, j)
        }
    }

    /// Solves `L Lᵀ x = b` in place, after [`Band::cholesky`].
    pub fn solve(&self, b: &mut [f64]) {
        let kd = self.kd;
        let w = kd + 1;
        for i in 0..self.n {
            let mut s = b[i];
            for k in i.saturating_sub(kd)..i {
                s -= self.data[i * w + (i - k)] * b[k];
            }
            b[i] = s / self.data[i * w];
        }
        for i in (0..self.n).rev() {
            let mut s = b[i];
            for k in (i + 1)..(i + kd + 1).min(self.n) {
                s -= self.data[k * w + (k - i)] * b[k];
            }
            b[i] = s / self.data[i * w];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{DMatrix, DVector};

    fn random_band(n: usize, kd: usize, seed: u64) -> (Band, DMatrix<f64>) {
        // A = Bᵀ B + I with B banded: symmetric positive definite with half-bandwidth kd.
        let mut s = seed;
        let mut rnd = || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((s >> 11) as f64 / (1u64 << 53) as f64) - 0.5
        };
        let mut b = DMatrix::zeros(n, n);
        for i in 0..n {
            for j in i..(i + kd / 2 + 1).min(n) {
                b[(i, j)] = rnd();
            }
        }
        let a = b.transpose() * &b + DMatrix::identity(n, n);
        let mut band = Band::zeros(n, kd);
        for i in 0..n {
            for j in i.saturating_sub(kd)..=i {
                band.add_lower(i, j, a[(i, j)]);
            }
        }
        (band, a)
    }

    #[test]
    fn banded_cholesky_solves_like_dense() {
        for (n, kd) in [(1, 0), (7, 2), (40, 11), (60, 29)] {
            let (mut band, a) = random_band(n, kd, n as u64);
            for i in 0..n {
                for j in 0..n {
                    assert_eq!(
                        band.get(i, j),
                        if i.abs_diff(j) <= kd { a[(i, j)] } else { 0.0 }
                    );
                }
            }
            let rhs = DVector::from_fn(n, |i, _| (i as f64 * 0.37).sin());
            let want = a.clone().cholesky().unwrap().solve(&rhs);
            band.cholesky().unwrap();
            let mut x: Vec<f64> = rhs.iter().copied().collect();
            band.solve(&mut x);
            for i in 0..n {
                assert!(
                    (x[i] - want[i]).abs() < 1e-10 * (1.0 + want[i].abs()),
                    "n={n} i={i}"
                );
            }
        }
    }

    #[test]
    fn reversed_and_trailing_are_permutations() {
        let (band, a) = random_band(20, 5, 3);
        let r = band.reversed();
        let t = band.trailing(8);
        for i in 0..20 {
            for j in 0..20 {
                assert_eq!(r.get(i, j), band.get(19 - i, 19 - j));
            }
        }
        for i in 0..12 {
            for j in 0..12 {
                assert_eq!(
                    t.get(i, j),
                    a[(8 + i, 8 + j)]
                        * if (i as i64 - j as i64).abs() <= 5 {
                            1.0
                        } else {
                            0.0
                        }
                );
            }
        }
    }

    #[test]
    fn mul_vec_is_the_dense_product() {
        let (band, a) = random_band(30, 7, 5);
        let x: Vec<f64> = (0..30).map(|i| (i as f64 * 0.61).cos()).collect();
        let mut y = vec![0.0; 30];
        band.mul_vec(&x, &mut y);
        let want = &a * DVector::from_column_slice(&x);
        for i in 0..30_usize {
            // The same products in the same order as through `get`: equal to the bit.
            let banded: f64 = (0..30)
                .filter(|&j| i.abs_diff(j) <= 7)
                .map(|j| band.get(i, j) * x[j])
                .sum();
            assert_eq!(y[i], banded);
            assert!((y[i] - want[i]).abs() <= 1e-12 * (1.0 + want[i].abs()));
        }
    }

    #[test]
    fn trailing_into_equals_trailing() {
        let (band, _) = random_band(20, 5, 4);
        for start in [0, 3, 8, 17] {
            let mut out = Band::zeros(20 - start, 5);
            out.data.iter_mut().for_each(|x| *x = f64::NAN);
            band.trailing_into(start, &mut out);
            assert_eq!(out, band.trailing(start));
        }
    }

    #[test]
    fn indefinite_matrix_is_refused() {
        let mut b = Band::zeros(2, 1);
        b.add_lower(0, 0, 1.0);
        b.add_lower(1, 0, 2.0);
        b.add_lower(1, 1, 1.0);
        assert_eq!(b.cholesky(), Err(NotPositiveDefinite(1)));
    }
}
