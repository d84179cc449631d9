//! The exact zero-order-hold discretisation of the linear reference.
//!
//! x = [q − q_static; q̇; e], ẋ = A x + B u: the coordinates, their rates and one state per
//! Maxwell branch of a fitted bushing DOF ([`LinearModel::state_space`]; for viscous bushings
//! A = [[0, I], [−M⁻¹K, −M⁻¹C]] and B = [0; M⁻¹ B_u]). One matrix exponential of
//! [[A, B], [0, 0]]·h gives A_d and B_d; each tick is then x ← A_d x + B_d u, and the mounts'
//! wrenches are W_static + C x.

use nalgebra::{Complex, DMatrix, DVector, Vector3, Vector6};

use super::modal::{AmplitudeBound, ModalForm, ModalRefusal, OutputMap};
use super::{Engine, EngineError, EngineKind, Sample};
use crate::excitation::Wrench;
use mountsim_model::config::Input;
use mountsim_model::linear::{feedthrough, unit_wrench, LinearError, LinearModel};
use mountsim_model::model::wrench_shift;
use mountsim_model::model::Model;
use mountsim_model::sensor::{Location, Sensor};

/// The zero-order-hold model from a set of inputs to a set of sensors, as the linear engine steps
/// it: x[k+1] = A x[k] + B u[k] and y[k] = C x[k] + D u[k] + offset, with x the deviation from
/// static equilibrium (zero at rest), u the inputs held through tick k (force N, torque N·m, base
/// axes, as in `/excitation/applied`) and y what tick k's sample reads (ideal wrenches: a load
/// cell's filter is not in it).
#[derive(Debug, Clone)]
pub struct Realization {
    /// N × N.
    pub a: DMatrix<f64>,
    /// N × inputs.
    pub b: DMatrix<f64>,
    /// Sensors × N.
    pub c: DMatrix<f64>,
    /// Sensors × inputs: an actuator's reaction on the base, read in the tick it acts.
    pub d: DMatrix<f64>,
    /// What each sensor reads at rest (the static preloads), N or N·m.
    pub offset: DVector<f64>,
    /// The tick, s.
    pub period_s: f64,
}

/// The discrete-time model: matrices only, no run state.
#[derive(Debug, Clone)]
pub struct DiscreteModel {
    /// N × N, N = 2n + branches.
    pub ad: DMatrix<f64>,
    /// N × 6 (drive-unit wrench).
    pub bd: DMatrix<f64>,
    /// 6·mounts × N: mount wrench deviations from the state.
    pub output: DMatrix<f64>,
    /// Static wrench per mount.
    pub preload: Vec<Wrench>,
    /// Mount positions (for the total's moments).
    pub positions: Vec<Vector3<f64>>,
    pub mount_names: Vec<String>,
    /// Tick period, s.
    pub period: f64,
    /// The bodies and mounts, for where inputs act.
    pub model: Model,
}

impl DiscreteModel {
    pub fn new(linear: &LinearModel, rate_hz: f64) -> Result<DiscreteModel, LinearError> {
        let h = 1.0 / rate_hz;
        let system = linear.state_space()?;
        let states = system.a.nrows();
        let mut aug = DMatrix::zeros(states + 6, states + 6);
        aug.view_mut((0, 0), (states, states)).copy_from(&system.a);
        aug.view_mut((0, states), (states, 6)).copy_from(&system.b);
        let e = (aug * h).exp();
        let ad = e.view((0, 0), (states, states)).into_owned();
        let bd = e.view((0, states), (states, 6)).into_owned();
        let output = system.c;
        let statics = linear.static_equilibrium()?;
        let preload = statics
            .mount_loads
            .iter()
            .map(|l| {
                [
                    l.force[0],
                    l.force[1],
                    l.force[2],
                    l.torque[0],
                    l.torque[1],
                    l.torque[2],
                ]
            })
            .collect();
        Ok(DiscreteModel {
            ad,
            bd,
            output,
            preload,
            positions: linear.model.mounts.iter().map(|m| m.position).collect(),
            mount_names: linear.model.mounts.iter().map(|m| m.name.clone()).collect(),
            period: h,
            model: linear.model.clone(),
        })
    }

