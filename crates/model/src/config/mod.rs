//! The run as data: the YAML schema of a mountsim configuration.
//!
//! Units are SI throughout (m, kg, kg·m², N/m, N·m/rad, N·s/m, N·m·s/rad, s, Hz).
//! Frames:
//! - **base**: the rigid sub-frame, fixed; its origin and axes are the world's. Positions are given in it.
//! - **drive_unit**: origin at the drive unit's centre of mass, axes parallel to the base axes at the
//!   operating point. Excitation wrenches act at its origin, in its axes.
//! - **mount frame**: per mount, origin at the mount's position, axes rotated from the base axes by the
//!   mount's `orientation_deg`. Bushing stiffness and damping and the ring's inertia are given in it.
//!
//! Loading is [`Config::from_yaml_str`] / [`Config::load`]; both validate (see `validate.rs`), so a
//! `Config` you hold has passed every check.

mod builtin;
pub mod rubber;
mod validate;
pub mod yaml;

use std::fmt;
use std::path::Path;

use serde::{Deserialize, Serialize};

pub use crate::file::read_text_file;
pub use builtin::{builtin, builtin_names, DEFAULT_MODEL};
pub use validate::FieldError;
pub use validate::{check_rate_hz, RateError};
pub use validate::{
    MAX_BAND_DECADES, MAX_BAND_HZ, MAX_TABLE_ROWS, MAX_TABLE_ROWS_IN_ALL, MIN_BAND_HZ,
};

/// A complete model of a drive unit on massive mounts plus the run's default excitation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    /// Short identifier, e.g. `b0`.
    #[serde(deserialize_with = "a_string")]
    pub name: String,
    /// Free text: what the model is and where its numbers come from.
    #[serde(default)]
    pub description: String,
    /// Gravity: `true` (9.80665 m/s² along −z of the base), `false`, or an acceleration vector in m/s².
    #[serde(default)]
    pub gravity: Gravity,
    pub drive_unit: DriveUnit,
    pub mounts: Vec<Mount>,
    /// The run's default excitation: a sum of signals, each on one wrench component at the drive unit.
    #[serde(default)]
    pub excitation: Vec<Excitation>,
    /// How the time-domain engines step this model.
    #[serde(default)]
    pub simulation: Simulation,
}

impl Config {
    /// Whether some bushing has fitted rubber (`hysteresis` or `dynamic_stiffness`).
    pub fn has_rubber(&self) -> bool {
        self.mounts
            .iter()
            .any(|m| m.bushings().iter().any(|(_, b)| b.is_viscoelastic()))
    }

    /// The same configuration with every bushing viscous (what rubber is compared with, e.g. in
    /// `mountsim bench`): each fitted DOF becomes the spring and dashpot with its target's storage
    /// and loss at the middle of its band (geometric mean; `reference_hz` for hysteresis),
    /// c = k'·η/ω there.
    pub fn viscous(&self) -> Config {
        let mut config = self.clone();
        for mount in &mut config.mounts {
            for (_, bushing) in mount.bushings_mut() {
                let mut stiffness = bushing.stiffness.to_array();
                let mut damping = bushing.damping.to_array();
                for (i, target) in bushing.viscoelastic_targets().into_iter().enumerate() {
                    let Some((target, band)) = target else {
                        continue;
                    };
                    let f = match (&target, bushing.hysteresis) {
                        (rubber::Target::ConstantQ { .. }, Some(h)) => h.reference(),
                        _ => (band[0] * band[1]).sqrt(),
                    };
                    let (storage, eta) = target.at(f);
                    stiffness[i] = storage;
                    damping[i] = storage * eta / (2.0 * std::f64::consts::PI * f);
                }
                bushing.stiffness = Axes6::from_array(stiffness);
                bushing.damping = Axes6::from_array(damping);
                bushing.hysteresis = None;
                bushing.dynamic_stiffness.clear();
            }
        }
        config
    }

