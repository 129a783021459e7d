//! Plugins: the one way a capability enters a scene.
//!
//! Every model family of ecsph (density form, equation of state, pressure force,
//! dissipation, entropy, walls, shifting, body forces, output, stability checks) is a
//! [`SphPlugin`], and so is anything a user adds from their own crate: a plugin checks its
//! parameters against the scene ([`validate`](SphPlugin::validate)), writes what it is into the
//! run metadata ([`describe`](SphPlugin::describe)), registers the Parquet columns of the data it
//! owns ([`columns`](SphPlugin::columns)) and adds its resources and systems to the
//! [`SphSystems`](crate::schedule::SphSystems) sets ([`build`](SphPlugin::build)), exactly as
//! bevy's `Plugin` does for an `App`. A scheme ([`SphScheme`]) is a named bundle of plugins:
//! [`Colagrossi2017`](crate::schemes::Colagrossi2017) is the paper's model.
//!
//! [`SimulationBuilder`](crate::builder::SimulationBuilder)'s methods (`.eos(..)`,
//! `.dissipation(..)`, ...) are sugar that pushes the built-in plugins;
//! [`add_plugin`](crate::builder::SimulationBuilder::add_plugin) pushes any other.

use crate::dim::Dim;
use crate::domain::Domain;
use crate::error::SphResult;
use crate::kernel::SmoothingKernel;
use crate::output::{ParticleColumns, RunMetadata};
use crate::simulation::Simulation;
use crate::systems::timestep::TimeStepping;
use std::any::Any;

/// A capability of a scene: parameters, resources, systems and columns, added as one unit.
///
/// ```
/// use ecsph::prelude::*;
///
/// /// A constant push along x, as a plugin a user writes in their own crate.
/// struct Push(f64);
///
/// #[derive(Resource)]
/// struct PushStrength(f64);
///
/// fn push(s: Res<PushStrength>, mut particles: Query<(&Mass, &mut Force<D2>), With<Fluid>>) {
///     for (m, mut f) in &mut particles {
///         f.0.x += s.0 * m.0;
///     }
/// }
///
/// impl SphPlugin<D2> for Push {
///     fn name(&self) -> &'static str {
///         "push"
///     }
///     fn describe(&self, metadata: &mut RunMetadata) {
///         metadata.set("push", self.0);
///     }
///     fn build(&self, sim: &mut Simulation<D2>) -> SphResult<()> {
///         sim.world_mut().insert_resource(PushStrength(self.0));
///         sim.add_systems(SphSystems::BodyForces, push);
///         Ok(())
///     }
/// }
///
/// let sim = Simulation::<D2>::builder()
///     .kernel(KernelKind::WendlandC2, 0.13)
///     .eos(WeaklyCompressible::linear(1.0, 10.0))
///     .body_force(DVec2::new(0.0, -9.81))
///     .add_plugin(Push(2.0))
///     .build()
///     .unwrap();
/// assert_eq!(sim.world().resource::<RunMetadata>().get("push"), Some("2"));
/// ```
pub trait SphPlugin<D: Dim>: Any + Send + Sync {
    /// A short name, for messages.
    fn name(&self) -> &'static str;

    /// The family this plugin belongs to when a scene may hold at most one of that family
    /// (one equation of state, one density form, one dissipation model); `None` (the default)
    /// when any number may be combined (user forces, probes).
    fn family(&self) -> Option<&'static str> {
        None
    }

    /// Checks the plugin's parameters against the scene before anything is built.
    fn validate(&self, _scene: &Scene<'_, D>) -> SphResult<()> {
        Ok(())
    }

    /// Whether the plugin keeps the total energy of an isolated scene an invariant (II.7-II.11).
    /// A plugin that does work on the fluid from outside (moving walls, particle shifting)
    /// says `false`, and the energy check of [`StabilityChecks`](crate::systems::checks::StabilityChecks)
    /// is then off for the scene, which the run metadata states.
    fn conserves_energy(&self) -> bool {
        true
    }

    /// Writes what the plugin is and its parameters into the run metadata (one key each).
    fn describe(&self, _metadata: &mut RunMetadata) {}

    /// Registers the Parquet columns of the components the plugin owns.
    fn columns(&self, _columns: &mut ParticleColumns) {}

    /// Inserts the plugin's resources and adds its systems to their sets.
    fn build(&self, sim: &mut Simulation<D>) -> SphResult<()>;

    /// Runs once every plugin of the scene is built (as bevy's `Plugin::finish`): for what
    /// depends on the other plugins' systems, such as fusing two pair passes into one
    /// ([`crate::systems::dissipation::fused`]). Default: nothing.
    fn finish(&self, _sim: &mut Simulation<D>) -> SphResult<()> {
        Ok(())
    }
}

/// A named bundle of plugins: a model as a paper states it (as PySPH's `Scheme`).
pub trait SphScheme<D: Dim> {
    /// The scheme's name, for the run metadata.
    fn name(&self) -> &'static str;
    /// The plugins, in the order they are built.
    fn plugins(self) -> Vec<Box<dyn SphPlugin<D>>>;
}

/// What a plugin's [`validate`](SphPlugin::validate) sees: the scene's core parameters and
/// the other plugins.
pub struct Scene<'a, D: Dim> {
    /// Kernel and smoothing length.
    pub kernel: &'a SmoothingKernel,
    /// The simulation box.
    pub domain: &'a Domain<D>,
    /// Time-step control.
    pub time_stepping: &'a TimeStepping,
    pub(crate) plugins: &'a [Box<dyn SphPlugin<D>>],
}

impl<D: Dim> Scene<'_, D> {
    /// The scene's plugin of type `P`, if it has one.
    pub fn plugin<P: SphPlugin<D>>(&self) -> Option<&P> {
        self.plugins
            .iter()
            .find_map(|p| (p.as_ref() as &dyn Any).downcast_ref::<P>())
    }

    /// The scene's plugin of `family`, if it has one.
    pub fn family(&self, family: &str) -> Option<&dyn SphPlugin<D>> {
        self.plugins
            .iter()
            .find(|p| p.family() == Some(family))
            .map(|p| p.as_ref())
    }

    /// The names of the scene's plugins, in build order.
    pub fn plugin_names(&self) -> Vec<&'static str> {
        self.plugins.iter().map(|p| p.name()).collect()
    }
}
