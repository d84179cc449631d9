//! `ros2msg` schema text, built from the `.msg` files in `msg/` the way rosbag2 builds it: the root
//! definition, then each dependency once, sorted and depth-first, each behind a line of 80 `=` and
//! `MSG: <package>/<Type>` (the type as written in the .msg, with the current package if it has none).

use std::collections::BTreeSet;

/// The message definitions mountsim records, verbatim.
const DEFINITIONS: [(&str, &str); 5] = [
    (
        "geometry_msgs/WrenchStamped",
        include_str!("../../../../msg/WrenchStamped.msg"),
    ),
    (
        "geometry_msgs/Wrench",
        include_str!("../../../../msg/Wrench.msg"),
    ),
    (
        "geometry_msgs/Vector3",
        include_str!("../../../../msg/Vector3.msg"),
    ),
    (
        "std_msgs/Header",
        include_str!("../../../../msg/Header.msg"),
    ),
    (
        "builtin_interfaces/Time",
        include_str!("../../../../msg/Time.msg"),
    ),
];

/// The ROS 2 type name of the messages we write.
pub const WRENCH_STAMPED: &str = "geometry_msgs/msg/WrenchStamped";

/// The ROS 2 type name of a shaft's angle and speed, read from bags made elsewhere.
pub const JOINT_STATE: &str = "sensor_msgs/msg/JointState";

const PRIMITIVES: [&str; 17] = [
    "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16", "int32",
    "uint32", "int64", "uint64", "string", "wstring", "time", "duration",
];

fn definition(name: &str) -> Option<&'static str> {
    DEFINITIONS
        .iter()
        .find(|(n, _)| *n == name)
        .map(|(_, text)| *text)
}

/// Field types of a definition that are messages, as `package/Type`.
fn dependencies(package: &str, text: &str) -> BTreeSet<String> {
    text.lines()
        .map(|line| line.split('#').next().unwrap_or("").trim())
        .filter(|line| !line.is_empty() && !line.contains('='))
        .filter_map(|line| line.split_whitespace().next())
        .map(|ty| ty.split('[').next().unwrap_or(ty))
        .filter(|ty| !PRIMITIVES.contains(ty))
        .map(|ty| {
            if ty.contains('/') {
                ty.to_string()
            } else {
                format!("{package}/{ty}")
            }
        })
        .collect()
}

fn append(package_type: &str, out: &mut String, seen: &mut BTreeSet<String>) {
    let Some(text) = definition(package_type) else {
        return;
    };
    let package = package_type.split('/').next().unwrap_or("");
    for dep in dependencies(package, text) {
        if seen.insert(dep.clone()) {
            if let Some(dep_text) = definition(&dep) {
                out.push('\n');
                out.push_str(&"=".repeat(80));
                out.push_str("\nMSG: ");
                out.push_str(&dep);
                out.push('\n');
                out.push_str(dep_text);
                append(&dep, out, seen);
            }
        }
    }
}

/// The schema text for a full type name like `geometry_msgs/msg/WrenchStamped`.
pub fn ros2msg(type_name: &str) -> Option<String> {
    let short = type_name.replace("/msg/", "/");
    let mut out = definition(&short)?.to_string();
    let mut seen = BTreeSet::new();
    append(&short, &mut out, &mut seen);
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wrench_stamped_in_rosbag2_order() {
        let text = ros2msg(WRENCH_STAMPED).unwrap();
        let sections: Vec<&str> = text.lines().filter(|l| l.starts_with("MSG: ")).collect();
        // Sorted at each level, depth-first: Wrench (then its Vector3), then std_msgs/Header (then Time).
        assert_eq!(
            sections,
            [
                "MSG: geometry_msgs/Wrench",
                "MSG: geometry_msgs/Vector3",
                "MSG: std_msgs/Header",
                "MSG: builtin_interfaces/Time"
            ]
        );
        assert!(text.starts_with(
            "# A wrench with reference coordinate frame and timestamp\nstd_msgs/Header header\n"
        ));
        let separator = format!("\n{}\nMSG: ", "=".repeat(80));
        assert_eq!(text.matches(&separator).count(), 4);
    }
}