    /// The same configuration with rubber's loss factor in the time domain (what `mountsim paper`
    /// sets beside the paper's viscous runs): every viscous bushing with a `loss_factor` takes
    /// `hysteresis` (that η held over `hysteresis.band_hz`, its `stiffness` the storage at
    /// `reference_hz`) instead of its dashpots. Bushings already fitted are left as they are.
    pub fn hysteretic(&self, hysteresis: Hysteresis) -> Config {
        let mut config = self.clone();
        for mount in &mut config.mounts {
            for (_, bushing) in mount.bushings_mut() {
                if bushing.is_viscoelastic() || bushing.loss_factor <= 0.0 {
                    continue;
                }
                bushing.hysteresis = Some(hysteresis);
                bushing.damping = Axes6::default();
            }
        }
        config
    }

    /// Whether some mount has a load-cell model (so measured and ideal forces differ).
    pub fn has_load_cells(&self) -> bool {
        self.mounts.iter().any(|m| m.sensor.is_some())
    }
}

/// Time-domain settings; the command line can override each.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Simulation {
    /// Output (tick) rate, Hz; the tick period in ns must be a whole number.
    #[serde(default = "Simulation::default_rate")]
    pub rate_hz: f64,
    /// Rapier steps per tick.
    #[serde(default = "Simulation::default_substeps")]
    pub substeps: u32,
    /// Seed of the virtual sensors' noise: the same seed gives the same run.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub seed: u64,
}

fn is_zero(v: &u64) -> bool {
    *v == 0
}

impl Simulation {
    fn default_rate() -> f64 {
        4000.0
    }

    fn default_substeps() -> u32 {
        8
    }

    /// The tick period in whole nanoseconds.
    pub fn period_ns(&self) -> u64 {
        (1e9 / self.rate_hz).round() as u64
    }
}

impl Default for Simulation {
    fn default() -> Self {
        Simulation {
            rate_hz: Simulation::default_rate(),
            substeps: Simulation::default_substeps(),
            seed: 0,
        }
    }
}

/// Gravity switch or vector.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Gravity {
    Enabled(bool),
    /// Acceleration of gravity in the base frame, m/s².
    Vector([f64; 3]),
}

impl Default for Gravity {
    fn default() -> Self {
        Gravity::Enabled(false)
    }
}

/// Standard gravity, m/s².
pub const STANDARD_GRAVITY: f64 = 9.80665;

impl Gravity {
    /// The acceleration vector in the base frame, m/s².
    pub fn acceleration(&self) -> [f64; 3] {
        match *self {
            Gravity::Enabled(true) => [0.0, 0.0, -STANDARD_GRAVITY],
            Gravity::Enabled(false) => [0.0; 3],
            Gravity::Vector(g) => g,
        }
    }
}

/// The drive unit (motor, inverter, gearbox) as one rigid body.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DriveUnit {
    /// kg.
    pub mass: f64,
    /// About the centre of mass, in base axes, kg·m².
    pub inertia: Inertia,
    /// Centre of mass in the base frame, m.
    #[serde(default)]
    pub center_of_mass: [f64; 3],
    /// Degrees of freedom held fixed (base axes), e.g. `[x, y, rx, ry, rz]` for the paper's Model A.
    #[serde(default)]
    pub locked: Vec<Dof>,
}

/// An inertia tensor: principal values on the diagonal, optional products of inertia (kg·m²).
/// The products are the tensor's off-diagonal entries (I_xy = −∫xy dm), so the tensor is
/// `[[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Inertia {
    pub xx: f64,
    pub yy: f64,
    pub zz: f64,
    #[serde(default)]
    pub xy: f64,
    #[serde(default)]
    pub xz: f64,
    #[serde(default)]
    pub yz: f64,
}

impl Inertia {
    /// The tensor as a symmetric matrix, kg·m².
    pub fn matrix(&self) -> nalgebra::Matrix3<f64> {
        nalgebra::Matrix3::new(
            self.xx, self.xy, self.xz, self.xy, self.yy, self.yz, self.xz, self.yz, self.zz,
        )
    }
}

