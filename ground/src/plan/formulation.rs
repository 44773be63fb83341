//! The equality-constrained minimum-snap problem of one "family" of axes (x, y, z together,
//! or yaw alone), shared by the closed form ([`super::fast`]) and Clarabel ([`super::qp`]).
//!
//! Unknowns: the interior Bernstein coefficients `b_1..b_{n−1}` of every segment and axis (the
//! end coefficients are the waypoints). Objective, per axis: `Σ_s w_s b_sᵀ Ĥ b_s` with
//! `Ĥ = H / (n)_d²` and `w_s = (T_ref / T_s)^(2d−1)`: the physical cost
//! `∫ (p⁽ᵈ⁾(t))² dt = (n)_d² T_s^−(2d−1) bᵀ Ĥ b` times a constant, scaled to O(1) entries.
//! Rows: fixed end derivatives and continuity of derivatives 1..=r at interior waypoints, each
//! divided by `(n)_j` and by the larger time factor so that its entries are O(1).
//!
//! Ordering (the KKT's, chosen to make it banded): start rows, then per segment its interior
//! coefficients followed by the continuity rows of its end junction, then end rows.

use super::poly::{cost_hessian, falling, forward_difference};

/// One coefficient of a row: `coef · b_{seg,k}`; it varies with `T_seg` as `T_seg^(−texp)`
/// (times a factor the optimum does not see), which the time-allocation gradient uses.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Entry {
    pub seg: usize,
    pub k: usize,
    pub coef: f64,
    pub texp: i32,
}

/// One equality row: `Σ entries = given[axis]`, where `given ∝ T_given_seg^given_texp`.
#[derive(Debug, Clone)]
pub(crate) struct Row {
    pub entries: Vec<Entry>,
    pub given: [f64; 3],
    pub given_seg: usize,
    pub given_texp: i32,
}

/// A fixed τ-derivative at one end: (derivative order j, physical value per axis).
pub(crate) type EndFix = (usize, [f64; 3]);

#[derive(Debug, Clone)]
pub(crate) struct Family {
    pub name: &'static str,
    /// Polynomial order.
    pub n: usize,
    /// Cost derivative order (4: snap, 2: yaw acceleration).
    pub d: usize,
    pub axes: usize,
    pub times: Vec<f64>,
    pub t_ref: f64,
    pub weights: Vec<f64>,
    /// Ĥ, (n+1)² row-major.
    pub hess: Vec<f64>,
    /// Waypoint values per axis, m + 1 of them.
    pub knots: Vec<[f64; 3]>,
    pub rows: Vec<Row>,
    pub var_pos: Vec<usize>,
    pub row_pos: Vec<usize>,
    pub size: usize,
}

