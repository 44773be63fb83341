//! Banded LU with partial pivoting (the LAPACK `gbtrf`/`gbtrs` scheme).
//!
//! The minimum-snap KKT system, ordered segment by segment, is banded with a half-bandwidth
//! fixed by the polynomial order and continuity (7 for order 7, C⁴): factoring costs
//! O(N·kl·(kl+ku)) and solving O(N·(kl+ku)), linear in the number of segments. It is
//! symmetric but indefinite, hence LU with row pivoting rather than Cholesky.

/// A square band matrix being assembled. Row i stores columns `i−kl ..= i+kl+ku` (the
/// extra `kl` columns hold the fill-in of pivoting).
#[derive(Debug, Clone)]
pub struct BandMatrix {
    n: usize,
    kl: usize,
    ku: usize,
    width: usize,
    data: Vec<f64>,
}

/// The factorisation `P A = L U` of a [`BandMatrix`].
#[derive(Debug, Clone)]
pub struct BandLu {
    n: usize,
    kl: usize,
    ku: usize,
    width: usize,
    /// U, in the same row windows as [`BandMatrix`].
    upper: Vec<f64>,
    /// Multipliers of elimination step j at `j*kl .. j*kl+kl` (not permuted afterwards).
    lower: Vec<f64>,
    pivots: Vec<usize>,
}

/// A pivot below the singularity threshold.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Singular {
    /// Elimination step (row of the ordered system) where it happened.
    pub index: usize,
}

impl BandMatrix {
    /// An n×n zero matrix with lower/upper half-bandwidths kl, ku.
    pub fn zeros(n: usize, kl: usize, ku: usize) -> Self {
        let width = 2 * kl + ku + 1;
        Self { n, kl, ku, width, data: vec![0.0; n * width] }
    }

    #[inline]
    fn index(&self, i: usize, j: usize) -> usize {
        i * self.width + (j + self.kl - i)
    }

    /// Adds `v` to entry (i, j); entries outside the declared band are a caller bug.
    pub fn add(&mut self, i: usize, j: usize, v: f64) {
        debug_assert!(j + self.kl >= i && j <= i + self.ku && i < self.n && j < self.n);
        let k = self.index(i, j);
        self.data[k] += v;
    }

    /// y = A x (on the unfactored matrix).
    #[cfg(test)]
    pub fn mul(&self, x: &[f64], y: &mut [f64]) {
        for (i, yi) in y.iter_mut().enumerate().take(self.n) {
            let lo = i.saturating_sub(self.kl);
            let hi = (i + self.ku).min(self.n - 1);
            let mut s = 0.0;
            for (j, xj) in x.iter().enumerate().take(hi + 1).skip(lo) {
                s += self.data[self.index(i, j)] * xj;
            }
            *yi = s;
        }
    }

    /// Factors in place. A pivot with magnitude ≤ `rel_tol · max|A|` is reported singular.
    pub fn factor(self, rel_tol: f64) -> Result<BandLu, Singular> {
        let Self { n, kl, ku, width, mut data } = self;
        let amax = data.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let tiny = rel_tol * amax;
        let mut lower = vec![0.0; n * kl];
        let mut pivots = vec![0; n];
        let at = |i: usize, j: usize| i * width + (j + kl - i);
        for j in 0..n {
            let last = (j + kl).min(n - 1);
            let mut p = j;
            let mut best = data[at(j, j)].abs();
            for q in j + 1..=last {
                let v = data[at(q, j)].abs();
                if v > best {
                    best = v;
                    p = q;
                }
            }
            if best.is_nan() || best <= tiny {
                return Err(Singular { index: j });
            }
            pivots[j] = p;
            let cmax = (j + kl + ku).min(n - 1);
            if p != j {
                for c in j..=cmax {
                    data.swap(at(j, c), at(p, c));
                }
            }
            if cmax == j {
                continue; // last row: nothing below or to the right
            }
            let pivot = data[at(j, j)];
            let (head, tail) = data.split_at_mut((j + 1) * width);
            let row_j = &head[at(j, j + 1)..=at(j, cmax)];
            for q in j + 1..=last {
                let off = at(q, j) - (j + 1) * width;
                let l = tail[off] / pivot;
                tail[off] = 0.0;
                lower[j * kl + (q - j - 1)] = l;
                if l != 0.0 {
                    let row_q = &mut tail[off + 1..off + 1 + (cmax - j)];
                    for (x, &u) in row_q.iter_mut().zip(row_j) {
                        *x -= l * u;
                    }
                }
            }
        }
        Ok(BandLu { n, kl, ku, width, upper: data, lower, pivots })
    }
}

