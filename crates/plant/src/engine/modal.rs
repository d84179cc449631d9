//! The exact discrete model in modal coordinates, so that a tick costs O(n) for the state.
//!
//! A_d = V Λ V⁻¹ with Λ diagonal: complex-conjugate pairs (each kept once: x = 2 Re(v z)) and real
//! eigenvalues, for any damping, not only proportional. With s the modal state stored as real
//! numbers (pair real parts, pair imaginary parts, real modes), a tick is
//! y = C_m s (the outputs read at the tick start) and then, mode by mode, z ← λ z + (V⁻¹ B_d u).
//! The outputs are whatever rows the caller asks for, folded into C_m = C V once as an
//! [`OutputMap`]; a caller may keep several (the mounts' wrench deviations, read every tick, and
//! the coordinates, read only when an [`AmplitudeBound`] says they may matter).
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
/// The last block has this many rows when no more are left, so that 18 rows pad to 24, not 32.
const TAIL: usize = 8;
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
    /// Modal state: pairs re, pairs im, reals.
    state: Vec<f64>,
    /// A tick's non-zero inputs (where their column starts in `input`, value); as many slots as
    /// inputs, so that filling it never allocates.
    active: Vec<(usize, f64)>,
    inputs: usize,
    /// V (2n × 2n, with the pairs' conjugate columns) and V⁻¹, for the physical state.
    v: DMatrix<Complex<f64>>,
    w: DMatrix<Complex<f64>>,
    /// Condition number of V.
    pub condition: f64,
}

/// Why the modal form of a matrix would not be accurate (the linear engine then keeps the dense
/// update and says why).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ModalRefusal {
    #[error("the Schur decomposition did not converge")]
    NoSchur,
    #[error("{above} eigenvalues above the real axis but {below} below")]
    Unpaired { above: usize, below: usize },
    #[error("the eigenvectors are linearly dependent")]
    Dependent,
    #[error(
        "the eigenvectors are ill-conditioned (condition number {condition:.1e}, limit {limit:.0e})",
        limit = MAX_CONDITION
    )]
    IllConditioned { condition: f64 },
    #[error(
        "V Λ V⁻¹ differs from A_d by {error:.1e} (relative; limit {limit:.0e})",
        limit = MAX_RECONSTRUCTION_ERROR
    )]
    Inexact { error: f64 },
}

