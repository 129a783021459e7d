//! The stop plugins: [`StopRequest`] as its own plugin, and [`StopOnSignals`], which stops
//! the run on SIGINT / SIGTERM (the flag and its semantics: [`crate::stop`]).

use crate::dim::Dim;
use crate::error::SphResult;
use crate::plugin::{Family, SphPlugin};
use crate::simulation::Simulation;
use crate::stop::StopRequest;

/// A [`StopRequest`] is its own plugin: it inserts (a clone of) itself as a resource.
impl<D: Dim> SphPlugin<D> for StopRequest {
    fn name(&self) -> &'static str {
        "stop request"
    }
    fn family(&self) -> Option<Family> {
        Some(Family::of::<StopFamily>())
    }
    fn build(&self, sim: &mut Simulation<D>) -> SphResult<()> {
        sim.world_mut().insert_resource(self.clone());
        Ok(())
    }
}

/// The plugin that stops the run on SIGINT / SIGTERM: [`StopRequest::on_signals`] as a
/// resource.
#[derive(Copy, Clone, Debug, Default)]
pub struct StopOnSignals;

impl<D: Dim> SphPlugin<D> for StopOnSignals {
    fn name(&self) -> &'static str {
        "stop on signals"
    }
    fn family(&self) -> Option<Family> {
        Some(Family::of::<StopFamily>())
    }
    fn build(&self, sim: &mut Simulation<D>) -> SphResult<()> {
        sim.world_mut().insert_resource(StopRequest::on_signals()?);
        Ok(())
    }
}

/// The stop family (a scene holds at most one plugin of it): the marker of
/// [`Family::of`](crate::plugin::Family::of).
pub enum StopFamily {}
