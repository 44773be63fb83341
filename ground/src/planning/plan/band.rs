//! Banded LU with partial pivoting (the LAPACK `gbtrf`/`gbtrs` scheme).
//!
//! The minimum-snap KKT system, ordered segment by segment, is banded with a half-bandwidth
//! fixed by the polynomial order and continuity (7 for order 7, C⁴): factoring costs
//! O(N·kl·(kl+ku)) and solving O(N·(kl+ku)), linear in the number of segments. It is
//! symmetric but indefinite, hence LU with row pivoting rather than Cholesky.
//!
//! Two forms: [`BandMatrix`] assembles the whole matrix, then factors it, then solves;
//! [`StreamingLu`] does the same arithmetic in one pass, eliminating rows as soon as they are
//! assembled. On long chains the cost is memory traffic, not arithmetic, so the streaming form
//! keeps only a small window of unfinished rows (cache resident), stores U compactly and
//! applies the multipliers to the right-hand sides at once instead of storing L.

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

/// Banded LU with partial pivoting, assembled, factored and forward-substituted in one pass,
/// for `R` right-hand sides at once.
///
/// Usage: [`Self::add`] entries and [`Self::add_rhs`] values of rows in any order within the
/// window, declare with [`Self::advance`] that every row below some index is final (each
/// elimination step whose pivot candidates are all final then runs), and [`Self::finish`]
/// with the back substitution. Rows may be added to only from the next elimination step on
/// and at most `window` rows beyond it.
#[derive(Debug, Clone)]
pub struct StreamingLu<const R: usize> {
    n: usize,
    kl: usize,
    ku: usize,
    /// Row width of the working window: columns `i−kl ..= i+kl+ku` (pivoting fill-in).
    width: usize,
    /// Window rows − 1 (a power of two, so row i lives in slot `i & mask`).
    mask: usize,
    window: Vec<f64>,
    /// Per window slot, the rightmost column its row may have a nonzero in (at least the
    /// row's own index): elimination and storage stop there rather than at the band edge.
    reach: Vec<usize>,
    /// Finished rows of U, concatenated: row j holds columns `j ..= j + span[j] − 1`.
    upper: Vec<f64>,
    span: Vec<u32>,
    rhs: Vec<[f64; R]>,
    /// The next elimination step (every row above it is finished).
    next: usize,
    /// Largest magnitude added so far, the scale of the singularity threshold.
    largest: f64,
    rel_tol: f64,
}

impl<const R: usize> StreamingLu<R> {
    /// An n×n system with lower/upper half-bandwidths kl, ku whose assembly reaches at most
    /// `window` rows past the next elimination step. A pivot with magnitude
    /// ≤ `rel_tol · (largest |value| added so far)` is reported singular.
    pub fn new(n: usize, kl: usize, ku: usize, window: usize, rel_tol: f64) -> Self {
        let width = 2 * kl + ku + 1;
        let slots = window.max(kl + 1).next_power_of_two();
        Self {
            n,
            kl,
            ku,
            width,
            mask: slots - 1,
            window: vec![0.0; slots * width],
            reach: (0..slots).collect(),
            // The widest U possible, reserved (not touched) so that it never reallocates.
            upper: Vec::with_capacity(n * (kl + ku + 1)),
            span: Vec::with_capacity(n),
            rhs: vec![[0.0; R]; n],
            next: 0,
            largest: 0.0,
            rel_tol,
        }
    }

    #[inline]
    fn slot(&self, i: usize, j: usize) -> usize {
        (i & self.mask) * self.width + (j + self.kl - i)
    }

    /// Adds `v` to entry (i, j); entries outside the band or the window are a caller bug.
    #[inline]
    pub fn add(&mut self, i: usize, j: usize, v: f64) {
        debug_assert!(i >= self.next && i <= self.next + self.mask, "row {i} outside the window");
        debug_assert!(j + self.kl >= i && j <= i + self.ku && i < self.n && j < self.n);
        let k = self.slot(i, j);
        self.window[k] += v;
        let reach = &mut self.reach[i & self.mask];
        *reach = (*reach).max(j);
        self.largest = self.largest.max(v.abs());
    }

    /// Adds `values` to entries (i, j0), (i, j0 + 1), …: [`Self::add`] for a run of a row.
    #[inline]
    pub fn add_row(&mut self, i: usize, j0: usize, values: &[f64]) {
        let Some(last) = (j0 + values.len()).checked_sub(1) else { return };
        debug_assert!(i >= self.next && i <= self.next + self.mask, "row {i} outside the window");
        debug_assert!(j0 + self.kl >= i && last <= i + self.ku && i < self.n && last < self.n);
        let k = self.slot(i, j0);
        let mut largest = self.largest;
        for (a, &v) in self.window[k..k + values.len()].iter_mut().zip(values) {
            *a += v;
            largest = largest.max(v.abs());
        }
        self.largest = largest;
        let reach = &mut self.reach[i & self.mask];
        *reach = (*reach).max(last);
    }

    /// Adds `v` to the right-hand sides of row i (same window rule as [`Self::add`]).
    #[inline]
    pub fn add_rhs(&mut self, i: usize, v: [f64; R]) {
        debug_assert!(i >= self.next && i < self.n);
        for (b, v) in self.rhs[i].iter_mut().zip(v) {
            *b += v;
        }
    }

