//! The exact discrete model in modal coordinates, so that a tick costs O(n) for the state.
//!
//! A_d = V Λ V⁻¹ with Λ diagonal: complex-conjugate pairs (each kept once: x = 2 Re(v z)) and real
//! eigenvalues, for any damping, not only proportional. With s the modal state stored as real
//! numbers (pair real parts, pair imaginary parts, real modes), a tick is
//! y = C_m s (the outputs read at the tick start) and then, mode by mode, z ← λ z + (V⁻¹ B_d u).
//! The outputs are whatever rows the caller asks for (the mounts' wrench deviations and the
//! coordinates for the motion), folded into C_m = C V once.
//!
//! The eigenvectors come from the complex Schur form A_d = Q T Q* of the balanced matrix by
//! back-substitution in T. Repeated eigenvalues of a symmetric layout are fine (rings of identical
//! mounts have condition numbers below 1e3); when the eigenvectors are ill-conditioned (a defective
//! or nearly defective matrix) the modal form would lose accuracy: [`ModalForm::new`] then refuses
//! with the reason, and the caller keeps the dense form.

use nalgebra::{Complex, DMatrix, DVector};

/// Largest condition number ‖V‖·‖V⁻¹‖ (Frobenius) accepted: round-off grows with it.
const MAX_CONDITION: f64 = 1e6;
/// Largest relative error of V Λ V⁻¹ against A_d accepted.
const MAX_RECONSTRUCTION_ERROR: f64 = 1e-11;
/// Outputs are computed in blocks of this many rows, each block's sums held in registers (two
/// AVX-512 or four AVX2 registers) over all the modal state; the rows are padded to it.
const BLOCK: usize = 16;
/// A modal amplitude below this is set to zero. A mode left alone decays geometrically into
/// subnormal numbers, where every operation costs about a hundred times more (b0 ran 4× slower
/// in the 10 s after its chirp ended); 1e-200 of anything is nothing physical.
pub const FLUSH_BELOW: f64 = 1e-200;

/// A_d, B_d and the output rows in modal coordinates, with the modal state.
#[derive(Debug, Clone)]
pub struct ModalForm {
    /// Complex-conjugate pairs (kept once) and real modes.
    pairs: usize,
    reals: usize,
    /// λ of each pair (re, im) and of each real mode.
    pair_re: Vec<f64>,
    pair_im: Vec<f64>,
    real: Vec<f64>,
    /// V⁻¹ B_d, input component-major: `[c][k]` at `c * modes + k` (pairs re, pairs im, reals).
    input: Vec<f64>,
    /// C_m over the real modal state, in blocks of [`BLOCK`] rows: block b's coefficients of
    /// state entry j at `(b * modes + j) * BLOCK`, rows padded with zeros.
    output: Vec<f64>,
    padded: usize,
    /// Modal state: pairs re, pairs im, reals.
    state: Vec<f64>,
    /// V (2n × 2n, with the pairs' conjugate columns) and V⁻¹, for the physical state.
    v: DMatrix<Complex<f64>>,
    w: DMatrix<Complex<f64>>,
    /// Condition number of V.
    pub condition: f64,
}

