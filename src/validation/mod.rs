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

/// The physics the water tanks share (the dam break, the hydrostatic tank, the sloshing tank):
/// the box `domain`, Wendland C2 at `h` (m), the equation of state `eos`, MCG with `mu` (Pa s),
/// gravity `g` (m/s^2) downwards and the walls of `walls`.
pub(crate) fn water_tank(
    name: &str,
    domain: crate::domain::Domain<crate::dim::D2>,
    h: f64,
    eos: crate::systems::eos::WeaklyCompressible,
    mu: f64,
    g: f64,
    walls: crate::systems::walls::WallBoundary,
) -> SimulationBuilder<crate::dim::D2> {
    Simulation::<crate::dim::D2>::builder()
        .name(name)
        .domain(domain)
        .kernel(crate::kernel::KernelKind::WendlandC2, h)
        .eos(eos)
        .dissipation(crate::systems::dissipation::MonaghanClearyGingold::new(mu))
        .body_force(glam::DVec2::new(0.0, -g))
        .walls(walls)
}
