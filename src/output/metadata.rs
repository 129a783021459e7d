//! The run's key-value metadata, written into every file, and the table layout's version.

use bevy_ecs::prelude::*;

/// Run-level metadata written into every file (`ecsph.<key>`).
#[derive(Resource, Clone, Debug, Default, PartialEq)]
pub struct RunMetadata(pub Vec<(String, String)>);

impl RunMetadata {
    /// The value of `key` (without the `ecsph.` prefix).
    pub fn get(&self, key: &str) -> Option<&str> {
        self.0
            .iter()
            .find(|(k, _)| k == key)
            .map(|(_, v)| v.as_str())
    }
    /// Sets `key` to `value`.
    pub fn set(&mut self, key: &str, value: impl ToString) {
        let value = value.to_string();
        match self.0.iter_mut().find(|(k, _)| k == key) {
            Some(kv) => kv.1 = value,
            None => self.0.push((key.to_string(), value)),
        }
    }
}

/// Key-value metadata prefix.
pub const META_PREFIX: &str = "ecsph.";

/// The version of the table layout, written as `ecsph.schema_version` into every file.
/// A restart reads every version up to this one and refuses a newer one with
/// [`SphError::Restart`](crate::error::SphError::Restart) naming both.
///
/// - 0 (no key; ecsph 0.1.0 before the key existed): the particle table as in version 1;
///   the diagnostics' `internal` and `total` included the constant `sum m c_v T0`, and
///   the diagnostics fields and the particle table's `time` carried no unit.
/// - 1: `internal` and `total` relative to the EOS reference state
///   (`ecsph.internal_energy_reference`, J/kg), units on every field.
/// - 2: the diagnostics gain `inside_walls`, `wall_corrections` (fluid particles found in a
///   wall, and put back on its surface, in that step) and `wall_depth_max` (m, the deepest);
///   the particle table is unchanged.
/// - 3: the diagnostics gain `wall_work` (J, the work of the walls on the fluid); the
///   particle table gains `surface_vx, surface_vy[, surface_vz]` (m/s, sliding walls) in
///   scenes with walls and `body, x0, y0[, z0]` (wall bodies in prescribed motion) where a
///   scene has them, and snapshots carry `ecsph.wall_work` and `ecsph.wall_power`.
/// - 4: the diagnostics end with a `work_<name>` column (J) per plugin work term, then the
///   plugins' registered columns; `inside_walls`, `wall_corrections` and `wall_depth_max`
///   are the walls' registered columns, present in scenes with walls only; the particle
///   table is unchanged.
pub const SCHEMA_VERSION: u32 = 4;
