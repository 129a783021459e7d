//! [`SimulationBuilder`]: the scene's core parameters plus a list of plugins.
//!
//! Its model methods are sugar: `.eos(e)` pushes [`EosPlugin`], `.dissipation(m)` pushes
//! [`DissipationPlugin`], `.entropy(form)` pushes the [`EntropyForm`], and so on; each family
//! holds at most one plugin, so calling a method again replaces the earlier choice.
//! [`add_plugin`](SimulationBuilder::add_plugin) adds any other [`SphPlugin`], a user's
//! included, and [`scheme`](SimulationBuilder::scheme) a named bundle of them.
//!
//! A new builder holds the [`Core`] plugin (neighbour search, integrator, time step,
//! diagnostics), summation density ([`SummationDensity`], II.13), the pressure force
//! ([`PressureForce`], II.19) and the default [`StabilityChecks`]; the equation of state is
//! required. Without `.dissipation(..)` the scene is inviscid, without `.entropy(..)`
//! isentropic, without `.body_force(..)` force-free: a scene schedules only what it asks for.

use crate::dim::{Dim, Vector};
use crate::domain::Domain;
use crate::error::{SphError, SphResult};
use crate::kernel::{KernelKind, SmoothingKernel};
use crate::output::{OutputConfig, RunMetadata};
use crate::plugin::{Scene, SphPlugin, SphScheme};
use crate::simulation::Simulation;
use crate::systems::body_force::BodyForce;
use crate::systems::checks::EnergyInvariant;
use crate::systems::checks::StabilityChecks;
use crate::systems::core::Core;
use crate::systems::density::DensityForm;
use crate::systems::density::SummationDensity;
use crate::systems::density::molteni_colagrossi2009::ContinuityDensity;
use crate::systems::diagnostics::{DiagnosticsColumns, ExternalWork};
use crate::systems::dissipation::PaperDissipation;
use crate::systems::dissipation::{DissipationModel, DissipationPlugin};
use crate::systems::entropy::EntropyForm;
use crate::systems::eos::EosPlugin;
use crate::systems::eos::EquationOfState;
use crate::systems::pressure::PressureForce;
use crate::systems::shifting::ParticleShifting;
use crate::systems::timestep::{PluginStepLimits, TimeStepping};
use crate::systems::walls::WallBoundary;
use bevy_ecs::prelude::Resource;
use std::any::{Any, TypeId};

/// Builds a [`Simulation`]: core parameters and the plugins of the scene's physics.
pub struct SimulationBuilder<D: Dim> {
    domain: Domain<D>,
    kernel: SmoothingKernel,
    time_stepping: TimeStepping,
    name: String,
    plugins: Vec<Box<dyn SphPlugin<D>>>,
    scheme: Option<&'static str>,
}

impl<D: Dim> std::fmt::Debug for SimulationBuilder<D> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SimulationBuilder")
            .field("name", &self.name)
            .field("kernel", &self.kernel)
            .field(
                "plugins",
                &self.plugins.iter().map(|p| p.name()).collect::<Vec<_>>(),
            )
            .finish_non_exhaustive()
    }
}

impl<D: Dim> Default for SimulationBuilder<D> {
    fn default() -> Self {
        Self::new()
    }
}

impl<D: Dim> SimulationBuilder<D> {
    /// A builder with the core, summation density, the pressure force and the default
    /// stability checks (see the module docs).
    pub fn new() -> Self {
        let b = Self {
            domain: Domain::unbounded(),
            kernel: SmoothingKernel::new(KernelKind::WendlandC2, f64::NAN),
            time_stepping: TimeStepping::default(),
            name: "scene".into(),
            plugins: Vec::new(),
            scheme: None,
        };
        b.add_plugin(Core)
            .add_plugin(SummationDensity)
            .add_plugin(PressureForce)
            .add_plugin(StabilityChecks::default())
    }

    /// Adds a plugin. If the scene already holds a plugin of the same
    /// [`family`](SphPlugin::family), this one takes its place (and its position in the build
    /// order); otherwise it is built after those already added.
    pub fn add_plugin<P: SphPlugin<D>>(self, plugin: P) -> Self {
        self.add_boxed_plugin(Box::new(plugin))
    }

    /// [`add_plugin`](Self::add_plugin) for a plugin chosen at run time.
    pub fn add_boxed_plugin(mut self, plugin: Box<dyn SphPlugin<D>>) -> Self {
        let family = plugin.family();
        match self
            .plugins
            .iter()
            .position(|p| family.is_some() && p.family() == family)
        {
            Some(k) => self.plugins[k] = plugin,
            None => self.plugins.push(plugin),
        }
        self
    }

    /// Removes the plugin of type `P` (e.g. the default [`PressureForce`] for a scene that
    /// brings its own), if the builder holds one.
    pub fn without<P: SphPlugin<D>>(mut self) -> Self {
        self.plugins
            .retain(|p| (p.as_ref() as &dyn Any).type_id() != TypeId::of::<P>());
        self
    }