impl Family {
    /// Builds the family. `continuity` r, fixed start/end derivatives as physical values.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        name: &'static str,
        n: usize,
        d: usize,
        axes: usize,
        times: &[f64],
        knots: Vec<[f64; 3]>,
        continuity: usize,
        start: &[EndFix],
        end: &[EndFix],
    ) -> Self {
        let m = times.len();
        let t_ref = times.iter().sum::<f64>() / m as f64;
        let weights = times.iter().map(|t| (t_ref / t).powi(2 * d as i32 - 1)).collect();
        let scale = falling(n, d).powi(2);
        let hess = cost_hessian(n, d).into_iter().map(|h| h / scale).collect();
        let nv = n - 1;
        let mut rows = Vec::new();
        let mut row_pos = Vec::new();
        let mut var_pos = vec![0; m * nv];
        let mut pos = 0;
        // Physical derivative j at an end of segment s: (n)_j/T_s^j Σ c_l b_l = v, so the row
        // Σ c_l b_l = v T_s^j / (n)_j has O(1) entries.
        let end_row = |seg: usize, at_end: bool, j: usize, value: &[f64; 3]| {
            let diff = forward_difference(j);
            let entries = diff
                .iter()
                .enumerate()
                .map(|(l, &c)| Entry { seg, k: if at_end { n - j + l } else { l }, coef: c, texp: 0 })
                .collect();
            let f = times[seg].powi(j as i32) / falling(n, j);
            Row {
                entries,
                given: [value[0] * f, value[1] * f, value[2] * f],
                given_seg: seg,
                given_texp: j as i32,
            }
        };
        for (j, v) in start {
            rows.push(end_row(0, false, *j, v));
            row_pos.push(pos);
            pos += 1;
        }
        for s in 0..m {
            for k in 1..n {
                var_pos[s * nv + k - 1] = pos;
                pos += 1;
            }
            if s + 1 < m {
                // (T_J/T_s)^j p_s^(j)(1)/(n)_j = (T_J/T_{s+1})^j p_{s+1}^(j)(0)/(n)_j with
                // T_J the shorter time, so the larger factor is 1.
                let tj = times[s].min(times[s + 1]);
                for j in 1..=continuity {
                    let diff = forward_difference(j);
                    let f0 = (tj / times[s]).powi(j as i32);
                    let f1 = (tj / times[s + 1]).powi(j as i32);
                    let mut entries = Vec::with_capacity(2 * diff.len());
                    for (l, &c) in diff.iter().enumerate() {
                        entries.push(Entry { seg: s, k: n - j + l, coef: f0 * c, texp: j as i32 });
                    }
                    for (l, &c) in diff.iter().enumerate() {
                        entries.push(Entry { seg: s + 1, k: l, coef: -f1 * c, texp: j as i32 });
                    }
                    rows.push(Row { entries, given: [0.0; 3], given_seg: s, given_texp: 0 });
                    row_pos.push(pos);
                    pos += 1;
                }
            }
        }
        for (j, v) in end {
            rows.push(end_row(m - 1, true, *j, v));
            row_pos.push(pos);
            pos += 1;
        }
        Self {
            name,
            n,
            d,
            axes,
            times: times.to_vec(),
            t_ref,
            weights,
            hess,
            knots,
            rows,
            var_pos,
            row_pos,
            size: pos,
        }
    }

    pub fn segments(&self) -> usize {
        self.times.len()
    }

    /// Interior unknowns per axis.
    pub fn unknowns(&self) -> usize {
        self.segments() * (self.n - 1)
    }

    /// Index of interior coefficient k (1..n) of segment s among one axis' unknowns.
    pub fn var(&self, s: usize, k: usize) -> usize {
        s * (self.n - 1) + k - 1
    }

    /// Whether Bernstein index k is an end (known) coefficient.
    pub fn is_end(&self, k: usize) -> bool {
        k == 0 || k == self.n
    }

    /// The known end coefficient k ∈ {0, n} of segment s on `axis`.
    pub fn known(&self, s: usize, k: usize, axis: usize) -> f64 {
        if k == 0 { self.knots[s][axis] } else { self.knots[s + 1][axis] }
    }

    /// Ĥ entry.
    pub fn h(&self, i: usize, j: usize) -> f64 {
        self.hess[i * (self.n + 1) + j]
    }

    /// The linear cost term of interior coefficient k of segment s: `w_s Σ_e Ĥ_ke b_e`
    /// over the two known ends (half the gradient of the cost at x = 0).
    pub fn linear_term(&self, s: usize, k: usize, axis: usize) -> f64 {
        let n = self.n;
        self.weights[s] * (self.h(k, 0) * self.known(s, 0, axis) + self.h(k, n) * self.known(s, n, axis))
    }

    /// The right-hand side of row r with the known end coefficients moved over.
    pub fn row_rhs(&self, r: usize, axis: usize) -> f64 {
        let row = &self.rows[r];
        let mut v = row.given[axis];
        for e in &row.entries {
            if self.is_end(e.k) {
                v -= e.coef * self.known(e.seg, e.k, axis);
            }
        }
        v
    }

    /// Full Bernstein coefficients of segment s on `axis` from the unknowns `x` (one axis).
    pub fn segment_coeffs(&self, x: &[f64], s: usize, axis: usize) -> Vec<f64> {
        let n = self.n;
        let mut b = vec![0.0; n + 1];
        b[0] = self.known(s, 0, axis);
        b[n] = self.known(s, n, axis);
        for k in 1..n {
            b[k] = x[self.var(s, k)];
        }
        b
    }

    /// Physical cost factor: cost = factor · Σ_s w_s bᵀĤb. [unit²/s^(2d−1)]
    pub fn cost_factor(&self) -> f64 {
        falling(self.n, self.d).powi(2) / self.t_ref.powi(2 * self.d as i32 - 1)
    }
}
