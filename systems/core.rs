//! The core of every scene: the neighbour search, the kick-drift-kick integrator, the
//! time-step control and the whole-system diagnostics, with the resources they share.
//! [`SimulationBuilder`](crate::builder::SimulationBuilder) always starts with it; its systems
//! can still be replaced or removed one by one
//! ([`Simulation::replace_system`](crate::simulation::Simulation::replace_system)).

use crate::clock::Clock;
use crate::components::{Mass, Pressure, Temperature, Volume};
use crate::dim::Dim;
use crate::error::SphResult;
use crate::neighbours::{self, NeighbourList};
use crate::output::{ParticleColumns, RunMetadata};
use crate::plugin::{Family, SphPlugin};
use crate::schedule::RunStatus;
use crate::schedule::SphSystems;
use crate::simulation::{RefreshAfter, Simulation};
use crate::state::register_state_columns;
use crate::systems::diagnostics::{Diagnostics, DiagnosticsLog};
use crate::systems::{diagnostics, eos::EosSummary, integrate, pressure, timestep};

/// The core plugin: [`integrate::kick_drift`] (Drift), [`neighbours::find_neighbours`]
/// (Neighbours), [`pressure::clear_forces`] (first in Pressure), [`integrate::kick`] (Kick), [`timestep::time_step`] (Timestep),
/// [`diagnostics::diagnostics`] (Diagnostics); the clock, the run status, the neighbour list,
/// the diagnostics and their log; the integrator state's Parquet columns.
#[derive(Copy, Clone, Debug, Default)]
pub struct Core;

impl<D: Dim> SphPlugin<D> for Core {
    fn name(&self) -> &'static str {
        "core"
    }
    fn family(&self) -> Option<Family> {
        Some(Family::of::<CoreFamily>())
    }
    fn describe(&self, m: &mut RunMetadata) {
        m.set(
            "integrator",
            "kick-drift-kick, dissipation at the predicted end-of-step velocity",
        );
    }
    fn columns(&self, columns: &mut ParticleColumns) {
        register_particle_columns::<D>(columns);
    }
    fn build(&self, sim: &mut Simulation<D>) -> SphResult<()> {
        let world = sim.world_mut();
        world.insert_resource(Clock::default());
        world.insert_resource(RunStatus::default());
        world.insert_resource(NeighbourList::<D>::default());
        world.insert_resource(EosSummary::default());
        world.insert_resource(timestep::StepReport::default());
        world.insert_resource(Diagnostics::default());
        world.insert_resource(DiagnosticsLog::default());
        sim.add_system(SphSystems::Drift, integrate::kick_drift::<D>)
            .add_system(SphSystems::Neighbours, neighbours::find_neighbours::<D>)
            .add_system(SphSystems::Pressure, pressure::clear_forces::<D>)
            .add_system(SphSystems::Kick, integrate::kick::<D>)
            .add_system(SphSystems::Timestep, timestep::time_step::<D>)
            .add_system(SphSystems::Diagnostics, diagnostics::diagnostics::<D>);
        // The neighbour list of a restored state (its dense indices order the snapshot).
        sim.on_refresh(
            RefreshAfter::FailedStep,
            SphSystems::Neighbours,
            "neighbour list",
            |sim| sim.run_once(neighbours::find_neighbours::<D>),
        );
        Ok(())
    }
}

/// Registers the columns of the core components ([`crate::components`]) in the particle table, with the names
/// common SPH readers use (`x, y, z, vx, vy, vz, m, rho`): the module that owns the data
/// declares how it is exported.
pub fn register_particle_columns<D: Dim>(cols: &mut ParticleColumns) {
    let vol = if D::N == 2 { "m^2" } else { "m^3" };
    let pressure = if D::N == 2 { "N/m" } else { "Pa" };
    // The integrator state first: with it a restart continues bit for bit.
    register_state_columns::<D>(cols);
    cols.add_f64::<Mass>("m", "kg", |c| c.0);
    cols.add_f64::<Volume>("V", vol, |c| c.0);
    cols.add_f64::<Pressure>("p", pressure, |c| c.0);
    cols.add_f64::<Temperature>("T", "K", |c| c.0);
    cols.add_kind();
}

/// The core family (a scene holds at most one plugin of it): the marker of
/// [`Family::of`](crate::plugin::Family::of).
pub enum CoreFamily {}