    /// Removes the plugin of the family `F` names (e.g.
    /// [`ShiftingFamily`](crate::systems::shifting::ShiftingFamily)), if any.
    pub fn without_family<F: ?Sized + 'static>(mut self) -> Self {
        let family = crate::plugin::Family::of::<F>();
        self.plugins.retain(|p| p.family() != Some(family));
        self
    }

    /// Adds every plugin of a scheme (a named model, e.g.
    /// [`Colagrossi2017`](crate::schemes::Colagrossi2017)); its name goes into the run metadata.
    pub fn scheme<S: SphScheme<D>>(mut self, scheme: S) -> Self {
        self.scheme = Some(scheme.name());
        for p in scheme.plugins() {
            self = self.add_boxed_plugin(p);
        }
        self
    }

    /// The names of the plugins, in build order.
    pub fn plugin_names(&self) -> Vec<&'static str> {
        self.plugins.iter().map(|p| p.name()).collect()
    }

    /// The simulation box (default: unbounded).
    pub fn domain(mut self, domain: Domain<D>) -> Self {
        self.domain = domain;
        self
    }
    /// Kernel and smoothing length `h` (m) (default Wendland C2; `h` must be set).
    pub fn kernel(mut self, kind: KernelKind, h: f64) -> Self {
        self.kernel = SmoothingKernel::new(kind, h);
        self
    }
    /// Time-step control.
    pub fn time_stepping(mut self, t: TimeStepping) -> Self {
        self.time_stepping = t;
        self
    }
    /// The scene's name, for metadata.
    pub fn name(mut self, name: impl Into<String>) -> Self {
        self.name = name.into();
        self
    }

    /// The equation of state (required): [`EosPlugin`].
    pub fn eos<E: EquationOfState + Resource + Clone>(self, eos: E) -> Self {
        self.add_plugin(EosPlugin(eos))
    }
    /// A dissipation model (e.g.
    /// [`MonaghanClearyGingold::new(mu)`](crate::systems::dissipation::monaghan2005::MonaghanClearyGingold)):
    /// [`DissipationPlugin`].
    pub fn dissipation<M: DissipationModel>(self, model: M) -> Self {
        self.add_plugin(DissipationPlugin(model))
    }
    /// One of the paper's dissipation models, chosen at run time, with shear viscosity `mu`
    /// (Pa s).
    pub fn paper_dissipation(self, model: PaperDissipation, mu: f64) -> Self {
        self.add_boxed_plugin(model.plugin::<D>(mu))
    }
    /// Viscous heating into the entropy (II.12) in the given form.
    pub fn entropy(self, form: EntropyForm) -> Self {
        self.add_plugin(form)
    }
    /// A uniform body force per unit mass (m/s^2): [`BodyForce`].
    pub fn body_force(self, f: D::Vector) -> Self {
        self.add_plugin(BodyForce::<D>(f))
    }
    /// Solid walls: the scene's [`WallParticle`](crate::components::WallParticle)s act on the
    /// fluid through the wall condition of Adami, Hu & Adams (2012) (see
    /// [`crate::systems::walls`]). Required when the scene has wall particles.
    pub fn walls(self, boundary: WallBoundary) -> Self {
        self.add_plugin(boundary)
    }
    /// How density is obtained (default: summation, II.13); see [`DensityForm`].
    pub fn density(self, form: DensityForm) -> Self {
        match form {
            DensityForm::Summation => self.add_plugin(SummationDensity),
            DensityForm::Continuity { delta } => self.add_plugin(ContinuityDensity { delta }),
        }
    }
    /// The stability envelope checked during the run (default: [`StabilityChecks::default`]).
    pub fn stability(self, checks: StabilityChecks) -> Self {
        self.add_plugin(checks)
    }
    /// Opt-in particle shifting (see [`crate::systems::shifting`]); breaks exact conservation.
    pub fn particle_shifting(self, shifting: ParticleShifting) -> Self {
        self.add_plugin(shifting)
    }
    /// Parquet output (see [`crate::output`]); the directory is prepared by `build`.
    pub fn output(self, config: OutputConfig) -> Self {
        self.add_plugin(config)
    }

    /// Stops the run cleanly after the step during which `stop` was requested (see
    /// [`crate::stop`]): pushes the [`StopRequest`](crate::stop::StopRequest) plugin.
    pub fn stop_on(self, stop: crate::stop::StopRequest) -> Self {
        self.add_plugin(stop)
    }

    /// Stops the run cleanly on SIGINT or SIGTERM: the current step completes, the output is
    /// finished, and the step returns [`SphError::Interrupted`] naming the snapshot to restart
    /// from. Pushes [`StopOnSignals`](crate::systems::stop::StopOnSignals).
    pub fn stop_on_signals(self) -> Self {
        self.add_plugin(crate::systems::stop::StopOnSignals)
    }

    fn scene(&self) -> Scene<'_, D> {
        Scene {
            kernel: &self.kernel,
            domain: &self.domain,
            time_stepping: &self.time_stepping,
            plugins: &self.plugins,
        }
    }

    fn validate(&self) -> SphResult<()> {
        let positive = crate::error::require_positive;
        positive("h", self.kernel.h)?;
        self.time_stepping.validate()?;
        self.domain.validate(self.kernel.radius())?;
        let scene = self.scene();
        if scene.family::<crate::systems::eos::EosFamily>().is_none() {
            return Err(SphError::InvalidParameter {
                name: "eos",
                value: f64::NAN,
                reason: "an equation of state is required (SimulationBuilder::eos)",
            });
        }
        for p in &self.plugins {
            p.validate(&scene)?;
        }
        Ok(())
    }

    /// The run metadata written into every output file: the core parameters, then each
    /// plugin's [`describe`](SphPlugin::describe).
    fn metadata(&self) -> RunMetadata {
        let mut m = RunMetadata::default();
        let vec = |v: D::Vector| format!("{:?}", (0..D::N).map(|k| v.get(k)).collect::<Vec<_>>());
        m.set("version", env!("CARGO_PKG_VERSION"));
        m.set("schema_version", crate::output::SCHEMA_VERSION);
        m.set("scene", &self.name);
        if let Some(s) = self.scheme {
            m.set("scheme", s);
        }
        m.set("dimension", D::NAME);
        m.set(
            "units",
            "SI (m, kg, s, K); 2D extensive quantities per metre of depth",
        );
        m.set("kernel", self.kernel.kind.name());
        m.set("h", self.kernel.h);
        m.set("domain_lower", vec(self.domain.lower));
        m.set("domain_upper", vec(self.domain.upper));
        m.set("periodic", format!("{:?}", &self.domain.periodic[..D::N]));
        let t = &self.time_stepping;
        m.set(
            "time_stepping",
            format!(
                "cfl={}, viscous={}, force={}, dt_max={}, fixed={:?}",
                t.cfl, t.viscous, t.force, t.dt_max, t.fixed
            ),
        );
        // The optional families say "none" unless a plugin of theirs describes itself.
        m.set("dissipation", "none");
        m.set("entropy", "none (isentropic)");
        m.set("body_force", "none");
        m.set("walls", "none");
        m.set("shifting", "none");
        m.set("plugins", self.plugin_names().join(", "));
        let limits: Vec<&str> = self
            .plugins
            .iter()
            .flat_map(|p| p.time_step_limits().iter().copied())
            .collect();
        if !limits.is_empty() {
            m.set("time_step_limits_added", limits.join(", "));
        }
        let work: Vec<&str> = self
            .plugins
            .iter()
            .flat_map(|p| p.work_terms().iter().copied())
            .collect();
        if !work.is_empty() {
            m.set("work_terms", work.join(", "));
        }
        for p in &self.plugins {
            p.describe(&mut m);
        }
        let not_conserving: Vec<&str> = self
            .plugins
            .iter()
            .filter(|p| !p.conserves_energy())
            .map(|p| p.name())
            .collect();
        if !not_conserving.is_empty() {
            tracing::info!(
                plugins = %not_conserving.join(", "),
                "energy check off: these plugins do work on the fluid"
            );
            m.set(
                "energy_invariant",
                format!(
                    "no: work done on the fluid by {}",
                    not_conserving.join(", ")
                ),
            );
        } else {
            m.set("energy_invariant", "yes");
        }
        m
    }

    /// Checks the parameters, then builds every plugin into a new [`Simulation`] in order;
    /// prepares the output directory.
    pub fn build(self) -> SphResult<Simulation<D>> {
        self.validate()?;
        let mut sim = Simulation::empty(self.name.clone(), self.metadata());
        let mut columns = crate::output::ParticleColumns::default();
        for p in &self.plugins {
            p.columns(&mut columns);
        }
        let world = sim.world_mut();
        world.insert_resource(columns);
        world.insert_resource(self.domain.clone());
        world.insert_resource(self.kernel);
        world.insert_resource(self.time_stepping);
        world.insert_resource(EnergyInvariant(
            self.plugins.iter().all(|p| p.conserves_energy()),
        ));
        let mut limits = PluginStepLimits::default();
        for p in &self.plugins {
            for &name in p.time_step_limits() {
                limits.register(name)?;
            }
        }
        world.insert_resource(limits);
        let mut work = ExternalWork::default();
        for p in &self.plugins {
            for &name in p.work_terms() {
                work.register(name)?;
            }
        }
        world.insert_resource(work);
        let mut diagnostics = DiagnosticsColumns::default();
        for p in &self.plugins {
            for &column in p.diagnostics_columns() {
                diagnostics.register(column)?;
            }
        }
        world.insert_resource(diagnostics);
        for p in &self.plugins {
            p.build(&mut sim)?;
        }
        for p in &self.plugins {
            p.finish(&mut sim)?;
        }
        Ok(sim)
    }
}