    /// The sensor's row of outputs over the state (1 × 2n).
    fn sensor_row(&self, sensor: &Sensor) -> Result<DMatrix<f64>, LinearError> {
        let c = sensor.component.index();
        let n2 = self.output.ncols();
        let mut row = DMatrix::zeros(1, n2);
        for (i, name) in self.mount_names.iter().enumerate() {
            let block = self.output.view((6 * i, 0), (6, n2));
            match &sensor.location {
                Location::Total => row += (wrench_shift(&self.positions[i]) * block).row(c),
                Location::Mount(m) if m == name => row += block.row(c),
                Location::Mount(_) => {}
            }
        }
        if let Location::Mount(m) = &sensor.location {
            if !self.mount_names.contains(m) {
                return Err(LinearError::UnknownMount {
                    what: format!("sensor `{sensor}`"),
                    name: m.clone(),
                    known: self.mount_names.join(", "),
                });
            }
        }
        Ok(row)
    }

    /// An input's column of B: the state's response over one tick to a unit input held through it.
    fn input_column(&self, input: &Input) -> Result<DVector<f64>, LinearError> {
        Ok(&self.bd * unit_wrench(&self.model, input)?)
    }

    /// What a sensor reads at static equilibrium (the state at zero): its share of the preloads.
    fn sensor_offset(&self, sensor: &Sensor) -> f64 {
        let c = sensor.component.index();
        self.mount_names
            .iter()
            .zip(&self.preload)
            .zip(&self.positions)
            .map(|((name, load), p)| match &sensor.location {
                Location::Total => (wrench_shift(p) * Vector6::from(*load))[c],
                Location::Mount(m) if m == name => load[c],
                Location::Mount(_) => 0.0,
            })
            .sum()
    }

    /// The state-space realization from `inputs` to `sensors` that the engine steps (see
    /// [`Realization`]): the same matrices [`DiscreteModel::frf`] evaluates.
    pub fn realization(
        &self,
        inputs: &[Input],
        sensors: &[Sensor],
    ) -> Result<Realization, LinearError> {
        let states = self.ad.nrows();
        let mut b = DMatrix::zeros(states, inputs.len());
        let mut c = DMatrix::zeros(sensors.len(), states);
        let mut d = DMatrix::zeros(sensors.len(), inputs.len());
        for (j, input) in inputs.iter().enumerate() {
            b.set_column(j, &self.input_column(input)?);
        }
        for (i, sensor) in sensors.iter().enumerate() {
            c.set_row(i, &self.sensor_row(sensor)?.row(0));
            for (j, input) in inputs.iter().enumerate() {
                d[(i, j)] = feedthrough(&self.model, input, sensor)?;
            }
        }
        Ok(Realization {
            a: self.ad.clone(),
            b,
            c,
            d,
            offset: DVector::from_iterator(
                sensors.len(),
                sensors.iter().map(|s| self.sensor_offset(s)),
            ),
            period_s: self.period,
        })
    }

    /// The discrete response C (zI − A_d)⁻¹ B_d + D at z = e^{iωh}: what a ZOH-sampled run measures
    /// from `input` to `sensor` (output read at the tick start; D is an actuator's reaction on the
    /// base, read in the tick it acts).
    pub fn frf(
        &self,
        input: &Input,
        sensor: &Sensor,
        frequencies_hz: &[f64],
    ) -> Result<Vec<Complex<f64>>, LinearError> {
        let row = self.sensor_row(sensor)?;
        let b = self.input_column(input)?;
        let direct = Complex::new(feedthrough(&self.model, input, sensor)?, 0.0);
        // A_d = Q H Qᵀ with H upper Hessenberg, once: each frequency is then an O(N²) solve
        // instead of an O(N³) LU (N = 264 with b0h's rubber: 50 s for 2 049 bins became < 1 s).
        let (q, h) = self.ad.clone().hessenberg().unpack();
        let qb = q.transpose() * b;
        let row_q = row * &q;
        use rayon::prelude::*;
        frequencies_hz
            .par_iter()
            .map(|&f| {
                let z = Complex::from_polar(1.0, 2.0 * std::f64::consts::PI * f * self.period);
                let x = shifted_hessenberg_solve(&h, z, &qb)
                    .ok_or(LinearError::Singular { frequency_hz: f })?;
                Ok(row_q
                    .iter()
                    .zip(x.iter())
                    .map(|(r, x)| x * *r)
                    .sum::<Complex<f64>>()
                    + direct)
            })
            .collect()
    }
}

