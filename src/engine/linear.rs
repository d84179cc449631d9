//! The exact zero-order-hold discretisation of the linear reference.
//!
//! x = [q − q_static; q̇], ẋ = A x + B u with A = [[0, I], [−M⁻¹K, −M⁻¹C]] and B = [0; M⁻¹ B_u].
//! One matrix exponential of [[A, B], [0, 0]]·h gives A_d and B_d; each tick is then
//! x ← A_d x + B_d u, and the mounts' wrenches are W_static + [K G, C G] x.

use nalgebra::{Complex, DMatrix, DVector, Vector3};

use super::modal::ModalForm;
use super::{Engine, EngineError, EngineKind, Sample};
use crate::config::Input;
use crate::excitation::Wrench;
use crate::linear::{feedthrough, unit_wrench, LinearError, LinearModel};
use crate::model::wrench_shift;
use crate::model::Model;
use crate::sensor::{Location, Sensor};

/// The discrete-time model: matrices only, no run state.
#[derive(Debug, Clone)]
pub struct DiscreteModel {
    /// 2n × 2n.
    pub ad: DMatrix<f64>,
    /// 2n × 6 (drive-unit wrench).
    pub bd: DMatrix<f64>,
    /// 6·mounts × 2n: mount wrench deviations from the state.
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
        let n = linear.len();
        let h = 1.0 / rate_hz;
        let m_inv = linear
            .mass
            .clone()
            .cholesky()
            .ok_or(LinearError::MassNotPositive)?
            .inverse();
        let mut aug = DMatrix::zeros(2 * n + 6, 2 * n + 6);
        aug.view_mut((0, n), (n, n)).fill_with_identity();
        aug.view_mut((n, 0), (n, n))
            .copy_from(&(-&m_inv * &linear.stiffness));
        aug.view_mut((n, n), (n, n))
            .copy_from(&(-&m_inv * &linear.damping));
        aug.view_mut((n, 2 * n), (n, 6))
            .copy_from(&(&m_inv * linear.excitation_matrix()));
        let e = (aug * h).exp();
        let ad = e.view((0, 0), (2 * n, 2 * n)).into_owned();
        let bd = e.view((0, 2 * n), (2 * n, 6)).into_owned();

        let maps = linear.mount_output_maps();
        let mut output = DMatrix::zeros(6 * maps.len(), 2 * n);
        for (i, (kg, cg)) in maps.iter().enumerate() {
            output.view_mut((6 * i, 0), (6, n)).copy_from(kg);
            output.view_mut((6 * i, n), (6, n)).copy_from(cg);
        }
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

    /// The discrete response C (zI − A_d)⁻¹ B_d + D at z = e^{iωh}: what a ZOH-sampled run measures
    /// from `input` to `sensor` (output read at the tick start; D is an actuator's reaction on the
    /// base, read in the tick it acts).
    pub fn frf(
        &self,
        input: &Input,
        sensor: &Sensor,
        frequencies_hz: &[f64],
    ) -> Result<Vec<Complex<f64>>, LinearError> {
        let row = self.sensor_row(sensor)?.map(|v| Complex::new(v, 0.0));
        let b = (&self.bd * unit_wrench(&self.model, input)?).map(|v| Complex::new(v, 0.0));
        let direct = Complex::new(feedthrough(&self.model, input, sensor)?, 0.0);
        let a = self.ad.map(|v| Complex::new(v, 0.0));
        let n2 = a.nrows();
        frequencies_hz
            .iter()
            .map(|&f| {
                let z = Complex::from_polar(1.0, 2.0 * std::f64::consts::PI * f * self.period);
                let m = DMatrix::<Complex<f64>>::identity(n2, n2) * z - &a;
                let x = m
                    .lu()
                    .solve(&b)
                    .ok_or(LinearError::Singular { frequency_hz: f })?;
                Ok((&row * x)[(0, 0)] + direct)
            })
            .collect()
    }
}

/// How the engine steps the discrete model.
#[derive(Debug, Clone)]
enum StateForm {
    /// O(n) per tick: see [`ModalForm`].
    Modal(Box<ModalForm>),
    /// x ← A_d x + B_d u, because the modal form would not be accurate (the reason).
    Dense(String),
}

/// The modal form of `model` with outputs `rows` (or the dense form and why), and the length of
/// the output buffer it fills.
fn state_form(model: &DiscreteModel, rows: &DMatrix<f64>) -> (StateForm, usize) {
    match ModalForm::new(&model.ad, &model.bd, rows) {
        Ok(modal) => {
            let len = modal.output_len();
            (StateForm::Modal(Box::new(modal)), len)
        }
        Err(reason) => (StateForm::Dense(reason), model.output.nrows()),
    }
}

