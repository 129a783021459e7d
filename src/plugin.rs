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
use std::any::{Any, TypeId};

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
    /// when any number may be combined (user forces, probes). A user's family is a marker
    /// type of their own: `Some(Family::of::<MyFamily>())`.
    fn family(&self) -> Option<Family> {
        None
    }

    /// What the plugin's systems can read of the neighbour list: a list that stores each pair
    /// once ([`HalfPairLoops`](crate::neighbours::HalfPairLoops)) and a list built wider than
    /// the kernel support ([`NeighbourSkin`](crate::neighbours::NeighbourSkin)). Those two
    /// plugins refuse, with [`SphError::Incompatible`](crate::error::SphError::Incompatible),
    /// a scene holding a plugin that cannot. Default: [`PairLists::ANY`], right for a plugin
    /// with no pair system (a body force, a probe); a plugin whose systems loop over pairs
    /// states what they support.
    fn pair_lists(&self, _scene: &Scene<'_, D>) -> PairLists {
        PairLists::ANY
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

    /// The names of the time-step limits the plugin's systems propose each step
    /// ([`PluginStepLimits::propose`](crate::systems::timestep::PluginStepLimits::propose)),
    /// registered when the scene is built: the step is then the smallest of the built-in
    /// limits and these. Default: none.
    fn time_step_limits(&self) -> &'static [&'static str] {
        &[]
    }

    /// The names of the work terms the plugin's systems add to
    /// ([`ExternalWork::add`](crate::systems::diagnostics::ExternalWork::add)): the work its
    /// forces do on the fluid that the model's energy budget does not hold. Registered when
    /// the scene is built; each is a diagnostics column (`work_<name>`) and enters the energy
    /// check's balance, so the check stays on. Default: none.
    fn work_terms(&self) -> &'static [&'static str] {
        &[]
    }

    /// The diagnostics columns the plugin's systems fill each step
    /// ([`DiagnosticsColumns::set`](crate::systems::diagnostics::DiagnosticsColumns::set)):
    /// registered when the scene is built, each reduced over the ranks and written as a
    /// column of the `diagnostics/` table with its unit. Default: none.
    fn diagnostics_columns(&self) -> &'static [crate::systems::diagnostics::DiagnosticsColumn] {
        &[]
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

/// A family of plugins of which a scene holds at most one ([`SphPlugin::family`]), named by a
/// marker type of the module that owns the family (e.g.
/// [`DissipationFamily`](crate::systems::dissipation::DissipationFamily)); a user's family is
/// a type of their own crate.
///
/// ```
/// use ecsph::plugin::Family;
/// use ecsph::systems::dissipation::DissipationFamily;
/// enum MyForces {}
/// assert_eq!(Family::of::<MyForces>().name(), "MyForces");
/// assert_ne!(Family::of::<MyForces>(), Family::of::<DissipationFamily>());
/// ```
#[derive(Copy, Clone, Debug)]
pub struct Family {
    id: TypeId,
    name: &'static str,
}

impl Family {
    /// The family named by the marker type `F`.
    pub fn of<F: ?Sized + 'static>() -> Self {
        let full = std::any::type_name::<F>();
        Self {
            id: TypeId::of::<F>(),
            name: full.rsplit("::").next().unwrap_or(full),
        }
    }

    /// The marker type's name, for messages.
    pub fn name(self) -> &'static str {
        self.name
    }
}

impl PartialEq for Family {
    fn eq(&self, other: &Self) -> bool {
        self.id == other.id
    }
}

impl Eq for Family {}

impl std::hash::Hash for Family {
    fn hash<H: std::hash::Hasher>(&self, state: &mut H) {
        self.id.hash(state);
    }
}

/// What a plugin's pair systems can read of the neighbour list ([`SphPlugin::pair_lists`]).
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub struct PairLists {
    /// Each unordered pair stored once ([`NeighbourList::rebuild_half`]): the systems add
    /// each pair's terms to both particles
    /// ([`NeighbourList::par_scatter_lanes`]).
    ///
    /// [`NeighbourList::rebuild_half`]: crate::neighbours::NeighbourList::rebuild_half
    /// [`NeighbourList::par_scatter_lanes`]: crate::neighbours::NeighbourList::par_scatter_lanes
    pub half: bool,
    /// A list built with a radius above the kernel support and kept over several steps
    /// ([`NeighbourList::refresh`](crate::neighbours::NeighbourList::refresh)): the systems
    /// neither size anything by the list's radius nor assume that every listed pair is
    /// within the support.
    pub skin: bool,
    /// Why the plugin cannot read what it refuses, for the error that names it (empty when
    /// it reads any list).
    pub why: &'static str,
}

impl PairLists {
    /// Any list: a plugin without pair systems, or one whose pair systems have half-list forms
    /// and read only what the kernel weighs.
    pub const ANY: Self = Self {
        half: true,
        skin: true,
        why: "",
    };
    /// Full lists (each pair from both sides), with or without a skin.
    pub const FULL: Self = Self {
        half: false,
        skin: true,
        why: "",
    };
    /// Full lists built with the kernel support exactly (walls, a domain decomposition: their
    /// layers and exchanges are sized by it).
    pub const FULL_EXACT: Self = Self {
        half: false,
        skin: false,
        why: "",
    };

    /// These lists, refused for `why`.
    pub const fn because(self, why: &'static str) -> Self {
        Self { why, ..self }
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

    /// The scene's plugin of the family `F` names, if it has one.
    pub fn family<F: ?Sized + 'static>(&self) -> Option<&dyn SphPlugin<D>> {
        let family = Family::of::<F>();
        self.plugins
            .iter()
            .find(|p| p.family() == Some(family))
            .map(|p| p.as_ref())
    }

    /// The scene's plugins, in build order.
    pub fn plugins(&self) -> impl Iterator<Item = &dyn SphPlugin<D>> {
        self.plugins.iter().map(|p| p.as_ref())
    }

    /// The names of the scene's plugins, in build order.
    pub fn plugin_names(&self) -> Vec<&'static str> {
        self.plugins.iter().map(|p| p.name()).collect()
    }
}
