//! The Clarabel path: the same equality-constrained problem plus sampled inequalities
//! (corridor, speed and acceleration limits), refined until a dense check passes.
//!
//! All three axes are stacked in one QP because corridor and norm limits couple them.
//! Per-axis limits and the corridor are linear rows; Euclidean limits are second-order cones
//! `‖v(τ)‖ ≤ v_max`. Sampled bounds are tightened by a small margin so the solution between
//! samples converges from inside; where the dense check still finds a violation, its location
//! becomes a new sample, for a bounded number of re-solves.

use super::formulation::Family;
use super::poly::{bernstein_derivative_weights, bernstein_values};
use super::problem::{LimitNorm, PlanError, PlanRequest, Validated};
use super::trajectory::{Trajectory, refined_maxima};
use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, SolverStatus, SupportedConeT};
use nalgebra::Vector3;

/// What a sample constrains.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Kind {
    Corridor,
    Speed,
    Accel,
}

impl Kind {
    fn name(self) -> &'static str {
        match self {
            Kind::Corridor => "corridor",
            Kind::Speed => "speed limit",
            Kind::Accel => "acceleration limit",
        }
    }

    fn unit(self) -> &'static str {
        match self {
            Kind::Corridor => "m",
            Kind::Speed => "m/s",
            Kind::Accel => "m/s²",
        }
    }
}

#[derive(Debug, Clone, Copy)]
struct Sample {
    seg: usize,
    tau: f64,
    kind: Kind,
}

/// Two unit vectors orthogonal to `u` (unit).
pub(crate) fn orthonormal_pair(u: Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
    let i = u.iamin();
    let mut a = Vector3::zeros();
    a[i] = 1.0;
    let e1 = u.cross(&a).normalize();
    (e1, u.cross(&e1))
}

/// A sparse row under construction: (column, value) pairs.
type SparseRow = Vec<(usize, f64)>;

struct Builder<'a> {
    fam: &'a Family,
    nu: usize,
    rows: Vec<SparseRow>,
    b: Vec<f64>,
}

impl Builder<'_> {
    fn push(&mut self, row: SparseRow, b: f64) {
        self.rows.push(row);
        self.b.push(b);
    }

    /// The interior part (row) and known part (constant) of `Σ_axis c[axis] Σ_k w_k b_k` on
    /// segment s.
    fn linear(&self, s: usize, w: &[f64], c: [f64; 3]) -> (SparseRow, f64) {
        let f = self.fam;
        let mut row = Vec::with_capacity(3 * (f.n - 1));
        let mut constant = 0.0;
        for (axis, &ca) in c.iter().enumerate() {
            if ca == 0.0 {
                continue;
            }
            constant += ca * (w[0] * f.known(s, 0, axis) + w[f.n] * f.known(s, f.n, axis));
            for (k, wk) in w.iter().enumerate().take(f.n).skip(1) {
                row.push((axis * self.nu + f.var(s, k), ca * wk));
            }
        }
        (row, constant)
    }
}

fn negate(row: &SparseRow) -> SparseRow {
    row.iter().map(|&(c, v)| (c, -v)).collect()
}

/// Solves the position family with Clarabel; returns the unknowns per axis.
pub(crate) fn solve(req: &PlanRequest, v: &Validated, fam: &Family) -> Result<Vec<Vec<f64>>, PlanError> {
    let s = &req.settings;
    let m = fam.segments();
    let mut samples = Vec::new();
    let kinds: Vec<Kind> = [
        req.corridor.map(|_| Kind::Corridor),
        req.limits.max_speed_mps.map(|_| Kind::Speed),
        req.limits.max_accel_mps2.map(|_| Kind::Accel),
    ]
    .into_iter()
    .flatten()
    .collect();
    for seg in 0..m {
        for k in 0..s.samples_per_segment {
            let tau = (k as f64 + 0.5) / s.samples_per_segment as f64;
            for &kind in &kinds {
                samples.push(Sample { seg, tau, kind });
            }
        }
    }
    for refinement in 0..=s.max_refinements {
        let x = solve_once(req, v, fam, &samples)?;
        let violations = check(req, v, fam, &x);
        let Some(worst) =
            violations.iter().max_by(|a, b| (a.value / a.bound).total_cmp(&(b.value / b.bound)))
        else {
            return Ok(x);
        };
        if refinement == s.max_refinements {
            return Err(PlanError::NotConverged {
                what: worst.sample.kind.name(),
                unit: worst.sample.kind.unit(),
                refinements: refinement,
                value: worst.value,
                bound: worst.bound,
                segment: worst.sample.seg,
            });
        }
        samples.extend(violations.iter().map(|v| v.sample));
    }
    unreachable!("the loop returns on its last iteration")
}

struct Violation {
    sample: Sample,
    value: f64,
    bound: f64,
}

fn bound_of(req: &PlanRequest, kind: Kind) -> f64 {
    match kind {
        Kind::Corridor => req.corridor.map_or(f64::INFINITY, |c| c.half_width_m),
        Kind::Speed => req.limits.max_speed_mps.unwrap_or(f64::INFINITY),
        Kind::Accel => req.limits.max_accel_mps2.unwrap_or(f64::INFINITY),
    }
}