impl ModalForm {
    /// The modal form of x ← `ad` x + `bd` u, or why it would not be accurate.
    pub fn new(ad: &DMatrix<f64>, bd: &DMatrix<f64>) -> Result<ModalForm, ModalRefusal> {
        let n2 = ad.nrows();
        // Positions and velocities differ in scale by ω: decompose the balanced D⁻¹ A_d D.
        let d = mountsim_model::linear::eigen::balance(ad);
        let balanced = DMatrix::from_fn(n2, n2, |i, j| ad[(i, j)] * d[j] / d[i]);
        let a = balanced.map(|v| Complex::new(v, 0.0));
        let scale = balanced.amax().max(f64::MIN_POSITIVE);
        let schur = mountsim_model::linear::eigen::schur(a.clone()).ok_or(ModalRefusal::NoSchur)?;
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
            return Err(ModalRefusal::Unpaired {
                above: pairs.len(),
                below: conjugates,
            });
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
        let w = v.clone().try_inverse().ok_or(ModalRefusal::Dependent)?;
        let condition = v.norm() * w.norm();
        if condition.is_nan() || condition > MAX_CONDITION {
            return Err(ModalRefusal::IllConditioned { condition });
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
            return Err(ModalRefusal::Inexact { error });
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
        Ok(ModalForm {
            pairs: p,
            reals: r,
            pair_re: lambdas[..p].iter().map(|l| l.re).collect(),
            pair_im: lambdas[..p].iter().map(|l| l.im).collect(),
            real: lambdas[2 * p..].iter().map(|l| l.re).collect(),
            input,
            state: vec![0.0; modes],
            active: Vec::with_capacity(bd.ncols()),
            inputs: bd.ncols(),
            v,
            w,
            condition,
        })
    }

    /// The rows `c` of the physical state (c x), folded into the modal state once.
    pub fn output_map(&self, c: &DMatrix<f64>) -> OutputMap {
        let cm = self.modal_rows(c);
        let p = self.pairs;
        // y = 2 Re(c z) = 2 (c.re z.re − c.im z.im) for a pair; c z for a real mode.
        OutputMap::new(&DMatrix::from_fn(c.nrows(), 2 * p + self.reals, |o, j| {
            if j < p {
                2.0 * cm[(o, j)].re
            } else if j < 2 * p {
                -2.0 * cm[(o, j - p)].im
            } else {
                cm[(o, j)].re
            }
        }))
    }

    /// Bounds on the length of groups of rows of `c` x (each group the row indices of one
    /// vector, e.g. a body's three translations): see [`AmplitudeBound`].
    pub fn amplitude_bound(&self, c: &DMatrix<f64>, groups: &[Vec<usize>]) -> AmplitudeBound {
        let cm = self.modal_rows(c);
        let (p, r) = (self.pairs, self.reals);
        let weights = DMatrix::from_fn(groups.len(), p + r, |g, m| {
            // A pair adds 2 Re(c z): at most 2 ‖c‖ |z|; a real mode adds c z.
            let (k, factor) = if m < p { (m, 2.0) } else { (p + m, 1.0) };
            let norm2: f64 = groups[g].iter().map(|&o| cm[(o, k)].norm_sqr()).sum();
            factor * norm2.sqrt()
        });
        AmplitudeBound {
            weights: OutputMap::new(&weights),
            amplitudes: vec![0.0; p + r],
        }
    }

    /// C V, for rows `c` of the physical state.
    fn modal_rows(&self, c: &DMatrix<f64>) -> DMatrix<Complex<f64>> {
        c.map(|v| Complex::new(v, 0.0)) * &self.v
    }

    /// Reads `map`'s rows of the current state into `y` (at least [`OutputMap::len`] long; the
    /// first entries are the rows asked for). No allocation.
    pub fn read(&self, map: &OutputMap, y: &mut [f64]) {
        read_widest(&self.state, map, y)
    }

    /// Fills `bounds` (at least [`AmplitudeBound::len`] long) with an upper bound on the length
    /// of each group's vector in the current state: Σ over modes of ‖group's part of C v‖ |z|,
    /// in round-off a relative 1e-14 or so off the true bound (callers add a margin).
    pub fn bound(&self, bound: &mut AmplitudeBound, bounds: &mut [f64]) {
        bound_widest(&self.state, self.pairs, bound, bounds)
    }

    /// Advances the state by one tick with input `u`; returns whether it is still finite.
    pub fn advance(&mut self, u: &[f64]) -> bool {
        advance_widest(self, u)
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

/// Rows of the physical state folded into the modal state (C_m = C V over the real modal state),
/// laid out for [`ModalForm::read`]: blocks of 16 rows (`BLOCK`), the last one of 8 (`TAIL`)
/// when few are left, each block's coefficients of state entry j contiguous, rows padded with
/// zeros.
#[derive(Debug, Clone)]
pub struct OutputMap {
    coefficients: Vec<f64>,
    modes: usize,
    full: usize,
    tail: usize,
}

impl OutputMap {
    /// Lays out the rows of `rows` (over the real modal state) for [`ModalForm::read`].
    fn new(rows: &DMatrix<f64>) -> OutputMap {
        let (count, modes) = rows.shape();
        let full = count / BLOCK;
        let tail = match count % BLOCK {
            0 => 0,
            left if left <= TAIL => TAIL,
            _ => BLOCK,
        };
        let padded = full * BLOCK + tail;
        let mut coefficients = vec![0.0; padded * modes];
        for o in 0..count {
            // A block's coefficients of one state entry are contiguous: its width of them.
            let first = o / BLOCK * BLOCK;
            let width = BLOCK.min(padded - first);
            for j in 0..modes {
                coefficients[first * modes + j * width + o - first] = rows[(o, j)];
            }
        }
        OutputMap {
            coefficients,
            modes,
            full,
            tail,
        }
    }

    /// Length of the buffer [`ModalForm::read`] fills: the rows, padded.
    pub fn len(&self) -> usize {
        self.full * BLOCK + self.tail
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// Per-mode weights ‖group's part of C v‖ for bounding groups of outputs without reading them,
/// and room for the modes' amplitudes |z|.
#[derive(Debug, Clone)]
pub struct AmplitudeBound {
    /// One row per group, over the amplitudes (pairs, then real modes).
    weights: OutputMap,
    amplitudes: Vec<f64>,
}

impl AmplitudeBound {
    /// Length of the buffer [`ModalForm::bound`] fills: the groups, padded.
    pub fn len(&self) -> usize {
        self.weights.len()
    }

    pub fn is_empty(&self) -> bool {
        self.weights.is_empty()
    }
}

/// Defines a function that runs a kernel (an `#[inline(always)]` function of the same
/// arguments) compiled for the widest vector unit this CPU has. Every kernel uses plain
/// multiplies and adds in a fixed order (no fused multiply-add), so every path gives the same
/// bits. (A closure handed to one generic wrapper is not inlined into it, and stays scalar.)
macro_rules! widest {
    ($(#[$doc:meta])* fn $name:ident($($arg:ident: $ty:ty),*) $(-> $ret:ty)? = $kernel:ident) => {
        $(#[$doc])*
        fn $name($($arg: $ty),*) $(-> $ret)? {
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx512f")]
                unsafe fn avx512($($arg: $ty),*) $(-> $ret)? {
                    $kernel($($arg),*)
                }
                #[target_feature(enable = "avx2")]
                unsafe fn avx2($($arg: $ty),*) $(-> $ret)? {
                    $kernel($($arg),*)
                }
                if std::is_x86_feature_detected!("avx512f") {
                    // SAFETY: the CPU has AVX-512F, checked just above.
                    return unsafe { avx512($($arg),*) };
                }
                if std::is_x86_feature_detected!("avx2") {
                    // SAFETY: the CPU has AVX2, checked just above.
                    return unsafe { avx2($($arg),*) };
                }
            }
            $kernel($($arg),*)
        }
    };
}

widest! {
    /// y = C_m s, block by block.
    fn read_widest(state: &[f64], map: &OutputMap, y: &mut [f64]) = read_portable
}
widest! {
    /// bounds = W |z|.
    fn bound_widest(state: &[f64], pairs: usize, bound: &mut AmplitudeBound, bounds: &mut [f64]) = bound_portable
}
widest! {
    /// One tick of the modal state.
    fn advance_widest(form: &mut ModalForm, u: &[f64]) -> bool = advance_portable
}

/// The state update z ← λ z + (V⁻¹ B_d u).
#[inline(always)]
fn advance_portable(form: &mut ModalForm, u: &[f64]) -> bool {
    let (p, modes) = (form.pairs, 2 * form.pairs + form.reals);
    let (re, rest) = form.state.split_at_mut(p);
    let (im, real) = rest.split_at_mut(p);
    for (((a, b), lr), li) in re.iter_mut().zip(im).zip(&form.pair_re).zip(&form.pair_im) {
        (*a, *b) = (lr * *a - li * *b, li * *a + lr * *b);
    }
    for (z, l) in real.iter_mut().zip(&form.real) {
        *z *= l;
    }
    // Then the inputs, a register's width of state at a time, each entry summed in the same
    // order as one at a time would: loaded once, added to once per input, flushed, stored once.
    // A zero input component adds nothing (an excitation is mostly one component): skipped.
    const LANES: usize = 8;
    form.active.clear();
    for (c, &uc) in u.iter().enumerate().take(form.inputs) {
        if uc != 0.0 {
            form.active.push((c * modes, uc));
        }
    }
    let active = &form.active;
    let mut finite = true;
    let (chunks, rest) = form.state.as_chunks_mut::<LANES>();
    for (i, z) in chunks.iter_mut().enumerate() {
        let mut sum = *z;
        for &(start, uc) in active {
            let b: &[f64; LANES] = form.input[start + i * LANES..][..LANES].try_into().unwrap();
            for lane in 0..LANES {
                sum[lane] += b[lane] * uc;
            }
        }
        flush_tiny(&mut sum);
        finite &= sum.iter().fold(true, |finite, v| finite & v.is_finite());
        *z = sum;
    }
    let done = modes - rest.len();
    for (k, z) in rest.iter_mut().enumerate() {
        for &(start, uc) in active {
            *z += form.input[start + done + k] * uc;
        }
        flush_tiny(std::slice::from_mut(z));
        finite &= z.is_finite();
    }
    finite
}

/// y = C_m s, block by block.
#[inline(always)]
fn read_portable(state: &[f64], map: &OutputMap, y: &mut [f64]) {
    let modes = map.modes;
    let (blocks, tail) = map.coefficients.split_at(map.full * BLOCK * modes);
    let (ys, y_tail) = y[..map.len()].split_at_mut(map.full * BLOCK);
    for (block, y) in blocks
        .chunks_exact(modes * BLOCK)
        .zip(ys.chunks_exact_mut(BLOCK))
    {
        read_block::<BLOCK>(state, block, y.try_into().unwrap());
    }
    match map.tail {
        0 => {}
        TAIL => read_block::<TAIL>(state, tail, y_tail.try_into().unwrap()),
        _ => read_block::<BLOCK>(state, tail, y_tail.try_into().unwrap()),
    }
}

/// One block of `B` rows, its sums held in registers over the whole modal state.
#[inline(always)]
fn read_block<const B: usize>(state: &[f64], block: &[f64], y: &mut [f64; B]) {
    let modes = state.len();
    // Two sets of sums (even and odd state entries) halve the chains of dependent adds.
    let (mut even, mut odd) = ([0.0; B], [0.0; B]);
    // Fixed-size chunks: no bounds checks, so the lanes become vector instructions.
    let (pairs, _) = block.as_chunks::<B>();
    let (states, _) = state.as_chunks::<2>();
    for (c, s) in pairs.chunks_exact(2).zip(states) {
        for lane in 0..B {
            even[lane] += c[0][lane] * s[0];
            odd[lane] += c[1][lane] * s[1];
        }
    }
    if modes % 2 == 1 {
        let (c, s) = (&pairs[modes - 1], state[modes - 1]);
        for lane in 0..B {
            even[lane] += c[lane] * s;
        }
    }
    for lane in 0..B {
        y[lane] = even[lane] + odd[lane];
    }
}

/// bounds = W |z|.
#[inline(always)]
fn bound_portable(state: &[f64], pairs: usize, bound: &mut AmplitudeBound, bounds: &mut [f64]) {
    let (re, rest) = state.split_at(pairs);
    let (im, reals) = rest.split_at(pairs);
    let (pair_amplitudes, real_amplitudes) = bound.amplitudes.split_at_mut(pairs);
    for ((a, &x), &y) in pair_amplitudes.iter_mut().zip(re).zip(im) {
        *a = (x * x + y * y).sqrt();
    }
    for (a, &x) in real_amplitudes.iter_mut().zip(reals) {
        *a = x.abs();
    }
    read_portable(&bound.amplitudes, &bound.weights, bounds);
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
        let reason = ModalForm::new(&a, &b).unwrap_err();
        assert!(
            matches!(
                reason,
                ModalRefusal::IllConditioned { .. } | ModalRefusal::Dependent
            ),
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
        let mut modal = ModalForm::new(&a, &b).unwrap();
        assert_eq!((modal.pairs, modal.reals), (1, 1));
        let map = modal.output_map(&c);
        let groups = [vec![0], vec![0, 1]];
        let mut bound = modal.amplitude_bound(&c, &groups);
        let mut x = DVector::zeros(3);
        let mut y = vec![0.0; map.len()];
        let mut bounds = vec![0.0; bound.len()];
        let mut tightest = [f64::INFINITY; 2];
        for k in 0..500 {
            let u = [(k as f64 * 0.3).sin(), (k as f64 * 0.07).cos()];
            modal.read(&map, &mut y);
            modal.bound(&mut bound, &mut bounds);
            assert!(modal.advance(&u));
            let exact = &c * &x;
            for o in 0..2 {
                assert!(
                    (y[o] - exact[o]).abs() < 1e-12 * exact.amax().max(1.0),
                    "tick {k}"
                );
            }
            for (g, rows) in groups.iter().enumerate() {
                let length = rows
                    .iter()
                    .map(|&o| exact[o] * exact[o])
                    .sum::<f64>()
                    .sqrt();
                assert!(length <= bounds[g] * (1.0 + 1e-12), "tick {k}, group {g}");
                if length > 1e-3 {
                    tightest[g] = tightest[g].min(bounds[g] / length);
                }
            }
            x = &a * &x + &b * DVector::from_column_slice(&u);
        }
        // A bound, and not a loose one for a state of two modes.
        assert!(
            tightest.iter().all(|&t| (1.0..3.0).contains(&t)),
            "{tightest:?}"
        );
        assert!((modal.physical_state() - &x).amax() < 1e-12 * x.amax());
        let set = DVector::from_vec(vec![1.0, -2.0, 0.5]);
        modal.set_physical_state(&set);
        assert!((modal.physical_state() - &set).amax() < 1e-13);
    }

    /// Row counts around the block sizes: each pads to whole blocks and reads every row.
    #[test]
    fn every_row_count_is_read() {
        let n = 6;
        let a = DMatrix::from_fn(n, n, |i, j| {
            if i == j {
                0.5 + 0.05 * i as f64
            } else {
                0.01 * (i + 2 * j) as f64 / n as f64
            }
        });
        let b = DMatrix::from_fn(n, 1, |i, _| 1.0 + i as f64);
        let mut modal = ModalForm::new(&a, &b).unwrap();
        assert!(modal.advance(&[1.0]));
        let x = modal.physical_state();
        for rows in [1, 7, 8, 9, 16, 17, 18, 24, 25, 31, 32, 33, 42] {
            let c = DMatrix::from_fn(rows, n, |i, j| ((i * 7 + j * 3) % 11) as f64 - 5.0);
            let map = modal.output_map(&c);
            assert_eq!(map.len() % TAIL, 0, "{rows} rows");
            assert!(
                map.len() >= rows && map.len() < rows + BLOCK,
                "{rows} rows: {}",
                map.len()
            );
            let mut y = vec![f64::NAN; map.len()];
            modal.read(&map, &mut y);
            let exact = &c * &x;
            for o in 0..rows {
                assert!(
                    (y[o] - exact[o]).abs() < 1e-12 * exact.amax(),
                    "{rows} rows, row {o}"
                );
            }
        }
    }

    #[test]
    fn subnormal_amplitudes_are_flushed() {
        let mut v = [1e-300, -1e-250, 1e-199, 0.0, -3.0];
        flush_tiny(&mut v);
        assert_eq!(v, [0.0, 0.0, 1e-199, 0.0, -3.0]);
    }
}
