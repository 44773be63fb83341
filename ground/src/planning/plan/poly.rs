//! Polynomials on normalised time τ = t / T ∈ [0, 1].
//!
//! The solvers work in the Bernstein basis `B_{k,n}(τ) = C(n,k) τ^k (1 − τ)^(n−k)`: its end
//! coefficients are the end values (`b_0 = p(0)`, `b_n = p(1)`, so waypoints are fixed
//! without a constraint row), the j-th derivative at an end involves only the j + 1
//! coefficients nearest that end (so the KKT system stays narrow-banded) and it is far better
//! conditioned on [0, 1] than the monomial basis. Evaluation uses monomial coefficients
//! (Horner), converted once per segment.

/// Lowest supported polynomial order (degree): snap must not vanish identically.
pub const MIN_ORDER: usize = 5;
/// Highest supported polynomial order (degree).
pub const MAX_ORDER: usize = 11;

/// Binomial coefficient C(n, k) (exact in f64 for the sizes used here).
pub fn binomial(n: usize, k: usize) -> f64 {
    if k > n {
        return 0.0;
    }
    let k = k.min(n - k);
    let mut c = 1.0;
    for i in 0..k {
        c = c * (n - i) as f64 / (i + 1) as f64;
    }
    c.round()
}

/// Falling factorial n (n − 1) … (n − d + 1), i.e. n! / (n − d)!; 0 when d > n.
pub fn falling(n: usize, d: usize) -> f64 {
    if d > n {
        return 0.0;
    }
    (0..d).map(|i| (n - i) as f64).product()
}

/// Weights `c_l` (l = 0..=j) of the j-th forward difference `Δ^j b_i = Σ_l c_l b_{i+l}`.
///
/// The j-th τ-derivative of a degree-n Bernstein polynomial is `(n)_j Σ_i Δ^j b_i B_{i,n−j}`,
/// so at τ = 0 it is `(n)_j Σ_l c_l b_l` and at τ = 1 it is `(n)_j Σ_l c_l b_{n−j+l}`.
pub fn forward_difference(j: usize) -> Vec<f64> {
    (0..=j)
        .map(|l| {
            let sign = if (j - l).is_multiple_of(2) { 1.0 } else { -1.0 };
            sign * binomial(j, l)
        })
        .collect()
}

/// `(−1)^(j−l) C(j, l)`, for j, l ≤ [`MAX_ORDER`]: [`forward_difference`]`(j)[l]` from a
/// table, for code that needs single weights often (0 outside the table or for l > j).
pub fn forward_difference_weight(j: usize, l: usize) -> f64 {
    const SIZE: usize = MAX_ORDER + 1;
    // Pascal's triangle with alternating signs, exact integers.
    const TABLE: [[f64; SIZE]; SIZE] = {
        let mut c = [[0i64; SIZE]; SIZE];
        let mut table = [[0.0; SIZE]; SIZE];
        let mut j = 0;
        while j < SIZE {
            let mut l = 0;
            while l <= j {
                c[j][l] = if l == 0 || l == j { 1 } else { c[j - 1][l - 1] + c[j - 1][l] };
                let sign = if (j - l) % 2 == 0 { 1 } else { -1 };
                table[j][l] = (sign * c[j][l]) as f64;
                l += 1;
            }
            j += 1;
        }
        table
    };
    TABLE.get(j).and_then(|row| row.get(l)).copied().unwrap_or(0.0)
}

/// Values of the degree-n Bernstein basis at τ, written to `out[0..=n]`.
pub fn bernstein_values(n: usize, tau: f64, out: &mut [f64]) {
    out[0] = 1.0;
    let s = 1.0 - tau;
    // De Casteljau-style recurrence: stable for τ in [0, 1], no binomials needed.
    for deg in 1..=n {
        out[deg] = tau * out[deg - 1];
        for k in (1..deg).rev() {
            out[k] = s * out[k] + tau * out[k - 1];
        }
        out[0] *= s;
    }
}