/// One mount: a mass ring held between a base-side and a drive-unit-side bushing.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Mount {
    /// Unique; letters, digits and `_` (it becomes a ROS frame id and topic name).
    #[serde(deserialize_with = "a_string")]
    pub name: String,
    /// The mount's centre (ring centre of mass, and where both bushings act), base frame, m.
    pub position: [f64; 3],
    /// Mount frame relative to the base: roll, pitch, yaw in degrees (R = Rz(yaw)·Ry(pitch)·Rx(roll)).
    #[serde(default)]
    pub orientation_deg: [f64; 3],
    /// The mass ring's mass, kg.
    pub mass: f64,
    /// The ring's inertia about its centre of mass, mount frame, kg·m².
    pub inertia: Inertia,
    /// Degrees of freedom of the ring held fixed (base axes).
    #[serde(default)]
    pub locked: Vec<Dof>,
    /// Element between the base (sub-frame) and the ring; its wrench on the base is the transmitted force.
    pub base_bushing: Bushing,
    /// Element between the ring and the drive unit.
    pub unit_bushing: Bushing,
    /// The mount's load cell: noise, bias and bandwidth of what `/mount/force` reads. Without it
    /// the sensor is ideal.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sensor: Option<LoadCell>,
}

/// A load cell's imperfections, applied in the published axes (base axes, at the mount). Each is
/// off when omitted. Order: low-pass, then bias, then noise (so `noise_std` is what you read).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LoadCell {
    /// −3 dB bandwidth of a 2nd-order Butterworth low-pass (a conditioning amplifier's), Hz;
    /// below half the tick rate.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bandwidth_hz: Option<f64>,
    /// Standard deviation of white Gaussian noise on each component.
    #[serde(default)]
    pub noise_std: ForceTorque<f64>,
    /// Constant offset of each component.
    #[serde(default)]
    pub bias: ForceTorque<[f64; 3]>,
}

/// A value for the force part (N) and one for the torque part (N·m) of a wrench.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ForceTorque<T> {
    #[serde(default)]
    pub force: T,
    #[serde(default)]
    pub torque: T,
}

/// A 6-DOF linear visco-elastic element, diagonal in the mount frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Bushing {
    /// Translational N/m (`x y z`) and rotational N·m/rad (`rx ry rz`); with `hysteresis`, the
    /// storage stiffness at its `reference_hz`. A DOF with a `dynamic_stiffness` table may leave
    /// its entry out: loading sets it to the table's storage at the geometric middle of the
    /// table's frequencies (what the undamped modes and `--damping structural` use).
    #[serde(deserialize_with = "stiffness_entries")]
    pub stiffness: Axes6,
    /// Translational N·s/m and rotational N·m·s/rad; zero when omitted.
    #[serde(default)]
    pub damping: Axes6,
    /// Structural loss factor η for frequency-domain work: k̃ = k(1 + iη); with `hysteresis`,
    /// the loss factor it holds over its band.
    #[serde(default)]
    pub loss_factor: f64,
    /// The loss factor as a causal, passive model (a Prony fit, see [`crate::model::viscoelastic`])
    /// instead of viscous `damping`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hysteresis: Option<Hysteresis>,
    /// Measured dynamic stiffness of the DOFs it lists (storage and loss factor against
    /// frequency), fitted the same way; the other DOFs as `damping` or `hysteresis` say.
    #[serde(default, skip_serializing_if = "std::collections::BTreeMap::is_empty")]
    pub dynamic_stiffness: std::collections::BTreeMap<Dof, StiffnessTable>,
}

/// Where a bushing's loss factor is held in the time domain.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Hysteresis {
    /// Hz, low < high.
    pub band_hz: [f64; 2],
    /// Where the storage stiffness equals `stiffness`, Hz, inside the band; default: the band's
    /// geometric mean.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reference_hz: Option<f64>,
}

impl Hysteresis {
    pub fn reference(&self) -> f64 {
        self.reference_hz
            .unwrap_or_else(|| (self.band_hz[0] * self.band_hz[1]).sqrt())
    }
}

