//! Simulated time: the step count, the time and the next step, and which limit set it.

use bevy_ecs::prelude::*;

/// Simulated time and step count.
#[derive(Resource, Clone, Debug, Default, PartialEq)]
pub struct Clock {
    /// Simulated time `t` (s).
    pub time: f64,
    /// Completed steps.
    pub step: u64,
    /// The step to take next (s), set by the time-step system.
    pub dt: f64,
    /// Which limit set `dt`.
    pub limit: DtLimit,
    /// Whether forces have been evaluated once, so that the integrator may kick.
    pub ready: bool,
    /// The first step's `dt` (s), the reference of the `dt` floor.
    pub first_dt: f64,
}

/// Which constraint set the time step.
#[derive(Copy, Clone, Debug, Default, PartialEq, Eq, Hash)]
pub enum DtLimit {
    /// Not yet computed.
    #[default]
    None,
    /// Acoustic CFL: `C_cfl h / (c + |u|max)`.
    Acoustic,
    /// Viscous: `C_nu rho h^2 / mu_L`, `mu_L = 2 mu + lambda`.
    Viscous,
    /// Force: `C_f sqrt(h / |a|max)`.
    Force,
    /// The user's maximum step.
    Maximum,
    /// A fixed step set by the user.
    Fixed,
    /// A limit a plugin added, by the name it registered
    /// ([`SphPlugin::time_step_limits`](crate::plugin::SphPlugin::time_step_limits)).
    Plugin(&'static str),
}

impl DtLimit {
    /// Lower-case name for tables.
    pub fn name(self) -> &'static str {
        match self {
            DtLimit::None => "none",
            DtLimit::Acoustic => "acoustic",
            DtLimit::Viscous => "viscous",
            DtLimit::Force => "force",
            DtLimit::Maximum => "maximum",
            DtLimit::Fixed => "fixed",
            DtLimit::Plugin(name) => name,
        }
    }

    /// Parses [`DtLimit::name`] of a built-in limit (a plugin's:
    /// [`PluginStepLimits::limit`](crate::systems::timestep::PluginStepLimits::limit)).
    pub fn from_name(name: &str) -> Option<Self> {
        [
            DtLimit::None,
            DtLimit::Acoustic,
            DtLimit::Viscous,
            DtLimit::Force,
            DtLimit::Maximum,
            DtLimit::Fixed,
        ]
        .into_iter()
        .find(|l| l.name() == name)
    }
}