/// Weights `w_k` (k = 0..=n) such that the j-th τ-derivative at τ is `Σ_k w_k b_k`.
pub fn bernstein_derivative_weights(n: usize, j: usize, tau: f64) -> Vec<f64> {
    let mut w = vec![0.0; n + 1];
    if j > n {
        return w;
    }
    let m = n - j;
    let mut basis = vec![0.0; m + 1];
    bernstein_values(m, tau, &mut basis);
    let diff = forward_difference(j);
    let scale = falling(n, j);
    for (i, &bi) in basis.iter().enumerate() {
        for (l, &cl) in diff.iter().enumerate() {
            w[i + l] += scale * bi * cl;
        }
    }
    w
}

/// Hessian `H` ((n+1)², row-major) with `∫₀¹ (d^d p / dτ^d)² dτ = bᵀ H b` for Bernstein
/// coefficients b of degree n.
///
/// Built as `(n)_d² D_dᵀ G D_d` with D_d the d-th forward difference and G the Gram matrix
/// of the degree-(n−d) Bernstein basis, `G_ij = C(m,i) C(m,j) / ((2m+1) C(2m,i+j))`: all
/// small rationals, so no cancellation (the monomial route loses digits at order 11).
pub fn cost_hessian(n: usize, d: usize) -> Vec<f64> {
    let size = n + 1;
    let mut h = vec![0.0; size * size];
    if d > n {
        return h;
    }
    let m = n - d;
    let diff = forward_difference(d);
    let scale = falling(n, d).powi(2);
    for i in 0..=m {
        for j in 0..=m {
            let g = binomial(m, i) * binomial(m, j) / ((2 * m + 1) as f64 * binomial(2 * m, i + j));
            for (l1, &c1) in diff.iter().enumerate() {
                for (l2, &c2) in diff.iter().enumerate() {
                    h[(i + l1) * size + (j + l2)] += scale * g * c1 * c2;
                }
            }
        }
    }
    h
}

/// Monomial coefficients `a` (`p(τ) = Σ_j a_j τ^j`) of a Bernstein polynomial.
pub fn bernstein_to_monomial(b: &[f64]) -> Vec<f64> {
    BasisChange::new(b.len() - 1).apply(b)
}

/// The Bernstein → monomial matrix of one order, computed once and applied to many
/// segments: `M_jk = C(n,k) C(n−k, j−k) (−1)^(j−k)` for j ≥ k.
#[derive(Debug, Clone)]
pub struct BasisChange {
    n: usize,
    m: Vec<f64>,
}

impl BasisChange {
    pub fn new(n: usize) -> Self {
        let mut m = vec![0.0; (n + 1) * (n + 1)];
        for k in 0..=n {
            let ck = binomial(n, k);
            for j in k..=n {
                let sign = if (j - k).is_multiple_of(2) { 1.0 } else { -1.0 };
                m[j * (n + 1) + k] = ck * sign * binomial(n - k, j - k);
            }
        }
        Self { n, m }
    }

    /// [`Self::apply`] into `out` (length n + 1), without allocating.
    pub fn apply_into(&self, b: &[f64], out: &mut [f64]) {
        let size = self.n + 1;
        for (j, o) in out.iter_mut().enumerate().take(size) {
            let row = &self.m[j * size..j * size + j + 1];
            *o = row.iter().zip(b).map(|(m, b)| m * b).sum();
        }
    }

    /// Monomial coefficients of Bernstein coefficients `b` (length n + 1).
    pub fn apply(&self, b: &[f64]) -> Vec<f64> {
        let size = self.n + 1;
        (0..size)
            .map(|j| {
                let row = &self.m[j * size..j * size + j + 1];
                row.iter().zip(b).map(|(m, b)| m * b).sum()
            })
            .collect()
    }
}

/// τ-derivatives 0..D of the monomial polynomial `a` at τ, by repeated synthetic division
/// (Horner for all derivatives at once, O(n·D)).
pub fn monomial_derivatives<const D: usize>(a: &[f64], tau: f64) -> [f64; D] {
    let mut out = [0.0; D];
    let Some((&last, rest)) = a.split_last() else {
        return out;
    };
    if D == 0 {
        return out;
    }
    out[0] = last;
    for &ak in rest.iter().rev() {
        for d in (1..D).rev() {
            out[d] = out[d] * tau + out[d - 1];
        }
        out[0] = out[0] * tau + ak;
    }
    // out[d] holds p⁽ᵈ⁾/d!.
    let mut fact = 1.0;
    for (d, o) in out.iter_mut().enumerate().skip(1) {
        fact *= d as f64;
        *o *= fact;
    }
    out
}