/// x solving (z I − H) x = b for an upper Hessenberg H (zero below the first subdiagonal), by
/// Gaussian elimination with partial pivoting between neighbouring rows: O(N²). `None` when
/// z is an eigenvalue of H to working precision.
fn shifted_hessenberg_solve(
    h: &DMatrix<f64>,
    z: Complex<f64>,
    b: &DVector<f64>,
) -> Option<DVector<Complex<f64>>> {
    let n = h.nrows();
    let mut m = DMatrix::<Complex<f64>>::from_fn(n, n, |i, j| {
        let v = Complex::new(-h[(i, j)], 0.0);
        if i == j {
            v + z
        } else {
            v
        }
    });
    let mut x: DVector<Complex<f64>> = b.map(|v| Complex::new(v, 0.0));
    let scale = h.amax().max(1.0);
    for k in 0..n.saturating_sub(1) {
        if m[(k + 1, k)].norm() > m[(k, k)].norm() {
            m.swap_rows(k, k + 1);
            x.swap_rows(k, k + 1);
        }
        let pivot = m[(k, k)];
        if pivot.norm() <= f64::EPSILON * scale {
            return None;
        }
        let l = m[(k + 1, k)] / pivot;
        if l != Complex::new(0.0, 0.0) {
            for j in k..n {
                let v = m[(k, j)];
                m[(k + 1, j)] -= l * v;
            }
            let v = x[k];
            x[k + 1] -= l * v;
        }
    }
    for k in (0..n).rev() {
        let pivot = m[(k, k)];
        if pivot.norm() <= f64::EPSILON * scale {
            return None;
        }
        let mut v = x[k];
        for j in k + 1..n {
            v -= m[(k, j)] * x[j];
        }
        x[k] = v / pivot;
    }
    Some(x)
}

/// How the engine steps the discrete model.
#[derive(Debug, Clone)]
enum StateForm {
    /// O(n) per tick: see [`ModalForm`].
    Modal(Box<Modal>),
    /// x ← A_d x + B_d u, because the modal form would not be accurate (the reason).
    Dense(ModalRefusal),
}

/// The modal form and what a tick reads of it.
#[derive(Debug, Clone)]
struct Modal {
    form: ModalForm,
    /// The mounts' wrench deviations, read every tick.
    mounts: OutputMap,
    /// The coordinates, read when a body may move further than it has yet.
    coordinates: OutputMap,
    /// Per body, its translation and then its rotation coordinates: bounds on their lengths.
    bound: AmplitudeBound,
    bounds: Vec<f64>,
    /// The coordinates, when read.
    q: Vec<f64>,
}

/// A bound is taken as proof that no new largest motion is reached only with this relative
/// margin, far above the round-off of the bound and of the coordinates it stands for (1e-14).
const BOUND_MARGIN: f64 = 1e-9;

/// Most ticks read unchecked after a failed bound (see `Motion::must_read`).
const MAX_UNCHECKED: u32 = 64;

/// Steps the discrete model; no allocation per tick.
pub struct LinearEngine {
    model: DiscreteModel,
    form: StateForm,
    x: DVector<f64>,
    next: DVector<f64>,
    u: DVector<f64>,
    /// The mounts' wrench deviations of a tick (padded in the modal form).
    y: DVector<f64>,
    tick: u64,
    motion: Motion,
}