/// A checked quantity as a function of τ.
type Quantity<'a> = Box<dyn Fn(f64) -> f64 + 'a>;

/// Dense check of every inequality on the solution `x`.
fn check(req: &PlanRequest, v: &Validated, fam: &Family, x: &[Vec<f64>]) -> Vec<Violation> {
    let s = &req.settings;
    let points = s.check_points_per_segment;
    let traj = trajectory_of(v, fam, x);
    let mut out = Vec::new();
    let per_axis = req.limits.norm == LimitNorm::PerAxis;
    for (i, seg) in traj.segments().iter().enumerate() {
        let w0 = v.waypoints[i];
        let u = (v.waypoints[i + 1] - w0).normalize();
        let (e1, e2) = orthonormal_pair(u);
        // Each quantity: (kind, f(τ)).
        let mut quantities: Vec<(Kind, Quantity<'_>)> = Vec::new();
        if req.corridor.is_some() {
            quantities.push((
                Kind::Corridor,
                Box::new(move |t| {
                    let d = seg.position(t) - w0;
                    e1.dot(&d).abs().max(e2.dot(&d).abs())
                }),
            ));
        }
        for (kind, limit) in
            [(Kind::Speed, req.limits.max_speed_mps), (Kind::Accel, req.limits.max_accel_mps2)]
        {
            if limit.is_none() {
                continue;
            }
            let pick = move |t: f64| {
                let (vel, acc) = seg.kinematics(t);
                if kind == Kind::Speed { vel } else { acc }
            };
            if per_axis {
                quantities.push((kind, Box::new(move |t| pick(t).amax())));
            } else {
                quantities.push((kind, Box::new(move |t| pick(t).norm())));
            }
        }
        for (kind, f) in &quantities {
            let bound = bound_of(req, *kind);
            let limit = bound * (1.0 + s.constraint_tolerance_rel);
            let sampled: Vec<f64> = (0..=points).map(|k| f(k as f64 / points as f64)).collect();
            for (tau, value) in refined_maxima(f.as_ref(), points, |k| sampled[k], limit) {
                if value > limit {
                    out.push(Violation { sample: Sample { seg: i, tau, kind: *kind }, value, bound });
                }
            }
        }
    }
    out
}

/// A trajectory (constant yaw) from the position unknowns, for checking.
pub(crate) fn trajectory_of(v: &Validated, fam: &Family, x: &[Vec<f64>]) -> Trajectory {
    let coeffs = (0..fam.segments())
        .map(|s| {
            [
                fam.segment_coeffs(&x[0], s, 0),
                fam.segment_coeffs(&x[1], s, 1),
                fam.segment_coeffs(&x[2], s, 2),
                vec![0.0; fam.n + 1],
            ]
        })
        .collect();
    Trajectory::from_bernstein(v.order, &v.times, coeffs, v.waypoints.clone())
}

fn solve_once(
    req: &PlanRequest,
    v: &Validated,
    fam: &Family,
    samples: &[Sample],
) -> Result<Vec<Vec<f64>>, PlanError> {
    let st = &req.settings;
    let n = fam.n;
    let nu = fam.unknowns();
    let nx = 3 * nu;
    // Objective ½xᵀPx + qᵀx = Σ w_s bᵀĤb + const (upper triangle of P).
    let (mut pi, mut pj, mut pv) = (Vec::new(), Vec::new(), Vec::new());
    let mut q = vec![0.0; nx];
    for axis in 0..3 {
        for s in 0..fam.segments() {
            let w = fam.weights[s];
            for k1 in 1..n {
                let c1 = axis * nu + fam.var(s, k1);
                q[c1] = 2.0 * fam.linear_term(s, k1, axis);
                for k2 in k1..n {
                    pi.push(c1);
                    pj.push(axis * nu + fam.var(s, k2));
                    pv.push(2.0 * w * fam.h(k1, k2));
                }
            }
        }
    }
    // Column scaling 1/√w_s: the cost weights span (T_max/T_min)⁷, and Clarabel's static
    // regularisation then costs ~1e-9 m of accuracy; scaled, every P block is O(1).
    let col_scale: Vec<f64> = (0..nx).map(|c| 1.0 / fam.weights[(c % nu) / (n - 1)].sqrt()).collect();
    for ((v, &i), &j) in pv.iter_mut().zip(&pi).zip(&pj) {
        *v *= col_scale[i] * col_scale[j];
    }
    for (qi, c) in q.iter_mut().zip(&col_scale) {
        *qi *= c;
    }
    let p = CscMatrix::new_from_triplets(nx, nx, pi, pj, pv);
    let mut bld = Builder { fam, nu, rows: Vec::new(), b: Vec::new() };
    for axis in 0..3 {
        for (r, row) in fam.rows.iter().enumerate() {
            let sparse = row
                .entries
                .iter()
                .filter(|e| !fam.is_end(e.k))
                .map(|e| (axis * nu + fam.var(e.seg, e.k), e.coef))
                .collect();
            bld.push(sparse, fam.row_rhs(r, axis));
        }
    }
    let n_eq = bld.rows.len();
    let shrink = 1.0 - st.constraint_margin_rel;
    let euclid = req.limits.norm == LimitNorm::Euclidean;
    let mut socs = Vec::new();
    let mut tau_buf = vec![0.0; n + 1];
    for smp in samples {
        let bound = bound_of(req, smp.kind) * shrink;
        match smp.kind {
            Kind::Corridor => {
                let w0 = v.waypoints[smp.seg];
                let u = (v.waypoints[smp.seg + 1] - w0).normalize();
                let (e1, e2) = orthonormal_pair(u);
                bernstein_values(n, smp.tau, &mut tau_buf);
                for e in [e1, e2] {
                    let (row, c) = bld.linear(smp.seg, &tau_buf, [e.x, e.y, e.z]);
                    let c = c - e.dot(&w0);
                    // |row·x + c| ≤ δ as two rows of b − Ax ≥ 0.
                    bld.push(row.clone(), bound - c);
                    bld.push(negate(&row), bound + c);
                }
            }
            Kind::Speed | Kind::Accel => {
                let j = if smp.kind == Kind::Speed { 1 } else { 2 };
                let scale = fam.times[smp.seg].powi(-j);
                let w: Vec<f64> = bernstein_derivative_weights(n, j as usize, smp.tau)
                    .into_iter()
                    .map(|x| x * scale)
                    .collect();
                if euclid {
                    socs.push((smp.seg, w, bound));
                } else {
                    for axis in 0..3 {
                        let mut c = [0.0; 3];
                        c[axis] = 1.0;
                        let (row, k) = bld.linear(smp.seg, &w, c);
                        bld.push(row.clone(), bound - k);
                        bld.push(negate(&row), bound + k);
                    }
                }
            }
        }
    }
    let n_lin = bld.rows.len() - n_eq;
    for (seg, w, bound) in &socs {
        // s = (bound, v) ∈ SOC: the first row is constant, then s_axis = v_axis = row·x + k.
        bld.push(Vec::new(), *bound);
        for axis in 0..3 {
            let mut c = [0.0; 3];
            c[axis] = 1.0;
            let (row, k) = bld.linear(*seg, w, c);
            bld.push(negate(&row), k);
        }
    }
    let (mut ai, mut aj, mut av) = (Vec::new(), Vec::new(), Vec::new());
    for (r, row) in bld.rows.iter().enumerate() {
        for &(c, val) in row {
            ai.push(r);
            aj.push(c);
            av.push(val * col_scale[c]);
        }
    }
    let a = CscMatrix::new_from_triplets(bld.rows.len(), nx, ai, aj, av);
    let mut cones = vec![SupportedConeT::ZeroConeT(n_eq)];
    if n_lin > 0 {
        cones.push(SupportedConeT::NonnegativeConeT(n_lin));
    }
    cones.extend(std::iter::repeat_n(SupportedConeT::SecondOrderConeT(4), socs.len()));
    // Equality-only: the cross-check of the closed form, to ~1e-10 m. With inequalities the
    // dense check tolerates 1e-6 relative, and the deep refinement would triple the run time.
    let equality_only = samples.is_empty();
    let tol = if equality_only { st.solver_tolerance } else { st.constrained_solver_tolerance };
    let defaults = DefaultSettings::<f64>::default();
    let settings = DefaultSettings {
        verbose: false,
        max_iter: st.solver_max_iterations,
        tol_gap_abs: tol,
        tol_gap_rel: tol,
        tol_feas: tol,
        tol_ktratio: tol.max(1e-10),
        reduced_tol_gap_abs: tol.max(1e-8),
        reduced_tol_gap_rel: tol.max(1e-8),
        reduced_tol_feas: tol.max(1e-8),
        // The default refinement stops at 1e-13 relative: ~1e-9 m off the exact optimum.
        iterative_refinement_reltol: if equality_only { 1e-16 } else { defaults.iterative_refinement_reltol },
        iterative_refinement_abstol: if equality_only { 1e-16 } else { defaults.iterative_refinement_abstol },
        iterative_refinement_max_iter: if equality_only { 30 } else { 10 },
        // Our column scaling already balances P; Clarabel's own equilibration on top of it
        // loses a factor ~50 in accuracy on chains with uneven segment times.
        equilibrate_enable: false,
        ..defaults
    };
    let mut solver = DefaultSolver::new(&p, &q, &a, &bld.b, &cones, settings)
        .map_err(|e| PlanError::Solver(e.to_string()))?;
    solver.solve();
    match solver.solution.status {
        SolverStatus::Solved | SolverStatus::AlmostSolved => {}
        other => return Err(PlanError::Solver(format!("{other:?}"))),
    }
    let x: Vec<f64> = solver.solution.x.iter().zip(&col_scale).map(|(y, c)| y * c).collect();
    Ok((0..3).map(|a| x[a * nu..(a + 1) * nu].to_vec()).collect())
}