/// The j-th τ-derivative of Bernstein coefficients `b` at τ = 0 and τ = 1.
pub fn bernstein_end_derivative(b: &[f64], j: usize) -> (f64, f64) {
    let n = b.len() - 1;
    if j > n {
        return (0.0, 0.0);
    }
    let diff = forward_difference(j);
    let scale = falling(n, j);
    let at0: f64 = diff.iter().enumerate().map(|(l, c)| c * b[l]).sum();
    let at1: f64 = diff.iter().enumerate().map(|(l, c)| c * b[n - j + l]).sum();
    (scale * at0, scale * at1)
}

/// `bᵀ H b` for a row-major square `h`.
pub fn quad_form(h: &[f64], b: &[f64]) -> f64 {
    let n = b.len();
    let mut s = 0.0;
    for i in 0..n {
        let row = &h[i * n..(i + 1) * n];
        let hi: f64 = row.iter().zip(b).map(|(x, y)| x * y).sum();
        s += b[i] * hi;
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn binomials_and_falling() {
        assert_eq!(binomial(11, 5), 462.0);
        assert_eq!(binomial(7, 0), 1.0);
        assert_eq!(binomial(3, 4), 0.0);
        assert_eq!(falling(7, 4), 840.0);
        assert_eq!(falling(3, 4), 0.0);
        assert_eq!(forward_difference(3), vec![-1.0, 3.0, -3.0, 1.0]);
        for j in 0..=MAX_ORDER {
            for (l, &c) in forward_difference(j).iter().enumerate() {
                assert_eq!(forward_difference_weight(j, l), c);
            }
            assert_eq!(forward_difference_weight(j, j + 1), 0.0);
        }
    }

    #[test]
    fn bernstein_partition_of_unity_and_conversion() {
        let mut v = vec![0.0; 12];
        bernstein_values(11, 0.3, &mut v);
        assert!((v.iter().sum::<f64>() - 1.0).abs() < 1e-15);
        // B_{2,4}(τ) = 6 τ² (1 − τ)² = 6τ² − 12τ³ + 6τ⁴.
        let a = bernstein_to_monomial(&[0.0, 0.0, 1.0, 0.0, 0.0]);
        assert_eq!(a, vec![0.0, 0.0, 6.0, -12.0, 6.0]);
    }

    #[test]
    fn derivative_weights_match_monomial() {
        let b = [0.3, -1.0, 2.0, 0.5, 4.0, -2.0, 1.0, 0.25];
        let a = bernstein_to_monomial(&b);
        for &tau in &[0.0, 0.17, 0.5, 1.0] {
            let d: [f64; 5] = monomial_derivatives(&a, tau);
            for (j, dj) in d.iter().enumerate() {
                let w = bernstein_derivative_weights(7, j, tau);
                let v: f64 = w.iter().zip(&b).map(|(x, y)| x * y).sum();
                assert!((v - dj).abs() < 1e-9 * (1.0 + dj.abs()), "j={j} τ={tau}");
            }
        }
        let (d0, d1) = bernstein_end_derivative(&b, 3);
        let m0: [f64; 4] = monomial_derivatives(&a, 0.0);
        let m1: [f64; 4] = monomial_derivatives(&a, 1.0);
        assert!((d0 - m0[3]).abs() < 1e-9 && (d1 - m1[3]).abs() < 1e-9);
    }

    #[test]
    fn hessian_matches_monomial_integral() {
        // Independent: ∫ (p⁽⁴⁾)² for p = τ⁷ is (7·6·5·4)² ∫ τ⁶ = 840² / 7.
        let n = 7;
        let mut b = vec![0.0; n + 1];
        b[n] = 1.0; // τ⁷ in Bernstein is e_n.
        let h = cost_hessian(n, 4);
        assert!((quad_form(&h, &b) - 840.0f64.powi(2) / 7.0).abs() < 1e-8);
        // Cubics have no snap: p = τ³ has Bernstein coefficients C(k,3)/C(7,3).
        let cubic: Vec<f64> = (0..=n).map(|k| binomial(k, 3) / binomial(n, 3)).collect();
        assert!(quad_form(&h, &cubic).abs() < 1e-9);
    }
}