/// The largest motion of each body, from the coordinates.
struct Motion {
    /// The coordinates in the order they are read: by body, translations then rotations.
    order: Vec<usize>,
    /// Their static displacements, in that order.
    offsets: Vec<f64>,
    /// Per body: where its translations start, its rotations start and end, in that order.
    runs: Vec<[usize; 3]>,
    /// Per body: the lengths of its static translation and rotation.
    statics: Vec<[f64; 2]>,
    /// The coordinates of a dense state, gathered in reading order.
    gathered: Vec<f64>,
    reads: MotionReads,
    /// Ticks whose coordinates were read.
    read: u64,
    /// Ticks still to read without checking the bound, and how many the last failed check gave.
    unchecked: u32,
    backoff: u32,
    tracker: super::MotionTracker,
}

/// When the engine reads the coordinates for the largest motion.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum MotionReads {
    /// When a bound on the modal amplitudes does not rule out a new largest motion: the same
    /// largest motion as reading every tick, bit for bit.
    WhenItMayGrow,
    EveryTick,
    Never,
}

impl Motion {
    /// For `bodies` and each coordinate's (body, translation?) and static displacement.
    fn new(bodies: &[mountsim_model::model::Body], coordinates: &[(usize, bool, f64)]) -> Motion {
        let group = |i: usize| 2 * coordinates[i].0 + usize::from(!coordinates[i].1);
        let mut order: Vec<usize> = (0..coordinates.len()).collect();
        order.sort_by_key(|&i| (group(i), i));
        let offsets: Vec<f64> = order.iter().map(|&i| coordinates[i].2).collect();
        let start = |g: usize| order.iter().take_while(|&&i| group(i) < g).count();
        let runs: Vec<[usize; 3]> = (0..bodies.len())
            .map(|b| [start(2 * b), start(2 * b + 1), start(2 * b + 2)])
            .collect();
        let length = |range: std::ops::Range<usize>| {
            offsets[range].iter().map(|q| q * q).sum::<f64>().sqrt()
        };
        let statics = runs
            .iter()
            .map(|&[t, r, end]| [length(t..r), length(r..end)])
            .collect();
        Motion {
            gathered: vec![0.0; order.len()],
            order,
            offsets,
            runs,
            statics,
            reads: MotionReads::WhenItMayGrow,
            read: 0,
            unchecked: 0,
            backoff: 0,
            tracker: super::MotionTracker::new(bodies.iter().map(|b| b.name.clone())),
        }
    }

    /// The rows of the coordinates' deviations in the state, in reading order, with each body's
    /// translation and rotation groups (row indices).
    fn rows(&self, states: usize) -> (DMatrix<f64>, Vec<Vec<usize>>) {
        let rows = DMatrix::from_fn(self.order.len(), states, |r, j| {
            f64::from(u8::from(self.order[r] == j))
        });
        let groups = self
            .runs
            .iter()
            .flat_map(|&[t, r, end]| [(t..r).collect(), (r..end).collect()])
            .collect();
        (rows, groups)
    }

    /// Takes one tick's coordinates `q` (deviations from the static state, in reading order).
    fn observe(&mut self, q: &[f64]) {
        // Small-motion coordinates: a rotation's angle is its coordinates' norm.
        let square = |range: std::ops::Range<usize>| {
            q[range.clone()]
                .iter()
                .zip(&self.offsets[range])
                .map(|(q, o)| (o + q) * (o + q))
                .sum::<f64>()
        };
        for (body, &[t, r, end]) in self.runs.iter().enumerate() {
            let (translation, rotation) = (square(t..r), square(r..end));
            self.tracker.observe_squared(body, translation, rotation);
        }
        self.read += 1;
    }

    /// [`Motion::observe`] of a dense state's coordinates.
    fn observe_state(&mut self, x: &[f64]) {
        let mut gathered = std::mem::take(&mut self.gathered);
        for (g, &i) in gathered.iter_mut().zip(&self.order) {
            *g = x[i];
        }
        self.observe(&gathered);
        self.gathered = gathered;
    }

    /// Whether this tick's coordinates must be read: when `bound` (which fills the bounds) does not
    /// rule out a new largest motion. A bound that fails once tends to fail on the ticks after it
    /// (a response still growing), where computing it is wasted: after each failure the next
    /// ticks are read unchecked, twice as many as after the failure before (up to
    /// [`MAX_UNCHECKED`]), none after a success. Reading is always exact; only the cost changes.
    fn must_read(&mut self, bound: impl FnOnce(&mut [f64]), bounds: &mut [f64]) -> bool {
        if self.unchecked > 0 {
            self.unchecked -= 1;
            return true;
        }
        bound(bounds);
        if self.may_grow(bounds) {
            self.backoff = (2 * self.backoff).clamp(1, MAX_UNCHECKED);
            self.unchecked = self.backoff;
            true
        } else {
            self.backoff = 0;
            false
        }
    }