impl ModalForm {
    /// The modal form of x ← `ad` x + `bd` u with outputs `c` x, or why it would not be accurate.
    pub fn new(
        ad: &DMatrix<f64>,
        bd: &DMatrix<f64>,
        c: &DMatrix<f64>,
    ) -> Result<ModalForm, String> {
        let n2 = ad.nrows();
        // Positions and velocities differ in scale by ω: decompose the balanced D⁻¹ A_d D.
        let d = balance(ad);
        let balanced = DMatrix::from_fn(n2, n2, |i, j| ad[(i, j)] * d[j] / d[i]);
        let a = balanced.map(|v| Complex::new(v, 0.0));
        let scale = balanced.amax().max(f64::MIN_POSITIVE);
        let schur = nalgebra::Schur::try_new(a.clone(), f64::EPSILON, 100 * n2.max(10))
            .ok_or("the Schur decomposition did not converge")?;
        let (q, t) = schur.unpack();

        // Eigenvectors of the upper-triangular T, column k for T's k-th diagonal entry.
        let tiny = f64::EPSILON * scale;
        let mut y = DMatrix::<Complex<f64>>::zeros(n2, n2);
        for k in 0..n2 {
            y[(k, k)] = Complex::new(1.0, 0.0);
            let lambda = t[(k, k)];
            for i in (0..k).rev() {
                let mut sum = Complex::new(0.0, 0.0);
                for j in i + 1..=k {
                    sum += t[(i, j)] * y[(j, k)];
                }
                let mut d = t[(i, i)] - lambda;
                if d.norm() < tiny {
                    d = Complex::new(tiny, 0.0);
                }
                y[(i, k)] = -sum / d;
            }
        }
        let vectors = q * y;

        // One of each conjugate pair (Im λ > 0), then the real modes.
        let real_tol = 1e-9;
        let (mut pairs, mut conjugates, mut reals) = (Vec::new(), 0, Vec::new());
        for k in 0..n2 {
            let lambda = t[(k, k)];
            if lambda.im.abs() <= real_tol * lambda.norm().max(f64::MIN_POSITIVE) {
                reals.push(k);
            } else if lambda.im > 0.0 {
                pairs.push(k);
            } else {
                conjugates += 1;
            }
        }
        if conjugates != pairs.len() {
            return Err(format!(
                "{} eigenvalues above the real axis but {conjugates} below",
                pairs.len()
            ));
        }
        // V with exact conjugate columns, so that x = 2 Re(v z) holds to round-off.
        let (p, r) = (pairs.len(), reals.len());
        let mut v = DMatrix::<Complex<f64>>::zeros(n2, n2);
        let mut lambdas = Vec::with_capacity(n2);
        for (slot, &k) in pairs.iter().enumerate() {
            let column = unit_column(&vectors, k);
            v.set_column(p + slot, &column.map(|z| z.conj()));
            v.set_column(slot, &column);
            lambdas.push(t[(k, k)]);
        }
        lambdas.extend(pairs.iter().map(|&k| t[(k, k)].conj()));
        for (slot, &k) in reals.iter().enumerate() {
            // Real up to round-off once its largest entry is made real.
            let column = unit_column(&vectors, k).map(|z| Complex::new(z.re, 0.0));
            v.set_column(2 * p + slot, &column);
            lambdas.push(Complex::new(t[(k, k)].re, 0.0));
        }
        let w = v
            .clone()
            .try_inverse()
            .ok_or("the eigenvectors are linearly dependent")?;
        let condition = v.norm() * w.norm();
        if condition.is_nan() || condition > MAX_CONDITION {
            return Err(format!(
                "the eigenvectors are ill-conditioned (condition number {condition:.1e}, limit {MAX_CONDITION:.0e})"
            ));
        }
        // Each eigenvalue once more as the two-sided Rayleigh quotient w A v / w v, accurate to
        // second order in the eigenvectors' errors: an eigenvalue's error turns into a phase
        // drift that grows with every tick, the eigenvectors' only into a constant one.
        let av = &a * &v;
        for (k, lambda) in lambdas.iter_mut().enumerate() {
            let quotient = (w.row(k) * av.column(k))[(0, 0)] / (w.row(k) * v.column(k))[(0, 0)];
            *lambda = if k < 2 * p {
                quotient
            } else {
                Complex::new(quotient.re, 0.0)
            };
        }
        for k in 0..p {
            lambdas[p + k] = lambdas[k].conj();
        }
        let rebuilt = &v * DMatrix::from_diagonal(&DVector::from_vec(lambdas.clone())) * &w;
        let error = (rebuilt - &a).map(|z| z.norm()).max() / scale;
        if error.is_nan() || error > MAX_RECONSTRUCTION_ERROR {
            return Err(format!(
                "V Λ V⁻¹ differs from A_d by {error:.1e} (relative; limit {MAX_RECONSTRUCTION_ERROR:.0e})"
            ));
        }

        // Back from the balanced coordinates: A_d = (D V) Λ (W D⁻¹).
        let v = DMatrix::from_fn(n2, n2, |i, j| v[(i, j)] * d[i]);
        let w = DMatrix::from_fn(n2, n2, |i, j| w[(i, j)] / d[j]);
        let modes = 2 * p + r;
        let b = &w * bd.map(|v| Complex::new(v, 0.0));
        let mut input = vec![0.0; bd.ncols() * modes];
        for col in 0..bd.ncols() {
            let row = &mut input[col * modes..(col + 1) * modes];
            for k in 0..p {
                row[k] = b[(k, col)].re;
                row[p + k] = b[(k, col)].im;
            }
            for k in 0..r {
                row[2 * p + k] = b[(2 * p + k, col)].re;
            }
        }
        let cm = c.map(|v| Complex::new(v, 0.0)) * &v;
        let outputs = c.nrows();
        let padded = outputs.div_ceil(BLOCK) * BLOCK;
        let mut output = vec![0.0; padded * modes];
        let at = |o: usize, j: usize| ((o / BLOCK) * modes + j) * BLOCK + o % BLOCK;
        for o in 0..outputs {
            for k in 0..p {
                // y = 2 Re(c z) = 2 (c.re z.re − c.im z.im)
                output[at(o, k)] = 2.0 * cm[(o, k)].re;
                output[at(o, p + k)] = -2.0 * cm[(o, k)].im;
            }
            for k in 0..r {
                output[at(o, 2 * p + k)] = cm[(o, 2 * p + k)].re;
            }
        }
        Ok(ModalForm {
            pairs: p,
            reals: r,
            pair_re: lambdas[..p].iter().map(|l| l.re).collect(),
            pair_im: lambdas[..p].iter().map(|l| l.im).collect(),
            real: lambdas[2 * p..].iter().map(|l| l.re).collect(),
            input,
            output,
            padded,
            state: vec![0.0; modes],
            v,
            w,
            condition,
        })
    }