/// A measured dynamic stiffness: rows of (frequency Hz, storage N/m or N·m/rad, loss factor),
/// given inline (`table`) or as a CSV file (`file`, columns `frequency_hz,storage,loss_factor`,
/// relative to the configuration's folder), which loading reads into `table`.
///
/// Once read, the table is what is written (a recorded bag's configuration carries it, and stays
/// self-contained); `file` stays for the messages that name where a row came from.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StiffnessTable {
    #[serde(default)]
    pub file: Option<String>,
    #[serde(default)]
    pub table: Vec<[f64; 3]>,
}

impl Serialize for StiffnessTable {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeStruct;
        let mut out = serializer.serialize_struct("StiffnessTable", 1)?;
        match (&self.file, self.table.is_empty()) {
            (Some(file), true) => out.serialize_field("file", file)?,
            _ => out.serialize_field("table", &self.table)?,
        }
        out.end()
    }
}

impl Mount {
    /// Its two bushings by field name: `base_bushing`, then `unit_bushing`.
    pub fn bushings(&self) -> [(&'static str, &Bushing); 2] {
        [
            ("base_bushing", &self.base_bushing),
            ("unit_bushing", &self.unit_bushing),
        ]
    }

    /// [`Mount::bushings`], to change them.
    pub fn bushings_mut(&mut self) -> [(&'static str, &mut Bushing); 2] {
        [
            ("base_bushing", &mut self.base_bushing),
            ("unit_bushing", &mut self.unit_bushing),
        ]
    }
}

impl Bushing {
    /// Each DOF's dynamic-stiffness target and fit band, where it is not viscous.
    pub fn viscoelastic_targets(&self) -> [Option<(rubber::Target, [f64; 2])>; 6] {
        use rubber::Target;
        let stiffness = self.stiffness.to_array();
        std::array::from_fn(|i| {
            let dof = Dof::ALL[i];
            if let Some(t) = self.dynamic_stiffness.get(&dof) {
                let (first, last) = (t.table.first()?, t.table.last()?);
                return Some((Target::Table(t.table.clone()), [first[0], last[0]]));
            }
            let h = self.hysteresis?;
            (stiffness[i] > 0.0).then(|| {
                (
                    Target::ConstantQ {
                        stiffness: stiffness[i],
                        loss_factor: self.loss_factor,
                        reference_hz: h.reference(),
                    },
                    h.band_hz,
                )
            })
        })
    }

    /// Whether any DOF is not viscous.
    pub fn is_viscoelastic(&self) -> bool {
        self.hysteresis.is_some() || !self.dynamic_stiffness.is_empty()
    }
}

/// A bushing's `stiffness` as written: entries may be left out (NaN until loading fills them
/// from their table, or refuses), but a NaN written is refused here.
fn stiffness_entries<'de, D: serde::Deserializer<'de>>(d: D) -> Result<Axes6, D::Error> {
    #[derive(Deserialize)]
    #[serde(deny_unknown_fields)]
    struct Entries {
        x: Option<f64>,
        y: Option<f64>,
        z: Option<f64>,
        rx: Option<f64>,
        ry: Option<f64>,
        rz: Option<f64>,
    }
    let e = Entries::deserialize(d)?;
    let entries = [e.x, e.y, e.z, e.rx, e.ry, e.rz];
    if let Some(i) = entries.iter().position(|v| v.is_some_and(f64::is_nan)) {
        return Err(serde::de::Error::custom(format!(
            "`{}` is not a number",
            Dof::ALL[i].name()
        )));
    }
    Ok(Axes6::from_array(entries.map(|v| v.unwrap_or(f64::NAN))))
}

/// Six per-axis values: three translations then three rotations, in the mount frame.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Axes6 {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub rx: f64,
    pub ry: f64,
    pub rz: f64,
}

impl Axes6 {
    pub fn to_array(self) -> [f64; 6] {
        [self.x, self.y, self.z, self.rx, self.ry, self.rz]
    }

    pub fn from_array([x, y, z, rx, ry, rz]: [f64; 6]) -> Axes6 {
        Axes6 {
            x,
            y,
            z,
            rx,
            ry,
            rz,
        }
    }
}

/// A rigid-body degree of freedom in base axes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Dof {
    X,
    Y,
    Z,
    Rx,
    Ry,
    Rz,
}