    /// Whether a body may reach a new largest translation or rotation, given bounds on the
    /// lengths of its deviations from the static state (per body: translation, rotation).
    fn may_grow(&self, bounds: &[f64]) -> bool {
        let (bounds, _) = bounds.as_chunks::<2>();
        bounds
            .iter()
            .zip(&self.statics)
            .enumerate()
            .any(|(body, (b, s))| {
                let largest = self.tracker.largest_squared(body);
                (0..2).any(|k| {
                    let most = b[k] + s[k];
                    most * most * (1.0 + BOUND_MARGIN) > largest[k]
                })
            })
    }
}

impl LinearEngine {
    pub fn new(linear: &LinearModel, rate_hz: f64) -> Result<LinearEngine, EngineError> {
        let model = DiscreteModel::new(linear, rate_hz)?;
        let n2 = model.ad.nrows();
        let statics = linear.static_equilibrium()?;
        let coordinates: Vec<(usize, bool, f64)> = linear
            .coordinates
            .iter()
            .zip(statics.displacement.iter())
            .map(|(c, q)| (c.body, c.dof.index() < 3, *q))
            .collect();
        let motion = Motion::new(&linear.model.bodies, &coordinates);
        let (form, y_len) = match ModalForm::new(&model.ad, &model.bd) {
            Ok(form) => {
                let (rows, groups) = motion.rows(n2);
                let mounts = form.output_map(&model.output);
                let coordinates = form.output_map(&rows);
                let bound = form.amplitude_bound(&rows, &groups);
                let y_len = mounts.len();
                let modal = Modal {
                    bounds: vec![0.0; bound.len()],
                    bound,
                    q: vec![0.0; coordinates.len()],
                    form,
                    mounts,
                    coordinates,
                };
                (StateForm::Modal(Box::new(modal)), y_len)
            }
            Err(reason) => (StateForm::Dense(reason), model.output.nrows()),
        };
        Ok(LinearEngine {
            model,
            form,
            x: DVector::zeros(n2),
            next: DVector::zeros(n2),
            u: DVector::zeros(6),
            y: DVector::zeros(y_len),
            tick: 0,
            motion,
        })
    }

    /// The same engine without the per-tick motion (its [`Engine::motion`] stays zero): the
    /// mount outputs alone, for measuring what the exact motion costs (`mountsim bench`).
    pub fn without_motion(mut self) -> LinearEngine {
        self.motion.reads = MotionReads::Never;
        self
    }

    /// The same engine reading the coordinates at every tick for the motion, where it otherwise
    /// reads them only when a bound does not rule out a new largest motion: the same motion,
    /// for tests and `mountsim bench`.
    pub fn reading_motion_every_tick(mut self) -> LinearEngine {
        self.motion.reads = MotionReads::EveryTick;
        self
    }

    /// Ticks so far whose coordinates were read for the motion.
    pub fn motion_reads(&self) -> u64 {
        self.motion.read
    }

    pub fn discrete_model(&self) -> &DiscreteModel {
        &self.model
    }

    /// How each tick is computed: `modal (condition …)`, or `dense` and why the modal form was not
    /// accurate enough for this model.
    pub fn form(&self) -> String {
        match &self.form {
            StateForm::Modal(modal) => format!("modal (condition {:.1e})", modal.form.condition),
            StateForm::Dense(reason) => format!("dense: {reason}"),
        }
    }
}

impl Engine for LinearEngine {
    fn kind(&self) -> EngineKind {
        EngineKind::Linear
    }

    fn period(&self) -> f64 {
        self.model.period
    }

    fn mounts(&self) -> usize {
        self.model.preload.len()
    }