    /// Padded length of the output buffer [`step`](Self::step) fills.
    pub fn output_len(&self) -> usize {
        self.padded
    }

    /// Reads the outputs of the current state into `y` (at least [`output_len`](Self::output_len)
    /// long; the first `outputs` entries are the rows asked for), then advances the state by one
    /// tick with input `u`. Returns whether the state is still finite. No allocation.
    pub fn step(&mut self, u: &[f64], y: &mut [f64]) -> bool {
        #[cfg(target_arch = "x86_64")]
        {
            if std::is_x86_feature_detected!("avx512f") {
                // SAFETY: the CPU has AVX-512F, checked just above.
                return unsafe { self.step_avx512(u, y) };
            }
            if std::is_x86_feature_detected!("avx2") {
                // SAFETY: the CPU has AVX2, checked just above.
                return unsafe { self.step_avx2(u, y) };
            }
        }
        self.step_portable(u, y)
    }

    /// The same kernel compiled for 8-lane registers.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f")]
    unsafe fn step_avx512(&mut self, u: &[f64], y: &mut [f64]) -> bool {
        self.step_portable(u, y)
    }

    /// The same kernel compiled for 4-lane registers.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn step_avx2(&mut self, u: &[f64], y: &mut [f64]) -> bool {
        self.step_portable(u, y)
    }

    /// The kernel: plain multiplies and adds in a fixed order (no fused multiply-add), so every CPU
    /// path gives the same bits.
    #[inline(always)]
    fn step_portable(&mut self, u: &[f64], y: &mut [f64]) -> bool {
        let (p, modes) = (self.pairs, 2 * self.pairs + self.reals);
        // Two sets of sums (even and odd state entries) halve the chains of dependent adds.
        for (block, y) in self
            .output
            .chunks_exact(modes * BLOCK)
            .zip(y[..self.padded].chunks_exact_mut(BLOCK))
        {
            let (mut even, mut odd) = ([0.0; BLOCK], [0.0; BLOCK]);
            // Fixed-size chunks: no bounds checks, so the lanes become vector instructions.
            let (columns, _) = block.as_chunks::<{ 2 * BLOCK }>();
            let (states, _) = self.state.as_chunks::<2>();
            for (c, s) in columns.iter().zip(states) {
                for lane in 0..BLOCK {
                    even[lane] += c[lane] * s[0];
                    odd[lane] += c[BLOCK + lane] * s[1];
                }
            }
            if modes % 2 == 1 {
                let (c, s) = (&block[(modes - 1) * BLOCK..], self.state[modes - 1]);
                for lane in 0..BLOCK {
                    even[lane] += c[lane] * s;
                }
            }
            for lane in 0..BLOCK {
                y[lane] = even[lane] + odd[lane];
            }
        }
        let (re, rest) = self.state.split_at_mut(p);
        let (im, real) = rest.split_at_mut(p);
        for k in 0..p {
            let (a, b) = (re[k], im[k]);
            re[k] = self.pair_re[k] * a - self.pair_im[k] * b;
            im[k] = self.pair_im[k] * a + self.pair_re[k] * b;
        }
        for (z, l) in real.iter_mut().zip(&self.real) {
            *z *= l;
        }
        for (row, &uc) in self.input.chunks_exact(modes).zip(u) {
            for (z, &b) in self.state.iter_mut().zip(row) {
                *z += b * uc;
            }
        }
        flush_tiny(&mut self.state);
        self.state.iter().all(|v| v.is_finite())
    }

    /// The physical state x = V z.
    pub fn physical_state(&self) -> DVector<f64> {
        let p = self.pairs;
        let z = DVector::from_iterator(
            self.v.ncols(),
            (0..p)
                .map(|k| Complex::new(self.state[k], self.state[p + k]))
                .chain((0..p).map(|k| Complex::new(self.state[k], -self.state[p + k])))
                .chain(self.state[2 * p..].iter().map(|&s| Complex::new(s, 0.0))),
        );
        (&self.v * z).map(|x| x.re)
    }

    /// Sets the modal state from a physical one: z = V⁻¹ x.
    pub fn set_physical_state(&mut self, x: &DVector<f64>) {
        let z = &self.w * x.map(|v| Complex::new(v, 0.0));
        let p = self.pairs;
        for k in 0..p {
            self.state[k] = z[k].re;
            self.state[p + k] = z[k].im;
        }
        for k in 0..self.reals {
            self.state[2 * p + k] = z[2 * p + k].re;
        }
    }
}

