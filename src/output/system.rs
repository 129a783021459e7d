//! Output: writes a particle snapshot and the pending diagnostics rows to Parquet when the
//! [`ParquetOutput`] cadence says so (see [`crate::output`]).

use crate::clock::Clock;
use crate::dim::Dim;
use crate::error::SphResult;
use crate::output::{OutputConfig, ParquetOutput, RunMetadata};
use crate::plugin::{Family, SphPlugin};
use crate::schedule::RunStatus;
use crate::schedule::SphSystems;
use crate::simulation::Simulation;
use crate::systems::diagnostics::DiagnosticsLog;
use bevy_ecs::prelude::*;

/// Parquet output: opens the run directory (per its [`OnExisting`](crate::output::OnExisting)
/// policy) and adds [`write_output`] to the Output set.
impl<D: Dim> SphPlugin<D> for OutputConfig {
    fn name(&self) -> &'static str {
        "parquet_output"
    }
    fn family(&self) -> Option<Family> {
        Some(Family::of::<crate::output::OutputFamily>())
    }
    fn describe(&self, m: &mut RunMetadata) {
        m.set("codec", self.codec.name());
    }
    fn build(&self, sim: &mut Simulation<D>) -> SphResult<()> {
        let mut config = self.clone();
        // A distributed run: file names carry this process's rank.
        if let Some(r) = sim.world().get_resource::<crate::distributed::Ranks>() {
            config.rank = r.rank() as u32;
        }
        let out = ParquetOutput::open(config)?;
        sim.world_mut().insert_resource(out);
        sim.add_system(SphSystems::Output, write_output::<D>);
        Ok(())
    }
}

/// Writes what is due (and the diagnostics rows before the bounded log would drop them).
/// Exclusive: the column registry reads arbitrary components.
pub fn write_output<D: Dim>(world: &mut World) {
    let (step, time) = {
        let c = world.resource::<Clock>();
        (c.step, c.time)
    };
    let Some(due) = world
        .get_resource::<ParquetOutput>()
        .map(|o| o.due(step, time))
    else {
        return;
    };
    let full = world.resource::<DiagnosticsLog>().full();
    if !(due || full) {
        // Taking the resource out and back each step would cost the World's bookkeeping
        // every step (resident memory grew by ~16 B/step): only when there is work.
        return;
    }
    let mut out = world
        .remove_resource::<ParquetOutput>()
        .expect("checked above");
    if due {
        let result = out
            .write_snapshot::<D>(world)
            .and_then(|_| out.flush_diagnostics::<D>(world));
        if let Err(e) = result {
            world.resource_mut::<RunStatus>().fail(e);
        }
    } else {
        // The log drops its oldest rows at the next push: write them first.
        if let Err(e) = out.flush_diagnostics::<D>(world) {
            world.resource_mut::<RunStatus>().fail(e);
        }
    }
    world.insert_resource(out);
}