impl Dof {
    pub const ALL: [Dof; 6] = [Dof::X, Dof::Y, Dof::Z, Dof::Rx, Dof::Ry, Dof::Rz];

    /// Position in a (translation, rotation) 6-vector.
    pub fn index(self) -> usize {
        self as usize
    }

    pub fn name(self) -> &'static str {
        ["x", "y", "z", "rx", "ry", "rz"][self.index()]
    }
}

impl fmt::Display for Dof {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Read from its name as a string, not as an enum: a DOF keys the maps of stiffness tables, and
/// only a key read as a string is named in an error's field path (`dynamic_stiffness.z`, not `?`).
impl<'de> Deserialize<'de> for Dof {
    fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        struct Name;
        impl serde::de::Visitor<'_> for Name {
            type Value = Dof;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str("a degree of freedom: x, y, z, rx, ry or rz")
            }
            fn visit_str<E: serde::de::Error>(self, name: &str) -> Result<Dof, E> {
                const NAMES: &[&str] = &["x", "y", "z", "rx", "ry", "rz"];
                Dof::ALL
                    .into_iter()
                    .find(|dof| dof.name() == name)
                    .ok_or_else(|| E::unknown_variant(name, NAMES))
            }
        }
        deserializer.deserialize_str(Name)
    }
}

/// Which half of a wrench.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum WrenchKind {
    Force,
    Torque,
}

/// Cartesian axis.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Axis {
    X,
    Y,
    Z,
}

impl Axis {
    pub fn index(self) -> usize {
        self as usize
    }
}

/// One wrench component, written `force.z` or `torque.x`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Component {
    pub kind: WrenchKind,
    pub axis: Axis,
}

impl Component {
    pub const fn new(kind: WrenchKind, axis: Axis) -> Self {
        Component { kind, axis }
    }

    /// Every component, in a (force, torque) 6-vector's order.
    pub const ALL: [Component; 6] = [
        Component::new(WrenchKind::Force, Axis::X),
        Component::new(WrenchKind::Force, Axis::Y),
        Component::new(WrenchKind::Force, Axis::Z),
        Component::new(WrenchKind::Torque, Axis::X),
        Component::new(WrenchKind::Torque, Axis::Y),
        Component::new(WrenchKind::Torque, Axis::Z),
    ];

    /// Position in a (force, torque) 6-vector.
    pub fn index(self) -> usize {
        match self.kind {
            WrenchKind::Force => self.axis.index(),
            WrenchKind::Torque => 3 + self.axis.index(),
        }
    }

    /// SI unit of this component.
    pub fn unit(self) -> &'static str {
        match self.kind {
            WrenchKind::Force => "N",
            WrenchKind::Torque => "N·m",
        }
    }
}

impl fmt::Display for Component {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let kind = match self.kind {
            WrenchKind::Force => "force",
            WrenchKind::Torque => "torque",
        };
        let axis = ["x", "y", "z"][self.axis.index()];
        write!(f, "{kind}.{axis}")
    }
}

/// A selector that names nothing: a wrench component (`force.z`), an input
/// (`mount_2.actuator.force.z`) or a sensor (`total.force.z`) written wrong.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum SelectorError {
    #[error("`{0}` is not a wrench component: expected force|torque.x|y|z")]
    NotAComponent(String),
    #[error("`{text}`: `{kind}` is neither `force` nor `torque`")]
    Kind { text: String, kind: String },
    #[error("`{text}`: axis `{axis}` is not x, y or z")]
    Axis { text: String, axis: String },
    #[error("`{0}`: name the mount whose actuator it drives, e.g. mount_2.actuator.force.z")]
    NoMount(String),
    /// Neither a component of the drive unit nor an actuator's.
    #[error("{0} (or <mount>.actuator.force|torque.x|y|z for an actuator)")]
    NotAnInput(Box<SelectorError>),
    #[error("empty location: expected `total` or a mount name")]
    EmptyLocation,
    #[error(
        "`{0}` is not a sensor: expected total|<mount>.force|torque.x|y|z, e.g. total.force.z"
    )]
    NotASensor(String),
}