/// Steps the discrete model; no allocation per tick.
pub struct LinearEngine {
    model: DiscreteModel,
    form: StateForm,
    x: DVector<f64>,
    next: DVector<f64>,
    u: DVector<f64>,
    /// The outputs of a tick: the mounts' wrench deviations, then (modal form) the coordinates.
    y: DVector<f64>,
    tick: u64,
    /// (body, translation?) of each coordinate and its static displacement, for the motion.
    coordinates: Vec<(usize, bool, f64)>,
    /// Per body: Σ translation², Σ rotation² of the current tick.
    squares: Vec<[f64; 2]>,
    /// Whether each tick reads the coordinates for the motion (see [`LinearEngine::without_motion`]).
    tracks_motion: bool,
    motion: super::MotionTracker,
}

impl LinearEngine {
    pub fn new(linear: &LinearModel, rate_hz: f64) -> Result<LinearEngine, EngineError> {
        let model =
            DiscreteModel::new(linear, rate_hz).map_err(|e| EngineError::Model(e.to_string()))?;
        let n2 = model.ad.nrows();
        let outputs = model.output.nrows();
        let statics = linear
            .static_equilibrium()
            .map_err(|e| EngineError::Model(e.to_string()))?;
        let coordinates = linear
            .coordinates
            .iter()
            .zip(statics.displacement.iter())
            .map(|(c, q)| (c.body, c.dof.index() < 3, *q))
            .collect();
        let bodies = &linear.model.bodies;
        // The coordinates ride along as outputs, for the motion.
        let n = n2 / 2;
        let mut rows = DMatrix::zeros(outputs + n, n2);
        rows.view_mut((0, 0), (outputs, n2))
            .copy_from(&model.output);
        rows.view_mut((outputs, 0), (n, n)).fill_with_identity();
        let (form, y_len) = state_form(&model, &rows);
        Ok(LinearEngine {
            model,
            form,
            x: DVector::zeros(n2),
            next: DVector::zeros(n2),
            u: DVector::zeros(6),
            y: DVector::zeros(y_len),
            tick: 0,
            coordinates,
            squares: vec![[0.0; 2]; bodies.len()],
            tracks_motion: true,
            motion: super::MotionTracker::new(bodies.iter().map(|b| b.name.clone())),
        })
    }

    /// The same engine without the per-tick motion (its [`Engine::motion`] stays zero): the
    /// mount outputs alone, for measuring what the exact motion costs (`mountsim bench`).
    pub fn without_motion(mut self) -> LinearEngine {
        let (form, y_len) = state_form(&self.model, &self.model.output);
        self.form = form;
        self.y = DVector::zeros(y_len);
        self.tracks_motion = false;
        self
    }

    pub fn discrete_model(&self) -> &DiscreteModel {
        &self.model
    }

    /// How each tick is computed: `modal (condition …)`, or `dense` and why the modal form was not
    /// accurate enough for this model.
    pub fn form(&self) -> String {
        match &self.form {
            StateForm::Modal(modal) => format!("modal (condition {:.1e})", modal.condition),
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
        let outputs = self.model.output.nrows();
        let finite = match &mut self.form {
            StateForm::Modal(modal) => modal.step(input, self.y.as_mut_slice()),
            StateForm::Dense(_) => {
                self.y.gemv(1.0, &self.model.output, &self.x, 0.0);
                true
            }
        };
        for (i, w) in out.mounts.iter_mut().enumerate() {
            for (c, v) in w.iter_mut().enumerate() {
                *v = self.model.preload[i][c] + self.y[6 * i + c];
            }
        }
        out.sum_mounts(&self.model.positions);
        out.applied = *input;
        out.tick = self.tick;

        if self.tracks_motion {
            // Small-motion coordinates: a rotation's angle is its coordinates' norm.
            let q = match &self.form {
                StateForm::Modal(_) => &self.y.as_slice()[outputs..],
                StateForm::Dense(_) => self.x.as_slice(),
            };
            self.squares.iter_mut().for_each(|s| *s = [0.0; 2]);
            for (&(body, translation, offset), q) in self.coordinates.iter().zip(q) {
                self.squares[body][usize::from(!translation)] += (offset + q) * (offset + q);
            }
            for (body, &[t, r]) in self.squares.iter().enumerate() {
                self.motion.observe_squared(body, t, r);
            }
        }

        let finite = match self.form {
            StateForm::Modal(_) => finite,
            StateForm::Dense(_) => {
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
            StateForm::Modal(modal) => modal.physical_state(),
            StateForm::Dense(_) => self.x.clone(),
        }
    }

    fn motion(&self) -> &[super::BodyMotion] {
        self.motion.motion()
    }

    fn set_state(&mut self, state: &DVector<f64>) {
        match &mut self.form {
            StateForm::Modal(modal) => modal.set_physical_state(state),
            StateForm::Dense(_) => self.x.copy_from(state),
        }
    }
}
