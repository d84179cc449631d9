//! Virtual force sensors: which transmitted wrench is read.
//!
//! A mount's sensor sits between the base-side bushing and the base: it reads that bushing's wrench on
//! the base, in base axes, at the mount's position. The `total` sensor sums every mount's force and
//! takes moments about the base origin.

use std::fmt;
use std::str::FromStr;

use crate::config::{Component, SelectorError};

/// Where a transmitted wrench is read.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub enum Location {
    /// Sum over all mounts, moments about the base origin.
    Total,
    /// One mount, by name.
    Mount(String),
}

impl fmt::Display for Location {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Location::Total => f.write_str("total"),
            Location::Mount(name) => f.write_str(name),
        }
    }
}

impl FromStr for Location {
    type Err = SelectorError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "" => Err(SelectorError::EmptyLocation),
            "total" => Ok(Location::Total),
            name => Ok(Location::Mount(name.to_string())),
        }
    }
}

/// One component of one sensor, written `total.force.z` or `mount_1.torque.x`.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct Sensor {
    pub location: Location,
    pub component: Component,
}

impl fmt::Display for Sensor {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}.{}", self.location, self.component)
    }
}

impl FromStr for Sensor {
    type Err = SelectorError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let mut parts = s.rsplitn(3, '.');
        let (axis, kind, location) = match (parts.next(), parts.next(), parts.next()) {
            (Some(a), Some(k), Some(l)) => (a, k, l),
            _ => return Err(SelectorError::NotASensor(s.into())),
        };
        Ok(Sensor {
            location: location.parse()?,
            component: format!("{kind}.{axis}").parse()?,
        })
    }
}
