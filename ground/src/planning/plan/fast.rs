//! The equality-only fast path: the KKT system of [`Family`] solved in closed form.
//!
//! In the segment-interleaved ordering the KKT matrix is banded (half-bandwidth
//! max(n − 2, 2r − 1), independent of the number of segments), so one banded LU costs O(m) and
//! serves every axis of the family (x, y, z share the matrix; only right-hand sides differ).

use super::band::BandMatrix;
use super::formulation::Family;
use super::problem::PlanError;

/// Relative pivot threshold below which the KKT system is called singular.
const PIVOT_REL_TOL: f64 = 1e-13;

/// The optimum of one family: unknowns per axis (in [`Family::var`] order) and the
/// multipliers of its rows (half the Lagrange multipliers of `f + λᵀ(Ax − c)`).
#[derive(Debug, Clone)]
pub(crate) struct FamilySolution {
    pub x: Vec<Vec<f64>>,
    pub mu: Vec<Vec<f64>>,
}

/// Half-bandwidth of the ordered KKT matrix.
fn bandwidth(f: &Family) -> usize {
    let mut bw = f.n.saturating_sub(2);
    for (r, row) in f.rows.iter().enumerate() {
        for e in row.entries.iter().filter(|e| !f.is_end(e.k)) {
            bw = bw.max(f.row_pos[r].abs_diff(f.var_pos[f.var(e.seg, e.k)]));
        }
    }
    bw
}

/// Solves the family's equality-constrained QP: factor once, solve every axis together.
pub(crate) fn solve_family(f: &Family) -> Result<FamilySolution, PlanError> {
    let n = f.n;
    let bw = bandwidth(f);
    // Symmetric diagonal scaling D K D, in closed form: the cost weights span
    // (T_max/T_min)^7 over the segments, and unscaled the LU loses ~1e-7 of accuracy on long
    // chains. Variables: 1/√(w_s Ĥ_max), so every Hessian block is O(1); rows: 1/max|entry|.
    let h_max = (1..n).map(|k| f.h(k, k)).fold(0.0f64, f64::max);
    let mut d = vec![0.0; f.size];
    for s in 0..f.segments() {
        let ds = 1.0 / (f.weights[s] * h_max).sqrt();
        for k in 1..n {
            d[f.var_pos[f.var(s, k)]] = ds;
        }
    }
    for (r, row) in f.rows.iter().enumerate() {
        let m = row
            .entries
            .iter()
            .filter(|e| !f.is_end(e.k))
            .map(|e| (e.coef * d[f.var_pos[f.var(e.seg, e.k)]]).abs())
            .fold(0.0f64, f64::max);
        d[f.row_pos[r]] = if m > 0.0 { 1.0 / m } else { 1.0 };
    }
    let mut kkt = BandMatrix::zeros(f.size, bw, bw);
    for s in 0..f.segments() {
        let w = f.weights[s];
        for k1 in 1..n {
            let p1 = f.var_pos[f.var(s, k1)];
            for k2 in 1..n {
                let p2 = f.var_pos[f.var(s, k2)];
                kkt.add(p1, p2, w * f.h(k1, k2) * d[p1] * d[p2]);
            }
        }
    }
    for (r, row) in f.rows.iter().enumerate() {
        let rp = f.row_pos[r];
        for e in row.entries.iter().filter(|e| !f.is_end(e.k)) {
            let vp = f.var_pos[f.var(e.seg, e.k)];
            let v = e.coef * d[rp] * d[vp];
            kkt.add(rp, vp, v);
            kkt.add(vp, rp, v);
        }
    }
    let lu = kkt.factor(PIVOT_REL_TOL).map_err(|e| PlanError::Singular { family: f.name, row: e.index })?;
    // Right-hand sides row by row, all axes together (yaw uses the first slot only).
    let axes = f.axes;
    let mut rhs = vec![[0.0; 3]; f.size];
    for s in 0..f.segments() {
        for k in 1..n {
            let p = f.var_pos[f.var(s, k)];
            for (axis, v) in rhs[p].iter_mut().enumerate().take(axes) {
                *v = -f.linear_term(s, k, axis) * d[p];
            }
        }
    }
    for r in 0..f.rows.len() {
        let p = f.row_pos[r];
        for (axis, v) in rhs[p].iter_mut().enumerate().take(axes) {
            *v = f.row_rhs(r, axis) * d[p];
        }
    }
    lu.solve_many(&mut rhs);
    for (x, di) in rhs.iter_mut().zip(&d) {
        for v in x.iter_mut() {
            *v *= di;
        }
    }
    if !rhs.iter().flatten().all(|v| v.is_finite()) {
        return Err(PlanError::Singular { family: f.name, row: 0 });
    }
    let pick =
        |positions: &[usize], axis: usize| -> Vec<f64> { positions.iter().map(|&p| rhs[p][axis]).collect() };
    Ok(FamilySolution {
        x: (0..axes).map(|a| pick(&f.var_pos, a)).collect(),
        mu: (0..axes).map(|a| pick(&f.row_pos, a)).collect(),
    })
}
