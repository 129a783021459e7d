//! Measurements that validate the model against theory, shared by the validation examples
//! and their coarse tests.

pub mod bulk_viscosity;
pub mod channel;
pub mod dam_break;
pub mod elliptical_drop;
pub mod hydrostatic;
pub mod sloshing;
pub mod standing_wave;
pub mod taylor_green;
pub mod taylor_green_3d;
pub mod wall_jet;

use crate::builder::SimulationBuilder;
use crate::dim::Dim;
use crate::error::SphResult;
use crate::output::OutputConfig;
use crate::simulation::Simulation;

/// A validation scene that builds its simulation: the physics, the particles and, where
/// asked, Parquet output.
pub trait SceneBuild<D: Dim> {
    /// Builds the scene with `extra` applied to the builder before the output is added (a
    /// distributed run's decomposition plugin, a user's probe or model).
    fn build_with(
        &self,
        output: Option<OutputConfig>,
        extra: impl FnOnce(SimulationBuilder<D>) -> SimulationBuilder<D>,
    ) -> SphResult<Simulation<D>>;

    /// Builds the scene as it is, optionally with Parquet output.
    fn build(&self, output: Option<OutputConfig>) -> SphResult<Simulation<D>> {
        self.build_with(output, |b| b)
    }
}

/// `extra(b)`, then the output where asked, then [`SimulationBuilder::build`]: how every
/// scene's [`SceneBuild::build_with`] ends its physics before it spawns the particles.
pub(crate) fn finish<D: Dim>(
    b: SimulationBuilder<D>,
    output: Option<OutputConfig>,
    extra: impl FnOnce(SimulationBuilder<D>) -> SimulationBuilder<D>,
) -> SphResult<Simulation<D>> {
    let b = extra(b);
    match output {
        Some(o) => b.output(o).build(),
        None => b.build(),
    }
}