    /// Declares rows `< complete` final and runs every elimination step that only needs them.
    pub fn advance(&mut self, complete: usize) -> Result<(), Singular> {
        while self.next < self.n && (self.next + self.kl).min(self.n - 1) < complete {
            self.eliminate_next()?;
        }
        Ok(())
    }

    fn eliminate_next(&mut self) -> Result<(), Singular> {
        let (n, kl, mask) = (self.n, self.kl, self.mask);
        let j = self.next;
        let last = (j + kl).min(n - 1);
        let mut pivot_row = j;
        let mut best = self.window[self.slot(j, j)].abs();
        for q in j + 1..=last {
            let v = self.window[self.slot(q, j)].abs();
            if v > best {
                best = v;
                pivot_row = q;
            }
        }
        if best.is_nan() || best <= self.rel_tol * self.largest {
            return Err(Singular { index: j });
        }
        let head = self.slot(j, j);
        if pivot_row != j {
            let other = self.slot(pivot_row, j);
            let len = self.reach[j & mask].max(self.reach[pivot_row & mask]) - j + 1;
            // Different slots, so the two runs are disjoint.
            let (low, high) = (head.min(other), head.max(other));
            let (left, right) = self.window.split_at_mut(high);
            left[low..low + len].swap_with_slice(&mut right[..len]);
            self.reach.swap(j & mask, pivot_row & mask);
            self.rhs.swap(j, pivot_row);
        }
        // Fill-in keeps every reach within j + kl + ku, inside the row's slot.
        let span = self.reach[j & mask] - j + 1;
        let u_start = self.upper.len();
        // Row j is finished: move it out, which also clears its slot for row j + slots
        // (left of column j it is zero already).
        self.upper.extend(self.window[head..head + span].iter_mut().map(std::mem::take));
        self.span.push(span as u32);
        // A reciprocal multiply rather than a division per row (as LAPACK's getf2 does).
        let inverse_pivot = 1.0 / self.upper[u_start];
        let bj = self.rhs[j];
        for q in j + 1..=last {
            let at = self.slot(q, j);
            let l = self.window[at] * inverse_pivot;
            self.window[at] = 0.0;
            if l != 0.0 {
                let u = &self.upper[u_start + 1..];
                for (x, &uc) in self.window[at + 1..at + span].iter_mut().zip(u) {
                    *x -= l * uc;
                }
                for (b, v) in self.rhs[q].iter_mut().zip(bj) {
                    *b -= l * v;
                }
                let reach = &mut self.reach[q & mask];
                *reach = (*reach).max(j + span - 1);
            }
        }
        self.reach[j & mask] = j + mask + 1;
        self.next += 1;
        Ok(())
    }

    /// Finishes the elimination and back-substitutes: the solutions, row by row (`x[i][r]`).
    pub fn finish(mut self) -> Result<Vec<[f64; R]>, Singular> {
        self.advance(self.n)?;
        let mut x = self.rhs;
        let mut end = self.upper.len();
        for (j, &span) in self.span.iter().enumerate().rev() {
            let start = end - span as usize;
            let row = &self.upper[start..end];
            end = start;
            let mut acc = [0.0; R];
            for (u, xs) in row[1..].iter().zip(&x[j + 1..]) {
                for r in 0..R {
                    acc[r] += u * xs[r];
                }
            }
            for r in 0..R {
                x[j][r] = (x[j][r] - acc[r]) / row[0];
            }
        }
        Ok(x)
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

    /// The same pseudo-random band system through both forms, added in row order with the
    /// window declared complete a few rows at a time.
    #[test]
    fn streaming_matches_two_pass_with_pivoting() {
        let n = 40;
        let (kl, ku) = (3, 2);
        let value = |i: usize, j: usize| {
            if i == j && i.is_multiple_of(3) { 0.0 } else { ((i * 13 + j * 7) % 11) as f64 - 5.0 }
        };
        let mut two_pass = BandMatrix::zeros(n, kl, ku);
        let mut streamed = StreamingLu::<2>::new(n, kl, ku, kl + 8, 1e-14);
        let b: Vec<[f64; 2]> = (0..n).map(|i| [(i as f64).sin(), (i as f64 * 0.3).cos()]).collect();
        for block in (0..n).step_by(4) {
            for (i, &bi) in b.iter().enumerate().take(n).skip(block).take(4) {
                for j in i.saturating_sub(kl)..=(i + ku).min(n - 1) {
                    two_pass.add(i, j, value(i, j));
                    streamed.add(i, j, value(i, j));
                }
                streamed.add_rhs(i, bi);
            }
            streamed.advance(block + 4).unwrap();
        }
        let mut expected = b.clone();
        let mut product = vec![0.0; n];
        two_pass.clone().factor(1e-14).unwrap().solve_many(&mut expected);
        let x = streamed.finish().unwrap();
        for r in 0..2 {
            let column: Vec<f64> = x.iter().map(|v| v[r]).collect();
            two_pass.mul(&column, &mut product);
            for i in 0..n {
                assert!((product[i] - b[i][r]).abs() < 1e-11, "residual row {i}");
                assert!((x[i][r] - expected[i][r]).abs() < 1e-11, "row {i}");
            }
        }
    }

    #[test]
    fn streaming_reports_singular() {
        let mut a = StreamingLu::<1>::new(3, 1, 1, 4, 1e-14);
        a.add(0, 0, 1.0);
        a.add(2, 2, 1.0);
        assert_eq!(a.finish().unwrap_err(), Singular { index: 1 });
    }
}
