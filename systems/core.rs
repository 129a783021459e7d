//! The core of every scene: the neighbour search, the kick-drift-kick integrator, the
//! time-step control and the whole-system diagnostics, with the resources they share.
//! [`SimulationBuilder`](crate::builder::SimulationBuilder) always starts with it; its systems
//! can still be replaced or removed one by one
//! ([`Simulation::replace_system`](crate::simulation::Simulation::replace_system)).

use crate::components::register_particle_columns;
use crate::dim::Dim;
use crate::error::SphResult;
use crate::neighbours::NeighbourList;
use crate::output::{ParticleColumns, RunMetadata};
use crate::plugin::SphPlugin;
use crate::resources::{Clock, Diagnostics, DiagnosticsLog, RunStatus};
use crate::schedule::SphSystems;
use crate::simulation::Simulation;
use crate::systems::{diagnostics, eos::EosSummary, integrate, neighbours, pressure, timestep};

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
    fn family(&self) -> Option<&'static str> {
        Some("core")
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
        Ok(())
    }
}
