//! Output: writes a particle snapshot and the pending diagnostics rows to Parquet when the
//! [`ParquetOutput`] cadence says so (see [`crate::output`]).

use crate::dim::Dim;
use crate::output::ParquetOutput;
use crate::resources::{Clock, RunStatus};
use bevy_ecs::prelude::*;

/// Writes what is due. Exclusive: the column registry reads arbitrary components.
pub fn write_output<D: Dim>(world: &mut World) {
    let (step, time) = {
        let c = world.resource::<Clock>();
        (c.step, c.time)
    };
    let Some(mut out) = world.remove_resource::<ParquetOutput>() else {
        return;
    };
    if out.due(step, time) {
        let result = out
            .write_snapshot::<D>(world)
            .and_then(|_| out.flush_diagnostics::<D>(world));
        if let Err(e) = result {
            world.resource_mut::<RunStatus>().fail(e);
        }
    }
    world.insert_resource(out);
}