    fn caveat(&self) -> Option<String> {
        match &self.form {
            StateForm::Modal(_) => None,
            StateForm::Dense(reason) => Some(format!(
                "the linear engine steps the dense form (O(n²) per tick, exact as ever) because the \
                 modal form would not be: {reason}"
            )),
        }
    }

    fn step(&mut self, input: &Wrench, out: &mut Sample) -> Result<(), EngineError> {
        // The outputs at the tick start, then the state one tick on.
        match &self.form {
            StateForm::Modal(modal) => modal.form.read(&modal.mounts, self.y.as_mut_slice()),
            StateForm::Dense(_) => self.y.gemv(1.0, &self.model.output, &self.x, 0.0),
        }
        for (i, w) in out.mounts.iter_mut().enumerate() {
            for (c, v) in w.iter_mut().enumerate() {
                *v = self.model.preload[i][c] + self.y[6 * i + c];
            }
        }
        out.sum_mounts(&self.model.positions);
        out.applied = *input;
        out.tick = self.tick;

        let motion = &mut self.motion;
        let finite = match &mut self.form {
            StateForm::Modal(modal) => {
                let read = match motion.reads {
                    MotionReads::Never => false,
                    MotionReads::EveryTick => true,
                    MotionReads::WhenItMayGrow => motion.must_read(
                        |bounds| {
                            modal.form.bound(&mut modal.bound, bounds);
                        },
                        &mut modal.bounds,
                    ),
                };
                if read {
                    modal.form.read(&modal.coordinates, &mut modal.q);
                    motion.observe(&modal.q);
                }
                modal.form.advance(input)
            }
            StateForm::Dense(_) => {
                if motion.reads != MotionReads::Never {
                    motion.observe_state(self.x.as_slice());
                }
                self.u.copy_from_slice(input);
                self.next.gemv(1.0, &self.model.ad, &self.x, 0.0);
                self.next.gemv(1.0, &self.model.bd, &self.u, 1.0);
                std::mem::swap(&mut self.x, &mut self.next);
                super::modal::flush_tiny(self.x.as_mut_slice());
                self.x.iter().all(|v| v.is_finite())
            }
        };
        self.tick += 1;
        if finite {
            Ok(())
        } else {
            Err(EngineError::NonFinite {
                body: "the linear state".into(),
                tick: self.tick,
                time_s: self.tick as f64 * self.model.period,
            })
        }
    }

    fn state(&self) -> DVector<f64> {
        match &self.form {
            StateForm::Modal(modal) => modal.form.physical_state(),
            StateForm::Dense(_) => self.x.clone(),
        }
    }

    fn motion(&self) -> &[super::BodyMotion] {
        self.motion.tracker.motion()
    }

    fn set_state(&mut self, state: &DVector<f64>) {
        match &mut self.form {
            StateForm::Modal(modal) => modal.form.set_physical_state(state),
            StateForm::Dense(_) => self.x.copy_from(state),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The O(N²) Hessenberg solve against a dense LU of the same shifted matrix, on a matrix
    /// whose rows need pivoting (a small diagonal under large subdiagonal entries).
    #[test]
    fn the_hessenberg_solve_is_the_dense_solve() {
        let n = 40;
        let mut seed = 7u64;
        let mut next = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        let a = DMatrix::from_fn(n, n, |i, j| if i == j { 1e-3 * next() } else { next() });
        let b = DVector::from_fn(n, |_, _| next());
        let (q, h) = a.clone().hessenberg().unpack();
        for z in [
            Complex::from_polar(1.0, 0.3),
            Complex::from_polar(1.0, 2.9),
            Complex::new(0.0, 0.0),
        ] {
            let x = q.clone().map(|v| Complex::new(v, 0.0))
                * shifted_hessenberg_solve(&h, z, &(q.transpose() * &b)).unwrap();
            let m = DMatrix::<Complex<f64>>::identity(n, n) * z - a.map(|v| Complex::new(v, 0.0));
            let dense = m.lu().solve(&b.map(|v| Complex::new(v, 0.0))).unwrap();
            let error = (&x - &dense).norm() / dense.norm();
            assert!(error < 1e-10, "z = {z}: relative error {error:e}");
        }
    }
}