/// Powers of two d with D⁻¹ A D balanced (each coordinate's row and column of similar size,
/// as LAPACK's gebal does): exact in floating point, and it makes the eigenvectors well-conditioned.
fn balance(a: &DMatrix<f64>) -> Vec<f64> {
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

/// Sets the entries below [`FLUSH_BELOW`] in magnitude to zero (branch-free, so it vectorises).
#[inline(always)]
pub fn flush_tiny(values: &mut [f64]) {
    for v in values {
        *v = if v.abs() < FLUSH_BELOW { 0.0 } else { *v };
    }
}

/// Column `k` scaled so that its largest entry is 1 (real).
fn unit_column(vectors: &DMatrix<Complex<f64>>, k: usize) -> DVector<Complex<f64>> {
    let column = vectors.column(k);
    let largest = column
        .iter()
        .copied()
        .max_by(|a, b| a.norm().total_cmp(&b.norm()))
        .unwrap_or(Complex::new(1.0, 0.0));
    column.map(|z| z / largest)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dense(rows: &[&[f64]]) -> DMatrix<f64> {
        DMatrix::from_fn(rows.len(), rows[0].len(), |i, j| rows[i][j])
    }

    /// A Jordan block has one eigenvector for two eigenvalues: no modal form, and a reason.
    #[test]
    fn a_defective_matrix_is_refused_with_the_reason() {
        let a = dense(&[&[0.9, 1.0], &[0.0, 0.9]]);
        let b = dense(&[&[0.0], &[1.0]]);
        let c = dense(&[&[1.0, 0.0]]);
        let reason = ModalForm::new(&a, &b, &c).unwrap_err();
        assert!(
            reason.contains("ill-conditioned") || reason.contains("dependent"),
            "{reason}"
        );
    }

    /// A damped oscillator and an overdamped mode: a pair and a real eigenvalue, stepped as the
    /// dense update steps them, and the state read back and set again.
    #[test]
    fn pairs_and_real_modes_step_as_the_dense_update() {
        let (r, th) = (0.999f64, 0.05f64);
        let a = dense(&[
            &[r * th.cos(), -r * th.sin(), 0.0],
            &[r * th.sin(), r * th.cos(), 0.0],
            &[0.1, 0.0, 0.5],
        ]);
        let b = dense(&[&[1.0, 0.0], &[0.0, 0.5], &[0.2, 1.0]]);
        let c = dense(&[&[1.0, 2.0, 3.0], &[0.0, 1.0, -1.0]]);
        let mut modal = ModalForm::new(&a, &b, &c).unwrap();
        assert_eq!((modal.pairs, modal.reals), (1, 1));
        let mut x = DVector::zeros(3);
        let mut y = vec![0.0; modal.output_len()];
        for k in 0..500 {
            let u = [(k as f64 * 0.3).sin(), (k as f64 * 0.07).cos()];
            assert!(modal.step(&u, &mut y));
            let exact = &c * &x;
            for o in 0..2 {
                assert!(
                    (y[o] - exact[o]).abs() < 1e-12 * exact.amax().max(1.0),
                    "tick {k}"
                );
            }
            x = &a * &x + &b * DVector::from_column_slice(&u);
        }
        assert!((modal.physical_state() - &x).amax() < 1e-12 * x.amax());
        let set = DVector::from_vec(vec![1.0, -2.0, 0.5]);
        modal.set_physical_state(&set);
        assert!((modal.physical_state() - &set).amax() < 1e-13);
    }

    #[test]
    fn subnormal_amplitudes_are_flushed() {
        let mut v = [1e-300, -1e-250, 1e-199, 0.0, -3.0];
        flush_tiny(&mut v);
        assert_eq!(v, [0.0, 0.0, 1e-199, 0.0, -3.0]);
    }
}
