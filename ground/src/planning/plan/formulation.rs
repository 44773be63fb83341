//! The equality-constrained minimum-snap problem of one "family" of axes (x, y, z together,
//! or yaw alone), shared by the closed forms ([`Family::solve_equalities`], [`super::fast`])
//! and Clarabel ([`super::qp`]).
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

use super::band::StreamingLu;
use super::fast::FamilySolution;
use super::poly::{cost_hessian, falling, forward_difference_weight};
use super::problem::PlanError;

/// Relative pivot threshold below which the KKT system is called singular.
const PIVOT_REL_TOL: f64 = 1e-13;

/// One coefficient of a row: `coef · b_{seg,k}`; it varies with `T_seg` as `T_seg^(−texp)`
/// (times a factor the optimum does not see), which the time-allocation gradient uses.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Entry {
    pub seg: usize,
    pub k: usize,
    pub coef: f64,
    pub texp: i32,
}

/// The coefficients of one row: a j-th forward difference `Σ_l c_l b_l` at the end of one
/// segment and/or the start of the next, each side scaled. Generated on demand rather than
/// stored, so building a long chain allocates nothing per row.
#[derive(Debug, Clone, Copy)]
pub(crate) struct RowEntries {
    /// Polynomial order.
    n: usize,
    /// Order of the difference (and of the derivative the row constrains).
    j: usize,
    /// Segment and scale of the side at a segment's end (coefficients n − j ..= n).
    at_end: Option<(usize, f64)>,
    /// Segment and scale of the side at a segment's start (coefficients 0 ..= j).
    at_start: Option<(usize, f64)>,
    texp: i32,
}

impl RowEntries {
    /// The entries, end side first: `c_l = (−1)^(j−l) C(j, l)` times the side's scale.
    pub fn iter(&self) -> impl Iterator<Item = Entry> + '_ {
        let (n, j, texp) = (self.n, self.j, self.texp);
        let weight = move |l: usize| forward_difference_weight(j, l);
        let end_side = self.at_end.into_iter().flat_map(move |(seg, scale)| {
            (0..=j).map(move |l| Entry { seg, k: n - j + l, coef: scale * weight(l), texp })
        });
        let start_side = self.at_start.into_iter().flat_map(move |(seg, scale)| {
            (0..=j).map(move |l| Entry { seg, k: l, coef: scale * weight(l), texp })
        });
        end_side.chain(start_side)
    }
}