impl BandLu {
    /// Solves `A X = B` in place for `R` right-hand sides stored row by row (`b[i][r]`): one
    /// pass over the factors serves them all.
    pub fn solve_many<const R: usize>(&self, b: &mut [[f64; R]]) {
        let (n, kl, w) = (self.n, self.kl, self.width);
        for j in 0..n {
            let p = self.pivots[j];
            if p != j {
                b.swap(j, p);
            }
            let last = (j + kl).min(n - 1);
            let (head, tail) = b.split_at_mut(j + 1);
            let bj = head[j];
            let l = &self.lower[j * kl..j * kl + (last - j)];
            for (lv, row) in l.iter().zip(tail.iter_mut()) {
                for r in 0..R {
                    row[r] -= lv * bj[r];
                }
            }
        }
        for j in (0..n).rev() {
            let cmax = (j + kl + self.ku).min(n - 1);
            let base = j * w + kl - j;
            let row = &self.upper[base + j + 1..base + cmax + 1];
            let mut acc = [0.0; R];
            for (u, xs) in row.iter().zip(&b[j + 1..=cmax]) {
                for r in 0..R {
                    acc[r] += u * xs[r];
                }
            }
            let diag = self.upper[base + j];
            for r in 0..R {
                b[j][r] = (b[j][r] - acc[r]) / diag;
            }
        }
    }

    /// Solves `A x = b` in place (one right-hand side; the planner uses [`Self::solve_many`]).
    #[cfg(test)]
    pub fn solve_in_place(&self, b: &mut [f64]) {
        let (n, kl, w) = (self.n, self.kl, self.width);
        for j in 0..n {
            let p = self.pivots[j];
            if p != j {
                b.swap(j, p);
            }
            let bj = b[j];
            if bj != 0.0 {
                let last = (j + kl).min(n - 1);
                let l = &self.lower[j * kl..j * kl + (last - j)];
                for (x, &lv) in b[j + 1..=last].iter_mut().zip(l) {
                    *x -= lv * bj;
                }
            }
        }
        for j in (0..n).rev() {
            let cmax = (j + kl + self.ku).min(n - 1);
            let base = j * w + kl - j;
            let row = &self.upper[base + j + 1..base + cmax + 1];
            let s: f64 = row.iter().zip(&b[j + 1..=cmax]).map(|(u, x)| u * x).sum();
            b[j] = (b[j] - s) / self.upper[base + j];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn solves_a_banded_system_needing_pivots() {
        // Tridiagonal-ish with zero diagonal (pivoting required), compared with a dense solve.
        let n = 9;
        let (kl, ku) = (2, 2);
        let mut a = BandMatrix::zeros(n, kl, ku);
        let mut dense = nalgebra::DMatrix::<f64>::zeros(n, n);
        for i in 0..n {
            for j in i.saturating_sub(kl)..=(i + ku).min(n - 1) {
                let v = if i == j { 0.0 } else { 1.0 + ((i * 7 + j * 3) % 5) as f64 };
                a.add(i, j, v);
                dense[(i, j)] = v;
            }
        }
        let b: Vec<f64> = (0..n).map(|i| (i as f64).sin()).collect();
        let mut y = vec![0.0; n];
        let lu = a.clone().factor(1e-14).expect("regular");
        let mut x = b.clone();
        lu.solve_in_place(&mut x);
        a.mul(&x, &mut y);
        for i in 0..n {
            assert!((y[i] - b[i]).abs() < 1e-12);
        }
        let xd = dense.lu().solve(&nalgebra::DVector::from_vec(b)).unwrap();
        for i in 0..n {
            assert!((x[i] - xd[i]).abs() < 1e-12);
        }
    }

    #[test]
    fn solves_many_right_hand_sides_at_once() {
        let n = 12;
        let mut a = BandMatrix::zeros(n, 3, 3);
        for i in 0..n {
            for j in i.saturating_sub(3)..=(i + 3).min(n - 1) {
                a.add(i, j, if i == j { 0.5 } else { 1.0 / (1 + i + 2 * j) as f64 });
            }
        }
        let lu = a.factor(1e-14).unwrap();
        let cols: Vec<Vec<f64>> =
            (0..3).map(|r| (0..n).map(|i| ((i * (r + 1)) as f64).cos()).collect()).collect();
        let mut many: Vec<[f64; 3]> = (0..n).map(|i| [cols[0][i], cols[1][i], cols[2][i]]).collect();
        lu.solve_many(&mut many);
        for (r, col) in cols.iter().enumerate() {
            let mut x = col.clone();
            lu.solve_in_place(&mut x);
            for i in 0..n {
                assert!((x[i] - many[i][r]).abs() < 1e-14);
            }
        }
    }

    #[test]
    fn reports_singular() {
        let mut a = BandMatrix::zeros(3, 1, 1);
        a.add(0, 0, 1.0);
        a.add(1, 1, 0.0);
        a.add(2, 2, 1.0);
        assert_eq!(a.factor(1e-14).unwrap_err(), Singular { index: 1 });
    }
}
