//! The limits of the time step: the control parameters ([`TimeStepping`]), the built-in
//! candidates of one step ([`StepLimits`]) and the ones plugins add ([`PluginStepLimits`]),
//! and what a step that broke one of them was ([`StepReport`], [`likely_cause`]).

use crate::clock::DtLimit;
use crate::error::{SphError, SphResult};
use bevy_ecs::prelude::*;

/// The candidate steps (s).
#[derive(Copy, Clone, Debug, Default, PartialEq)]
pub struct StepLimits {
    /// Acoustic limit.
    pub acoustic: f64,
    /// Viscous limit (infinite when inviscid).
    pub viscous: f64,
    /// Force limit (infinite when no force acts).
    pub force: f64,
}

impl StepLimits {
    /// The smallest limit, `dt_max` and `fixed` applied, and which one it is.
    pub fn choose(&self, stepping: &TimeStepping) -> (f64, DtLimit) {
        if let Some(dt) = stepping.fixed {
            return (dt, DtLimit::Fixed);
        }
        let mut best = (self.acoustic, DtLimit::Acoustic);
        for cand in [
            (self.viscous, DtLimit::Viscous),
            (self.force, DtLimit::Force),
            (stepping.dt_max, DtLimit::Maximum),
        ] {
            if cand.0 < best.0 {
                best = cand;
            }
        }
        best
    }

    /// [`choose`](Self::choose) with the plugins' limits too (the first of equal ones wins:
    /// the built-in limits, then the plugins' in registration order).
    pub fn choose_with(
        &self,
        stepping: &TimeStepping,
        plugins: &PluginStepLimits,
    ) -> (f64, DtLimit) {
        let mut best = self.choose(stepping);
        if stepping.fixed.is_some() {
            return best;
        }
        for (&name, &dt) in plugins.names.iter().zip(&plugins.proposed) {
            if dt < best.0 {
                best = (dt, DtLimit::Plugin(name));
            }
        }
        best
    }
}

/// What the last time-step pass found: the step just taken and the limits the new state
/// implies; the diagnostics use it to explain an energy rise.
#[derive(Resource, Copy, Clone, Debug, Default, PartialEq)]
pub struct StepReport {
    /// The step just taken (s).
    pub dt_used: f64,
    /// The limits of the state after it.
    pub limits: StepLimits,
}

impl StepReport {
    /// The limit the step just taken violated, if any (see [`likely_cause`]).
    pub fn violated(&self, stepping: &TimeStepping) -> Option<String> {
        let acoustic = self.dt_used / (self.limits.acoustic / stepping.cfl);
        let viscous = self.dt_used / (self.limits.viscous / stepping.viscous);
        if acoustic > 1.0 {
            Some(format!(
                "dt was {acoustic:.2}x the acoustic CFL limit h/(c+|u|)"
            ))
        } else if viscous > 1.0 {
            Some(format!(
                "viscous limit exceeded: dt was {viscous:.2}x rho h^2 / (2 mu + lambda)"
            ))
        } else {
            None
        }
    }
}

/// The most likely cause of a blow-up, from the step just taken (`dt_used`, s) and the limits
/// the state now implies.
/// The step is compared with the stability limits themselves (factor 1), not with the safety
/// factors.
pub fn likely_cause(
    dt_used: f64,
    limits: &StepLimits,
    stepping: &TimeStepping,
    rho_ratio: f64,
    pressure: f64,
) -> String {
    if let Some(limit) = (StepReport {
        dt_used,
        limits: *limits,
    })
    .violated(stepping)
    {
        limit
    } else if pressure < 0.0 && rho_ratio < 1.0 {
        "tensile instability: negative pressure where the density fell below rho0 (free surface or expansion)".into()
    } else if rho_ratio > 1.0 {
        "strong compression: particles are being pushed together faster than the pressure resolves (raise c0 or lower dt)".into()
    } else {
        "not one of the step's limits: check h/dx, the initial state and the model".into()
    }
}

/// The time-step limits plugins add to the built-in ones (ecsph's extension point): each a
/// name a plugin registers ([`SphPlugin::time_step_limits`](crate::plugin::SphPlugin::time_step_limits))
/// and a step (s) its systems propose every step, in any set before `Timestep`
/// ([`propose`](Self::propose); e.g. where they compute the force whose stability it bounds).
/// [`time_step`](super::time_step) takes the smallest of these and the built-in limits, over
/// every rank of a distributed run, clears the proposals, and names the limit that set `dt`
/// ([`DtLimit::Plugin`]) in the clock and the diagnostics. A limit not proposed in a step
/// does not bound it.
#[derive(Resource, Clone, Debug, Default, PartialEq)]
pub struct PluginStepLimits {
    names: Vec<&'static str>,
    proposed: Vec<f64>,
}