impl std::str::FromStr for Component {
    type Err = SelectorError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let (kind, axis) = s
            .split_once('.')
            .ok_or_else(|| SelectorError::NotAComponent(s.into()))?;
        let kind = match kind {
            "force" => WrenchKind::Force,
            "torque" => WrenchKind::Torque,
            _ => {
                return Err(SelectorError::Kind {
                    text: s.into(),
                    kind: kind.into(),
                })
            }
        };
        let axis = match axis {
            "x" => Axis::X,
            "y" => Axis::Y,
            "z" => Axis::Z,
            _ => {
                return Err(SelectorError::Axis {
                    text: s.into(),
                    axis: axis.into(),
                })
            }
        };
        Ok(Component { kind, axis })
    }
}

impl Serialize for Component {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

impl<'de> Deserialize<'de> for Component {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let s = String::deserialize(d)?;
        s.parse().map_err(serde::de::Error::custom)
    }
}

/// Where an input acts, written `torque.x` (on the drive unit, at its centre of mass) or
/// `mount_2.actuator.force.z` (mount_2's actuator: between the drive unit and the base at the
/// mount's position, pushing the unit along +z and the base along −z). Base axes.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct Input {
    /// The mount whose actuator it drives; `None`: the drive unit.
    pub actuator: Option<String>,
    pub component: Component,
}

impl Input {
    /// A wrench component on the drive unit.
    pub fn drive_unit(component: Component) -> Input {
        Input {
            actuator: None,
            component,
        }
    }

    /// A wrench component of one mount's actuator.
    pub fn actuator(mount: &str, component: Component) -> Input {
        Input {
            actuator: Some(mount.to_string()),
            component,
        }
    }
}

impl From<Component> for Input {
    fn from(component: Component) -> Input {
        Input::drive_unit(component)
    }
}

impl fmt::Display for Input {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match &self.actuator {
            Some(mount) => write!(f, "{mount}.actuator.{}", self.component),
            None => write!(f, "{}", self.component),
        }
    }
}

impl std::str::FromStr for Input {
    type Err = SelectorError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.rsplit_once(".actuator.") {
            Some((mount, component)) if !mount.is_empty() => Ok(Input {
                actuator: Some(mount.to_string()),
                component: component.parse()?,
            }),
            Some(_) => Err(SelectorError::NoMount(s.into())),
            None => s
                .parse()
                .map(Input::drive_unit)
                .map_err(|e| SelectorError::NotAnInput(Box::new(e))),
        }
    }
}

impl Serialize for Input {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

impl<'de> Deserialize<'de> for Input {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let s = String::deserialize(d)?;
        s.parse().map_err(serde::de::Error::custom)
    }
}

/// One excitation term: a signal on a wrench component of the drive unit or of an actuator.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Excitation {
    /// What it drives: `force.z`, `torque.x`, … on the drive unit, or `mount_2.actuator.force.z`.
    pub component: Input,
    pub signal: Signal,
}

