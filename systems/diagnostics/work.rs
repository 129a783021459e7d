//! The work done on the fluid by what the model's energy budget does not hold (ecsph's
//! extension point), so that a scene with such a term keeps an energy balance.

use crate::clock::Clock;
use crate::error::{SphError, SphResult};
use bevy_ecs::prelude::*;

/// The work done on the fluid since the start of the run by terms outside the model's energy
/// budget (II.7-II.11), by term (J; 2D: per metre of depth): a user's force that is not the
/// gradient of the body-force potential, a source, a stirring. Each term is a name a plugin
/// registers ([`SphPlugin::work_terms`](crate::plugin::SphPlugin::work_terms)) and its
/// systems [`add`](Self::add) to, every step, the work they did on the particles this rank
/// owns. The diagnostics carry each term, summed over the ranks (the `work_<name>` columns of
/// the `diagnostics/` table, [`Diagnostics::work`](super::Diagnostics::work)), and the energy
/// check of [`StabilityChecks`](crate::systems::checks::StabilityChecks) judges
/// `total - wall_work - sum of the terms`: a plugin that accounts for its work keeps the
/// check on. A restart continues each term from the snapshot.
#[derive(Resource, Clone, Debug, Default, PartialEq)]
pub struct ExternalWork {
    names: Vec<&'static str>,
    work: Vec<f64>,
    /// This rank's power of each term at the last force evaluation ([`Self::add_power`]).
    power: Vec<f64>,
}

impl ExternalWork {
    /// Registers the term `name` (done by the builder for each plugin's
    /// [`work_terms`](crate::plugin::SphPlugin::work_terms)).
    ///
    /// # Errors
    /// [`SphError::InvalidParameter`] if another plugin registered it, or the name is empty.
    pub fn register(&mut self, name: &'static str) -> SphResult<()> {
        if name.is_empty() || self.names.contains(&name) {
            return Err(SphError::InvalidParameter {
                name: "work_terms",
                value: f64::NAN,
                reason: "a work term's name must be non-empty and differ from every other \
                         plugin's",
            });
        }
        self.names.push(name);
        self.work.push(0.0);
        self.power.push(0.0);
        Ok(())
    }

    /// Adds `joules` to the term `name`: the work done on this rank's particles.
    ///
    /// # Errors
    /// [`SphError::InvalidParameter`] if no plugin registered `name`, or `joules` is not
    /// finite.
    pub fn add(&mut self, name: &str, joules: f64) -> SphResult<()> {
        let k = self.index(name, joules)?;
        if !joules.is_finite() {
            return Err(SphError::InvalidParameter {
                name: "ExternalWork::add",
                value: joules,
                reason: "the work must be finite",
            });
        }
        self.work[k] += joules;
        Ok(())
    }

    /// Accounts for a force whose power on this rank's particles at this force evaluation is
    /// `watts` (W; 2D: per metre of depth), the force a system adds each step: kick-drift-kick
    /// applies each evaluation's force for the half step before it and the half step after,
    /// so the work of the step just taken is the trapezoidal sum
    /// `dt/2 (P_previous + P_now)` (J), `dt` = `clock.dt`. The evaluation that starts a run
    /// (`clock.ready` false) only keeps its power; a restart continues from the snapshot's.
    /// With the power taken at the velocities the forces see, the balance `total - work`
    /// closes to the scheme's second-order error.
    ///
    /// # Errors
    /// As [`add`](Self::add); `watts` must be finite.
    pub fn add_power(&mut self, name: &str, watts: f64, clock: &Clock) -> SphResult<()> {
        let k = self.index(name, watts)?;
        if !watts.is_finite() {
            return Err(SphError::InvalidParameter {
                name: "ExternalWork::add_power",
                value: watts,
                reason: "the power must be finite",
            });
        }
        if clock.ready {
            self.work[k] += 0.5 * clock.dt * (self.power[k] + watts);
        }
        self.power[k] = watts;
        Ok(())
    }

    fn index(&self, name: &str, value: f64) -> SphResult<usize> {
        self.names
            .iter()
            .position(|&n| n == name)
            .ok_or(SphError::InvalidParameter {
                name: "ExternalWork",
                value,
                reason: "no plugin registered a work term of this name (SphPlugin::work_terms)",
            })
    }

    /// The registered names, in registration order.
    pub fn names(&self) -> &[&'static str] {
        &self.names
    }

    /// This rank's work of each term so far (J), in registration order.
    pub fn values(&self) -> &[f64] {
        &self.work
    }

    /// This rank's power of each term at the last evaluation (W), in registration order: 0
    /// for a term accounted by [`add`](Self::add).
    pub fn powers(&self) -> &[f64] {
        &self.power
    }

    /// The terms' values and last powers replaced (a restart's), in registration order.
    pub(crate) fn restore(&mut self, values: &[f64], powers: &[f64]) {
        self.work.copy_from_slice(values);
        self.power.copy_from_slice(powers);
    }

    /// The snapshot metadata key of the term `name`'s last power (over every rank).
    pub fn power_key(name: &str) -> String {
        format!("work_power_{name}")
    }

    /// The diagnostics column of the term `name`.
    pub fn column(name: &str) -> String {
        format!("work_{name}")
    }
}
