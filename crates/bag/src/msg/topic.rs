//! The topics mountsim publishes, records and listens to (each under the node's namespace, except
//! `/clock` and `/tf_static`).

/// Each mount's transmitted wrench (frame_id = mount name).
pub const MOUNT_FORCE: &str = "/mount/force";
/// Each mount's ideal transmitted wrench, recorded (and published) only when a mount has a
/// load-cell model: then `/mount/force` carries what the load cells read.
pub const MOUNT_FORCE_IDEAL: &str = "/mount/force_ideal";
/// The sum over mounts (frame `base`, moments about the base origin).
pub const TOTAL_FORCE: &str = "/mount/total_force";
/// The wrench applied to the drive unit (frame `drive_unit`).
pub const EXCITATION_APPLIED: &str = "/excitation/applied";
/// The node's default excitation input (frame `drive_unit`), summed with the built-in excitation.
pub const EXCITATION_TORQUE: &str = "/excitation/torque";

/// `/mount/<mount>/<leaf>`: a per-mount topic, e.g. `/mount/mount_2/force` or the actuator input
/// `/mount/mount_2/actuator`.
pub fn per_mount(mount: &str, leaf: &str) -> String {
    format!("/mount/{mount}/{leaf}")
}

/// A mount's actuator input: a wrench between drive unit and base at the mount.
pub fn actuator(mount: &str) -> String {
    per_mount(mount, "actuator")
}