/// Defines [`Signal`] and its by-name twin from one list of variants.
macro_rules! signals {
    ($( $(#[$doc:meta])* $variant:ident { $( $(#[$attr:meta])* $field:ident : $ty:ty ),* $(,)? } ),* $(,)?) => {
        /// A time signal; `amplitude` is in N or N·m according to the component it drives.
        /// Written `{type: chirp, f0_hz: …}`.
        #[derive(Debug, Clone, PartialEq, Serialize)]
        #[serde(tag = "type", rename_all = "snake_case")]
        pub enum Signal {
            $( $(#[$doc])* $variant { $( $(#[$attr])* $field: $ty ),* } ),*
        }

        /// The same signals keyed by name (`{chirp: {f0_hz: …}}`). serde reads an internally
        /// tagged enum through a buffer that forgets field paths (an error inside named only
        /// `excitation[0].signal`); an externally tagged one keeps them.
        #[derive(Deserialize)]
        #[serde(rename_all = "snake_case", deny_unknown_fields)]
        enum SignalByName {
            $( $variant { $( $(#[$attr])* $field: $ty ),* } ),*
        }

        impl From<SignalByName> for Signal {
            fn from(signal: SignalByName) -> Signal {
                match signal {
                    $( SignalByName::$variant { $( $field ),* } => Signal::$variant { $( $field ),* } ),*
                }
            }
        }
    };
}

signals! {
    /// Linear chirp a·sin(2π(f0 t + (f1 − f0) t² / 2T)) for 0 ≤ t ≤ T, zero after.
    Chirp {
        f0_hz: f64,
        f1_hz: f64,
        duration_s: f64,
        amplitude: f64,
    },
    /// a·sin(2π f t + φ).
    Sine {
        frequency_hz: f64,
        amplitude: f64,
        #[serde(default)]
        phase_deg: f64,
    },
    /// A sum of sines.
    MultiSine { tones: Vec<Tone> },
    /// Seeded Gaussian noise band-limited to `band_hz`, with the given RMS.
    Noise {
        #[serde(deserialize_with = "exactly")]
        band_hz: [f64; 2],
        rms: f64,
        #[serde(default)]
        seed: u64,
    },
    /// Electric-motor run-up: torque ripple at the given orders of a motor speed ramped linearly.
    MotorRunup {
        #[serde(deserialize_with = "exactly")]
        speed_rpm: [f64; 2],
        duration_s: f64,
        orders: Vec<Order>,
    }
}

impl<'de> Deserialize<'de> for Signal {
    /// Reads `{type: NAME, …fields}` as `{NAME: {…fields}}`, so that an error names its field.
    fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> Result<Signal, D::Error> {
        use serde::de::Error;
        use serde_value::Value;
        let Value::Map(mut fields) = Value::deserialize(deserializer)? else {
            return Err(D::Error::custom(
                "expected a mapping such as {type: chirp, f0_hz: 1.0, …}",
            ));
        };
        let kind = fields
            .remove(&Value::String("type".into()))
            .ok_or_else(|| D::Error::missing_field("type"))?;
        let by_name = Value::Map([(kind, Value::Map(fields))].into_iter().collect());
        let deserializer =
            serde_value::ValueDeserializer::<serde_value::DeserializerError>::new(by_name);
        serde_path_to_error::deserialize::<_, SignalByName>(deserializer)
            .map(Signal::from)
            .map_err(|e| {
                // The path starts with the variant's name: the field is what follows it.
                let path = e.path().to_string();
                match path.split_once('.') {
                    Some((_, field)) if !field.is_empty() => {
                        D::Error::custom(format!("field `{field}`: {}", e.inner()))
                    }
                    _ => D::Error::custom(e.inner()),
                }
            })
    }
}

/// One tone of a multi-sine.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Tone {
    pub frequency_hz: f64,
    pub amplitude: f64,
    #[serde(default)]
    pub phase_deg: f64,
}

/// One ripple order of a motor run-up: frequency = order × shaft speed.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Order {
    pub order: f64,
    pub amplitude: f64,
}

/// A name must be written as a string: YAML's `null`, `true` or `12` would otherwise become the
/// names "null", "true" or "12".
/// Exactly `N` numbers. A signal's fields are read through a value tree (see
/// [`Signal::deserialize`]) whose sequences do not check their length against a fixed-size
/// array: `band_hz: [10, 100, 1000]` was read as `[10, 100]`.
fn exactly<'de, D: serde::Deserializer<'de>, const N: usize>(
    deserializer: D,
) -> Result<[f64; N], D::Error> {
    let numbers = Vec::<f64>::deserialize(deserializer)?;
    let count = numbers.len();
    numbers
        .try_into()
        .map_err(|_| serde::de::Error::invalid_length(count, &format!("{N} numbers").as_str()))
}

fn a_string<'de, D: serde::Deserializer<'de>>(deserializer: D) -> Result<String, D::Error> {
    struct Text;
    impl serde::de::Visitor<'_> for Text {
        type Value = String;
        fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
            f.write_str("a name (a string)")
        }
        fn visit_str<E: serde::de::Error>(self, v: &str) -> Result<String, E> {
            Ok(v.to_string())
        }
    }
    deserializer.deserialize_any(Text)
}

/// Why a configuration could not be used. Every variant names where the problem is.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("{origin}: cannot read: {source}")]
    Io {
        origin: String,
        #[source]
        source: crate::file::FileError,
    },
    #[error("{origin}: field `{field}`: {message}")]
    Parse {
        origin: String,
        field: String,
        message: String,
    },
    #[error("{origin}: {}", validate::join(.errors))]
    Invalid {
        origin: String,
        errors: Vec<FieldError>,
    },
}

impl ConfigError {
    /// The field paths this error names (for tests and tools).
    pub fn fields(&self) -> Vec<String> {
        match self {
            ConfigError::Io { .. } => Vec::new(),
            ConfigError::Parse { field, .. } => vec![field.clone()],
            ConfigError::Invalid { errors, .. } => errors.iter().map(|e| e.field.clone()).collect(),
        }
    }
}

impl Config {
    /// Parses YAML text and checks every field. `origin` (a file name or `built-in b0`) prefixes
    /// every error. Whether the model the fields describe can be solved (nothing left free to
    /// move at 0 Hz) is the model's check: [`crate::linear::LinearModel::solvable`].
    pub fn from_yaml_str(text: &str, origin: &str) -> Result<Config, ConfigError> {
        Config::parse(text, origin, Path::new("."))
    }

    /// Parses, reads the `dynamic_stiffness` files (relative to `folder`) into their tables,
    /// and validates.
    fn parse(text: &str, origin: &str, folder: &Path) -> Result<Config, ConfigError> {
        let mut config: Config = yaml::from_str(text).map_err(|e| ConfigError::Parse {
            origin: origin.to_string(),
            field: e.path,
            message: e.message,
        })?;
        let mut errors = validate::read_stiffness_tables(&mut config, folder);
        if errors.is_empty() {
            errors = validate::validate(&config);
        }
        if errors.is_empty() {
            Ok(config)
        } else {
            Err(ConfigError::Invalid {
                origin: origin.to_string(),
                errors,
            })
        }
    }

    /// This configuration, changed in code (a run's overrides, a study's parameter), checked again
    /// as a file would be; `origin` names the change in errors. Its tables were read already.
    pub fn revalidated(self, origin: &str) -> Result<Config, ConfigError> {
        let errors = validate::validate(&self);
        if errors.is_empty() {
            Ok(self)
        } else {
            Err(ConfigError::Invalid {
                origin: origin.to_string(),
                errors,
            })
        }
    }

    /// Reads, parses and validates a YAML file.
    pub fn load(path: &Path) -> Result<Config, ConfigError> {
        let origin = path.display().to_string();
        let text = read_text_file(path, yaml::MAX_BYTES).map_err(|source| ConfigError::Io {
            origin: origin.clone(),
            source,
        })?;
        let folder = path.parent().filter(|p| !p.as_os_str().is_empty());
        Config::parse(&text, &origin, folder.unwrap_or(Path::new(".")))
    }

    /// A file path, or the name of a built-in model (`a0` … `c1`).
    pub fn resolve(spec: &str) -> Result<Config, ConfigError> {
        let path = Path::new(spec);
        if path.exists() {
            return Config::load(path);
        }
        match builtin(spec) {
            Some(config) => config,
            None => Err(ConfigError::Io {
                origin: spec.to_string(),
                source: std::io::Error::new(
                    std::io::ErrorKind::NotFound,
                    format!(
                        "no such file, and not a built-in model (built-in: {})",
                        builtin_names().join(", ")
                    ),
                )
                .into(),
            }),
        }
    }

    /// `spec` resolved as in [`Config::resolve`], or the built-in default model (`b0`) when absent.
    pub fn resolve_or_default(spec: Option<&str>) -> Result<Config, ConfigError> {
        Config::resolve(spec.unwrap_or(DEFAULT_MODEL))
    }

    /// The configuration as YAML (for embedding in recordings and reports).
    pub fn to_yaml(&self) -> String {
        yaml::to_string(self).unwrap_or_default()
    }

    /// The mount with this name, if any.
    pub fn mount(&self, name: &str) -> Option<&Mount> {
        self.mounts.iter().find(|m| m.name == name)
    }
}