impl PluginStepLimits {
    /// Registers a limit named `name` (done by the builder for each plugin's
    /// [`time_step_limits`](crate::plugin::SphPlugin::time_step_limits)).
    ///
    /// # Errors
    /// [`SphError::InvalidParameter`] if the name is a built-in limit's or already registered.
    pub fn register(&mut self, name: &'static str) -> SphResult<()> {
        if DtLimit::from_name(name).is_some() || self.names.contains(&name) {
            return Err(SphError::InvalidParameter {
                name: "time_step_limits",
                value: f64::NAN,
                reason: "a time-step limit's name must differ from the built-in ones \
                         (acoustic, viscous, force, maximum, fixed, none) and from every other \
                         plugin's",
            });
        }
        self.names.push(name);
        self.proposed.push(f64::INFINITY);
        Ok(())
    }

    /// Proposes `dt` (s) for the limit `name` this step; several proposals keep the smallest.
    ///
    /// # Errors
    /// [`SphError::InvalidParameter`] if `name` was not registered, or `dt` is not positive.
    pub fn propose(&mut self, name: &str, dt: f64) -> SphResult<()> {
        let Some(k) = self.names.iter().position(|&n| n == name) else {
            return Err(SphError::InvalidParameter {
                name: "PluginStepLimits::propose",
                value: dt,
                reason: "no plugin registered a time-step limit of this name \
                         (SphPlugin::time_step_limits)",
            });
        };
        if !(dt > 0.0) {
            return Err(SphError::InvalidParameter {
                name: "PluginStepLimits::propose",
                value: dt,
                reason: "a time-step limit must be positive (infinite for none)",
            });
        }
        self.proposed[k] = self.proposed[k].min(dt);
        Ok(())
    }

    /// The registered names, in registration order.
    pub fn names(&self) -> &[&'static str] {
        &self.names
    }

    /// This step's proposals (s; infinite where none came), in registration order.
    pub fn proposed(&self) -> &[f64] {
        &self.proposed
    }

    /// The proposals, replaced by `values` (a distributed run's minima over the ranks).
    pub(crate) fn proposed_mut(&mut self) -> &mut [f64] {
        &mut self.proposed
    }

    /// Forgets this step's proposals.
    pub(crate) fn clear(&mut self) {
        self.proposed.fill(f64::INFINITY);
    }

    /// The [`DtLimit`] of the built-in or registered limit `name` (how a restart reads the
    /// limit named in a snapshot).
    pub fn limit(&self, name: &str) -> Option<DtLimit> {
        DtLimit::from_name(name).or_else(|| {
            self.names
                .iter()
                .find(|&&n| n == name)
                .map(|&n| DtLimit::Plugin(n))
        })
    }
}

/// Time-step control (the explicit limits of weakly-compressible SPH, Monaghan 1992 and
/// Morris et al. 1997, with the viscous limit on the longitudinal viscosity):
/// `dt = min(C_cfl h / (c0 + |u|max), C_nu rho_min h^2 / mu_L, C_f sqrt(h / |a|max), dt_max)`.
#[derive(Resource, Copy, Clone, Debug, PartialEq)]
pub struct TimeStepping {
    /// Acoustic CFL factor `C_cfl`.
    pub cfl: f64,
    /// Viscous factor `C_nu`.
    pub viscous: f64,
    /// Force factor `C_f`.
    pub force: f64,
    /// Upper bound on `dt` (s).
    pub dt_max: f64,
    /// A fixed step (s), overriding the limits (for convergence studies).
    pub fixed: Option<f64>,
}

impl TimeStepping {
    /// Checks the factors (finite, positive) and `dt_max` (positive).
    pub fn validate(&self) -> Result<(), SphError> {
        let positive = crate::error::require_positive;
        positive("time_stepping.cfl", self.cfl)?;
        positive("time_stepping.viscous", self.viscous)?;
        positive("time_stepping.force", self.force)?;
        if !(self.dt_max > 0.0) {
            return Err(SphError::InvalidParameter {
                name: "time_stepping.dt_max",
                value: self.dt_max,
                reason: "must be positive",
            });
        }
        if let Some(dt) = self.fixed {
            positive("time_stepping.fixed", dt)?;
        }
        Ok(())
    }
}

impl Default for TimeStepping {
    fn default() -> Self {
        Self {
            cfl: 0.25,
            viscous: 0.125,
            force: 0.25,
            dt_max: f64::INFINITY,
            fixed: None,
        }
    }
}
