//! Stability checks: the envelope a run is checked against ([`StabilityChecks`]) and where
//! each check runs.
//!
//! | check | where | error |
//! |---|---|---|
//! | particle state at the start (finite, positive mass, walls well formed) | [`validate_particles`], before the first step | `InvalidParticle` |
//! | a particle outside a bounded domain | the neighbour build ([`find_neighbours`](crate::neighbours::find_neighbours)), which sorts the particles into cells anyway | `OutsideDomain` |
//! | non-finite velocity or force, `rho/rho0` outside [`StabilityChecks::density_band`], `dt` below [`StabilityChecks::dt_floor`] | the time-step pass ([`time_step`](crate::systems::timestep::time_step)), fused into its loop over the particles | `Unstable` / `NonFinite` |
//! | total energy rising beyond [`StabilityChecks::energy_rise`] | [`energy_check`], after the diagnostics | `Unstable` |
//! | every particle finite after every set ([`StabilityChecks::debug_invariants`]) | [`invariant_check`], one after each set | `NonFinite` |
//!
//! The per-particle checks sit in the passes that touch the particles anyway, so that the
//! envelope costs a few comparisons per particle, not a pass of its own.

use crate::clock::Clock;
use crate::components::*;
use crate::dim::{Dim, Vector};
use crate::error::{SphError, SphResult};
use crate::output::RunMetadata;
use crate::plugin::{Family, SphPlugin};
use crate::schedule::RunStatus;
use crate::schedule::SphSystems;
use crate::simulation::Simulation;
use crate::systems::diagnostics::{Diagnostics, DiagnosticsLog};
use crate::systems::timestep::StepReport;
use crate::systems::timestep::TimeStepping;
use crate::systems::walls::WallBoundary;
use bevy_ecs::prelude::*;

/// The stability envelope a run is checked against each step, at the cost of a few
/// comparisons per particle in the time-step pass (see BENCHMARKS.md).
#[derive(Resource, Copy, Clone, Debug, PartialEq)]
pub struct StabilityChecks {
    /// Allowed range of `rho / rho0`; a weakly-compressible run outside it has left the
    /// regime of its equation of state.
    pub density_band: (f64, f64),
    /// Smallest allowed `dt` as a fraction of the first step's.
    pub dt_floor: f64,
    /// Largest allowed rise of the total energy less the walls' work (the balance of
    /// [`WallWork`](crate::systems::walls::work::WallWork)), as a fraction of the initial
    /// kinetic energy (`None`: not checked; a scene that starts at rest is not checked). The
    /// builder turns it off for shifted scenes.
    pub energy_rise: Option<f64>,
    /// Check that every particle's state is finite after every set, naming the first set
    /// that broke it (costs a pass over the particles per set).
    pub debug_invariants: bool,
}

impl Default for StabilityChecks {
    fn default() -> Self {
        Self {
            density_band: (0.5, 2.0),
            dt_floor: 1e-4,
            energy_rise: Some(0.05),
            debug_invariants: false,
        }
    }
}

impl<D: Dim> SphPlugin<D> for StabilityChecks {
    fn name(&self) -> &'static str {
        "stability_checks"
    }
    fn family(&self) -> Option<Family> {
        Some(Family::of::<ChecksFamily>())
    }
    fn describe(&self, m: &mut RunMetadata) {
        m.set(
            "checks",
            format!(
                "density_band={:?}, dt_floor={}, energy_rise={:?}, debug_invariants={}",
                self.density_band, self.dt_floor, self.energy_rise, self.debug_invariants
            ),
        );
    }
    fn build(&self, sim: &mut Simulation<D>) -> SphResult<()> {
        sim.world_mut().insert_resource(*self);
        sim.add_system(SphSystems::Diagnostics, energy_check);
        if self.debug_invariants {
            for (k, &set) in SphSystems::ALL.iter().enumerate() {
                let check = invariant_check::<D>(set).after(set);
                match SphSystems::ALL.get(k + 1) {
                    Some(&next) => sim.schedule_mut().add_systems(check.before(next)),
                    None => sim.schedule_mut().add_systems(check),
                };
            }
        }
        Ok(())
    }
}

/// Fails the run when the total energy of a scene whose energy balance closes
/// ([`EnergyInvariant`]), less the walls' work and the plugins' work terms
/// ([`ExternalWork`](crate::systems::diagnostics::ExternalWork)), rises by more than
/// [`StabilityChecks::energy_rise`] times the initial kinetic energy: the balance may fall
/// (dissipation without heating) but never rise beyond the integration error.
pub fn energy_check(
    checks: Res<StabilityChecks>,
    invariant: Option<Res<EnergyInvariant>>,
    diag: Res<Diagnostics>,
    log: Res<DiagnosticsLog>,
    report: Option<Res<StepReport>>,
    stepping: Option<Res<TimeStepping>>,
    mut status: ResMut<RunStatus>,
) {
    let (Some(tol), Some(first)) = (checks.energy_rise, log.first()) else {
        return;
    };
    let d = &*diag;
    // The scale is the initial kinetic energy: a scene that starts at rest has none and is not
    // checked, since a user's force (a system in the BodyForces set) does work the
    // diagnostics cannot know of. Its balance is still in the diagnostics (`total`,
    // `wall_work`).
    if !invariant.is_none_or(|i| i.0) || first.kinetic <= 0.0 {
        return;
    }
    // The balance: what the fluid gained less what the walls gave it, beyond the tolerance
    // and the rounding of the energy terms themselves.
    let work = |d: &Diagnostics| d.wall_work + d.work.iter().sum::<f64>();
    let gain = (d.total - work(d)) - (first.total - work(first));
    if gain > tol * first.kinetic + 8.0 * f64::EPSILON * d.energy_magnitude {
        status.fail(SphError::Unstable {
            step: d.step,
            time: d.time,
            stage: "Diagnostics",
            id: None,
            position: Vec::new(),
            quantity: "energy balance rise / initial kinetic energy",
            value: gain / first.kinetic,
            cause: match (report, stepping) {
                (Some(r), Some(s)) => r.violated(&s),
                _ => None,
            }
            .unwrap_or_else(|| {
                "energy is created within the step's limits: a force that does work outside the potential \
                 (a user system), or a model outside its assumptions"
                    .into()
            }),
        });
    }
}