/// One equality row: `Σ entries = given[axis]`, where `given ∝ T_given_seg^given_texp`.
#[derive(Debug, Clone)]
pub(crate) struct Row {
    pub entries: RowEntries,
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
        let row_count = start.len() + m.saturating_sub(1) * continuity + end.len();
        let mut rows = Vec::with_capacity(row_count);
        let mut row_pos = Vec::with_capacity(row_count);
        let mut var_pos = vec![0; m * nv];
        let mut pos = 0;
        // Physical derivative j at an end of segment s: (n)_j/T_s^j Σ c_l b_l = v, so the row
        // Σ c_l b_l = v T_s^j / (n)_j has O(1) entries.
        let end_row = |seg: usize, at_end: bool, j: usize, value: &[f64; 3]| {
            let side = Some((seg, 1.0));
            let (at_end, at_start) = if at_end { (side, None) } else { (None, side) };
            let entries = RowEntries { n, j, at_end, at_start, texp: 0 };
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
                    let f0 = (tj / times[s]).powi(j as i32);
                    let f1 = (tj / times[s + 1]).powi(j as i32);
                    let entries = RowEntries {
                        n,
                        j,
                        at_end: Some((s, f0)),
                        at_start: Some((s + 1, -f1)),
                        texp: j as i32,
                    };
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
        for e in row.entries.iter() {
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

    /// [`Self::segment_coeffs`] into `out` (length n + 1), without allocating.
    pub fn segment_coeffs_into(&self, x: &[f64], s: usize, axis: usize, out: &mut [f64]) {
        let n = self.n;
        out[0] = self.known(s, 0, axis);
        out[n] = self.known(s, n, axis);
        for k in 1..n {
            out[k] = x[self.var(s, k)];
        }
    }

    /// Solves the equality-constrained QP (every axis together) by a streaming banded LU of
    /// its KKT system: each segment's block is assembled, eliminated and forward-substituted
    /// while in cache, so the cost stays linear in the number of segments with a small
    /// constant.
    pub fn solve_equalities(&self) -> Result<FamilySolution, PlanError> {
        if self.axes == 1 { self.solve_streamed::<1>() } else { self.solve_streamed::<3>() }
    }

    fn solve_streamed<const R: usize>(&self) -> Result<FamilySolution, PlanError> {
        let (n, m) = (self.n, self.segments());
        let singular = |e: super::band::Singular| PlanError::Singular { family: self.name, row: e.index };
        // Symmetric diagonal scaling D K D, in closed form: the cost weights span
        // (T_max/T_min)^7 over the segments, and unscaled the LU loses ~1e-7 of accuracy on
        // long chains. Unknowns of segment s: 1/√(w_s Ĥ_max), so every scaled Hessian block
        // is the same Ĥ/Ĥ_max (largest entry 1); rows: 1/max|entry|.
        let h_max = (1..n).map(|k| self.h(k, k)).fold(0.0f64, f64::max);
        let var_scale: Vec<f64> = self.weights.iter().map(|w| 1.0 / (w * h_max).sqrt()).collect();
        let hess_scaled: Vec<f64> = self.hess.iter().map(|h| h / h_max).collect();
        let mut bw = n.saturating_sub(2);
        let row_scale: Vec<f64> = self
            .rows
            .iter()
            .zip(&self.row_pos)
            .map(|(row, &rp)| {
                let mut largest = 0.0f64;
                for e in row.entries.iter().filter(|e| !self.is_end(e.k)) {
                    largest = largest.max((e.coef * var_scale[e.seg]).abs());
                    bw = bw.max(rp.abs_diff(self.var_pos[self.var(e.seg, e.k)]));
                }
                if largest > 0.0 { 1.0 / largest } else { 1.0 }
            })
            .collect();
        // Segment s's block (its unknowns, then its rows) starts at `first(s)`; assembling it
        // reaches into the next segment's unknowns, so the window spans two blocks.
        let first = |s: usize| if s < m { self.var_pos[self.var(s, 1)] } else { self.size };
        let widest = (0..m).map(|s| first(s + 1) - first(s)).max().unwrap_or(0);
        let mut lu = StreamingLu::<R>::new(self.size, bw, bw, bw + first(0) + 2 * widest + 1, PIVOT_REL_TOL);
        let mut next_row = 0;
        for s in 0..m {
            let ds = var_scale[s];
            // The segment's unknowns are consecutive in the ordering.
            let base = self.var_pos[self.var(s, 1)];
            debug_assert_eq!(self.var_pos[self.var(s, n - 1)], base + n - 2);
            for k1 in 1..n {
                let p1 = base + k1 - 1;
                lu.add_row(p1, base, &hess_scaled[k1 * (n + 1) + 1..(k1 + 1) * (n + 1) - 1]);
                let mut b = [0.0; R];
                for (axis, v) in b.iter_mut().enumerate() {
                    *v = -self.linear_term(s, k1, axis) * ds;
                }
                lu.add_rhs(p1, b);
            }
            // The rows ordered inside this block: start rows, the end junction, end rows.
            let complete = first(s + 1);
            while next_row < self.rows.len() && self.row_pos[next_row] < complete {
                let (rp, dr) = (self.row_pos[next_row], row_scale[next_row]);
                let row = &self.rows[next_row];
                // The right-hand side as in `row_rhs`, every axis in the same pass.
                let mut b = [0.0; R];
                b.copy_from_slice(&row.given[..R]);
                for e in row.entries.iter() {
                    if self.is_end(e.k) {
                        for (axis, v) in b.iter_mut().enumerate() {
                            *v -= e.coef * self.known(e.seg, e.k, axis);
                        }
                    } else {
                        let vp = self.var_pos[self.var(e.seg, e.k)];
                        let v = e.coef * dr * var_scale[e.seg];
                        lu.add(rp, vp, v);
                        lu.add(vp, rp, v);
                    }
                }
                lu.add_rhs(rp, b.map(|v| v * dr));
                next_row += 1;
            }
            lu.advance(complete).map_err(singular)?;
        }
        let solution = lu.finish().map_err(singular)?;
        let axes = self.axes.min(R);
        // (Not `vec![…; axes]`: clones would drop the reserved capacity.)
        let mut x: Vec<Vec<f64>> = (0..axes).map(|_| Vec::with_capacity(self.unknowns())).collect();
        for (positions, ds) in self.var_pos.chunks(n - 1).zip(&var_scale) {
            for &p in positions {
                for (xa, v) in x.iter_mut().zip(solution[p]) {
                    xa.push(v * ds);
                }
            }
        }
        let mut mu: Vec<Vec<f64>> = (0..axes).map(|_| Vec::with_capacity(self.rows.len())).collect();
        for (&p, dr) in self.row_pos.iter().zip(&row_scale) {
            for (ma, v) in mu.iter_mut().zip(solution[p]) {
                ma.push(v * dr);
            }
        }
        if !x.iter().chain(&mu).flatten().all(|v| v.is_finite()) {
            return Err(PlanError::Singular { family: self.name, row: 0 });
        }
        Ok(FamilySolution { x, mu })
    }

    /// Physical cost factor: cost = factor · Σ_s w_s bᵀĤb. [unit²/s^(2d−1)]
    pub fn cost_factor(&self) -> f64 {
        falling(self.n, self.d).powi(2) / self.t_ref.powi(2 * self.d as i32 - 1)
    }
}
