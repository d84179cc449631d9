//! Eigenvalue problems of the exact model's non-symmetric matrices: balancing and a Schur form
//! that converges where nalgebra's default stops short.

use nalgebra::{Complex, DMatrix, Schur};

/// Powers of two d with D⁻¹ A D balanced (each coordinate's row and column of similar size,
/// as LAPACK's gebal does): exact in floating point, and it makes the eigenvectors well-conditioned.
pub fn balance(a: &DMatrix<f64>) -> Vec<f64> {
    let n = a.nrows();
    let mut d = vec![1.0f64; n];
    for _ in 0..64 {
        let mut changed = false;
        for i in 0..n {
            let (mut column, mut row) = (0.0, 0.0);
            for j in (0..n).filter(|&j| j != i) {
                column += (a[(j, i)] * d[i] / d[j]).abs();
                row += (a[(i, j)] * d[j] / d[i]).abs();
            }
            if column == 0.0 || row == 0.0 {
                continue;
            }
            let f = (row / column).sqrt().log2().round().exp2();
            if f != 1.0 && (column * f + row / f) < 0.95 * (column + row) {
                d[i] *= f;
                changed = true;
            }
        }
        if !changed {
            break;
        }
    }
    d
}

/// The complex Schur form of `a`. nalgebra deflates a subdiagonal entry once it is below eps
/// times its neighbours on the diagonal; at machine epsilon that never happens for some matrices
/// (b0h with its 216 Maxwell branches, whose eigenvalues span five decades), so looser eps are
/// tried in turn. Callers check what they need of the result (a reconstruction, a residual).
///
/// QR iteration takes two to three sweeps per eigenvalue where it converges, so each rung but the
/// last gets 4n sweeps: a rung that stalls used to spend 50n of them first (b0h: 1.1 to 2.3 s
/// each, five sixths of the linear engine's set-up and of `modes`, for the 1e-12 rung to succeed
/// in 0.35 s, #34).
pub fn schur(a: DMatrix<Complex<f64>>) -> Option<Schur<Complex<f64>, nalgebra::Dyn>> {
    let n = a.nrows().max(10);
    let rungs = [f64::EPSILON, 1e-14, 1e-13, 1e-12, 1e-11, 1e-10];
    rungs.iter().enumerate().find_map(|(k, &eps)| {
        let sweeps = if k + 1 == rungs.len() { 50 * n } else { 4 * n };
        Schur::try_new(a.clone(), eps, sweeps)
    })
}

/// The eigenvalues of `a`, from the Schur form of its balanced matrix; `None` if it did not
/// converge.
pub fn eigenvalues(a: &DMatrix<f64>) -> Option<Vec<Complex<f64>>> {
    let n = a.nrows();
    let d = balance(a);
    let balanced = DMatrix::from_fn(n, n, |i, j| Complex::new(a[(i, j)] * d[j] / d[i], 0.0));
    let (_, t) = schur(balanced)?.unpack();
    Some((0..n).map(|k| t[(k, k)]).collect())
}