/// A system that fails the run if any fluid particle's state is non-finite after `set`.
pub fn invariant_check<D: Dim>(
    set: SphSystems,
) -> impl FnMut(
    Res<Clock>,
    ResMut<RunStatus>,
    Query<
        (
            &ParticleId,
            &Position<D>,
            &Velocity<D>,
            &Force<D>,
            &Density,
            &Pressure,
            &Entropy,
        ),
        With<Fluid>,
    >,
) {
    let stage = set.name();
    move |clock, mut status, particles| {
        if status.error.is_some() {
            return;
        }
        for (id, r, u, f, rho, p, s) in &particles {
            let quantity = if !r.0.is_finite() {
                "position"
            } else if !u.0.is_finite() {
                "velocity"
            } else if !f.0.is_finite() {
                "force"
            } else if !rho.0.is_finite() {
                "density"
            } else if !p.0.is_finite() {
                "pressure"
            } else if !s.0.is_finite() {
                "entropy"
            } else {
                continue;
            };
            status.fail(SphError::NonFinite {
                step: clock.step,
                time: clock.time,
                id: id.0,
                position: (0..D::N).map(|k| r.0.get(k)).collect(),
                quantity,
                stage,
                cause: format!("the {quantity} was finite before the {stage} set and is not after it: a system of that set produced it"),
            });
            return;
        }
    }
}

/// Checks the particles before the first step: finite state, positive masses, wall
/// particles only in a scene with a wall treatment, never both fluid and wall, positive
/// wall volumes; at least one fluid particle.
pub fn validate_particles<D: Dim>(world: &mut World) -> SphResult<()> {
    let mut n = 0;
    for (id, r, u, m, s) in world
        .query_filtered::<(&ParticleId, &Position<D>, &Velocity<D>, &Mass, &Entropy), With<Fluid>>()
        .iter(world)
    {
        n += 1;
        let bad = |quantity, value: f64, reason| SphError::InvalidParticle {
            id: id.0,
            quantity,
            value,
            reason,
        };
        if !r.0.is_finite() {
            return Err(bad("position", f64::NAN, "must be finite"));
        }
        if !u.0.is_finite() {
            return Err(bad("velocity", f64::NAN, "must be finite"));
        }
        if !(m.0.is_finite() && m.0 > 0.0) {
            return Err(bad("mass", m.0, "must be finite and positive"));
        }
        if !s.0.is_finite() {
            return Err(bad("entropy", s.0, "must be finite"));
        }
    }
    let with_walls = world.contains_resource::<WallBoundary>();
    for (id, r, u, v, fluid) in world
        .query_filtered::<(&ParticleId, &Position<D>, &Velocity<D>, &Volume, Has<Fluid>), With<Wall>>()
        .iter(world)
    {
        let bad = |quantity, value: f64, reason| SphError::InvalidParticle { id: id.0, quantity, value, reason };
        if !with_walls {
            return Err(bad("wall", f64::NAN, "the scene has wall particles but no wall treatment (SimulationBuilder::walls)"));
        }
        if fluid {
            return Err(bad("wall", f64::NAN, "a particle cannot be both Fluid and Wall"));
        }
        if !r.0.is_finite() {
            return Err(bad("position", f64::NAN, "must be finite"));
        }
        if !u.0.is_finite() {
            return Err(bad("velocity", f64::NAN, "must be finite"));
        }
        if !(v.0.is_finite() && v.0 > 0.0) {
            return Err(bad("volume", v.0, "a wall particle's volume must be finite and positive"));
        }
    }
    // Every wall body has its motion (else its particles would stay put, silently).
    let bodies: Vec<u32> = world
        .get_resource::<crate::systems::walls::motion::WallMotions<D>>()
        .map(|m| m.0.iter().map(|(b, _)| *b).collect())
        .unwrap_or_default();
    for (id, body) in world.query::<(&ParticleId, &WallBody<D>)>().iter(world) {
        if !bodies.contains(&body.body) {
            return Err(SphError::InvalidParticle {
                id: id.0,
                quantity: "wall body",
                value: body.body as f64,
                reason: "no PrescribedMotion plugin moves this wall body (add one with its number)",
            });
        }
    }
    // Last, so that a rank of a distributed run holding no fluid particles (its share of
    // the scene is empty) has had its other particles checked.
    if n == 0 {
        return Err(SphError::EmptyScene);
    }
    Ok(())
}

/// Whether the scene's total energy is an invariant: false when a plugin does work on the
/// fluid from outside (walls, shifting; see
/// [`SphPlugin::conserves_energy`]), and the energy
/// check of [`StabilityChecks`] is then not applied.
#[derive(Resource, Copy, Clone, Debug, PartialEq, Eq)]
pub struct EnergyInvariant(pub bool);

impl Default for EnergyInvariant {
    fn default() -> Self {
        Self(true)
    }
}

/// The stability-check family (a scene holds at most one plugin of it): the marker of
/// [`Family::of`](crate::plugin::Family::of).
pub enum ChecksFamily {}
