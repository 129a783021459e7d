//! The step schedule and the [`Simulation`] that owns it.
//!
//! One run of the [`SphStep`] schedule advances one time step. Its [`SphSystems`] sets are
//! chained in the algorithm's order; a user system placed in a set runs at that point of every
//! step, exactly like a built-in one. Ambiguity detection is on: two systems with conflicting
//! data access and no order between them are a build error, not a race.

use crate::components::*;
use crate::dim::{Dim, Vector, pow_n};
use crate::eos::{Eos, EquationOfState};
use crate::error::{SphError, SphResult};
use crate::kernel::{KernelKind, SmoothingKernel};
use crate::neighbours::NeighbourList;
use crate::output::{OutputConfig, ParquetOutput, ParticleColumns, RunMetadata};
use crate::resources::*;
use crate::systems;
use bevy_ecs::prelude::*;
use bevy_ecs::schedule::{
    InternedScheduleLabel, LogLevel, ScheduleBuildSettings, ScheduleLabel, SingleThreadedExecutor,
};
use bevy_ecs::system::{RunSystemOnce, ScheduleSystem};
use std::marker::PhantomData;

/// The schedule that advances one step.
#[derive(ScheduleLabel, Clone, Debug, PartialEq, Eq, Hash)]
pub struct SphStep;

/// The stages of a step, in order. Every built-in system lives in one of them.
#[derive(SystemSet, Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum SphSystems {
    /// First half kick, drift and prediction (skipped before the first force evaluation).
    Drift,
    /// Cell list and neighbour pairs.
    Neighbours,
    /// Summation density and volume (II.13, II.16).
    Density,
    /// Pressure and temperature from the equation of state (II.3, II.4).
    Eos,
    /// Wall pressure and no-slip velocity extrapolated from the fluid (scenes with walls).
    Walls,
    /// Pressure force (II.19); opens the force accumulator.
    Pressure,
    /// Dissipative force (II.43 / II.46 / III.55).
    Dissipation,
    /// Body forces and any user force.
    BodyForces,
    /// Entropy rate (II.12).
    Entropy,
    /// Closing half kick (skipped before the first force evaluation).
    Kick,
    /// Opt-in particle shifting (skipped before the first force evaluation).
    Shifting,
    /// Next time step and the non-finite check.
    Timestep,
    /// Whole-system diagnostics.
    Diagnostics,
    /// Output and probes.
    Output,
}

/// The debug invariant checks ([`StabilityChecks::debug_invariants`]), one after each set.
#[derive(SystemSet, Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct SphChecks;

/// A system that fails the run if any fluid particle's state is non-finite after `set`.
fn invariant_check<D: Dim>(
    set: SphSystems,
) -> impl FnMut(
    Res<Clock>,
    ResMut<RunStatus>,
    Query<
        (
            &ParticleId,
            &Position<D>,
            &Velocity<D>,
            &Force<D>,
            &Density,
            &Pressure,
            &Entropy,
        ),
        With<Fluid>,
    >,
) {
    let stage = set.name();
    move |clock, mut status, particles| {
        if status.error.is_some() {
            return;
        }
        for (id, r, u, f, rho, p, s) in &particles {
            let quantity = if !r.0.is_finite() {
                "position"
            } else if !u.0.is_finite() {
                "velocity"
            } else if !f.0.is_finite() {
                "force"
            } else if !rho.0.is_finite() {
                "density"
            } else if !p.0.is_finite() {
                "pressure"
            } else if !s.0.is_finite() {
                "entropy"
            } else {
                continue;
            };
            status.fail(SphError::NonFinite {
                step: clock.step,
                time: clock.time,
                id: id.0,
                position: (0..D::N).map(|k| r.0.get(k)).collect(),
                quantity,
                stage,
                cause: format!("the {quantity} was finite before the {stage} set and is not after it: a system of that set produced it"),
            });
            return;
        }
    }
}

impl SphSystems {
    /// The set's name, for messages.
    pub fn name(self) -> &'static str {
        match self {
            SphSystems::Drift => "Drift",
            SphSystems::Neighbours => "Neighbours",
            SphSystems::Density => "Density",
            SphSystems::Eos => "Eos",
            SphSystems::Walls => "Walls",
            SphSystems::Pressure => "Pressure",
            SphSystems::Dissipation => "Dissipation",
            SphSystems::BodyForces => "BodyForces",
            SphSystems::Entropy => "Entropy",
            SphSystems::Kick => "Kick",
            SphSystems::Shifting => "Shifting",
            SphSystems::Timestep => "Timestep",
            SphSystems::Diagnostics => "Diagnostics",
            SphSystems::Output => "Output",
        }
    }

    /// Every set, in order.
    pub const ALL: [SphSystems; 14] = [
        SphSystems::Drift,
        SphSystems::Neighbours,
        SphSystems::Density,
        SphSystems::Eos,
        SphSystems::Walls,
        SphSystems::Pressure,
        SphSystems::Dissipation,
        SphSystems::BodyForces,
        SphSystems::Entropy,
        SphSystems::Kick,
        SphSystems::Shifting,
        SphSystems::Timestep,
        SphSystems::Diagnostics,
        SphSystems::Output,
    ];
}

fn clock_ready(clock: Res<Clock>) -> bool {
    clock.ready
}

thread_local! {
    /// Errors bevy reported for systems of a schedule run on this thread (a missing resource,
    /// a panic in a user system): collected here so that `step` returns them as
    /// [`SphError::System`] instead of aborting the program. The step schedule's executor is
    /// single-threaded, so its systems report on the thread that runs it.
    static SYSTEM_ERRORS: std::cell::RefCell<Vec<String>> = const { std::cell::RefCell::new(Vec::new()) };
}

fn record_system_error(error: bevy_ecs::error::BevyError, ctx: bevy_ecs::error::ErrorContext) {
    let message = format!("{} `{}`: {}", ctx.kind(), ctx.name(), error);
    SYSTEM_ERRORS.with(|e| e.borrow_mut().push(message));
}

fn take_system_errors() -> Option<String> {
    SYSTEM_ERRORS.with(|e| {
        let mut e = e.borrow_mut();
        if e.is_empty() {
            None
        } else {
            Some(std::mem::take(&mut *e).join("; "))
        }
    })
}

/// Builds a [`Simulation`]: the scene's physics, and only the systems it asks for.
///
/// Without [`dissipation`](Self::dissipation) the scene is inviscid (no dissipation system);
/// without [`entropy`](Self::entropy) it is isentropic (no entropy system); without
/// [`body_force`](Self::body_force) there is no body-force system.
#[derive(Debug)]
pub struct SimulationBuilder<D: Dim> {
    domain: Domain<D>,
    kernel: SmoothingKernel,
    eos: Option<Eos>,
    dissipation: Option<Dissipation>,
    entropy: Option<EntropyForm>,
    body_force: Option<D::Vector>,
    time_stepping: TimeStepping,
    name: String,
    output: Option<OutputConfig>,
    shifting: Option<systems::shifting::ParticleShifting>,
    checks: StabilityChecks,
    walls: Option<WallBoundary>,
    density: DensityForm,
}

impl<D: Dim> SimulationBuilder<D> {
    /// Solid walls: the scene's [`WallParticle`]s act on
    /// the fluid through the wall condition of Adami, Hu & Adams (2012) (see
    /// [`systems::walls`]). Required when the scene has wall particles.
    pub fn walls(mut self, boundary: WallBoundary) -> Self {
        self.walls = Some(boundary);
        self
    }

    /// How density is obtained (default: summation, II.13); see [`DensityForm`].
    pub fn density(mut self, form: DensityForm) -> Self {
        self.density = form;
        self
    }

    /// The stability envelope checked during the run (default: [`StabilityChecks::default`]).
    pub fn stability(mut self, checks: StabilityChecks) -> Self {
        self.checks = checks;
        self
    }

    /// Opt-in particle shifting (see [`systems::shifting`]); breaks exact conservation.
    pub fn particle_shifting(mut self, shifting: systems::shifting::ParticleShifting) -> Self {
        self.shifting = Some(shifting);
        self
    }

    /// Parquet output (see [`crate::output`]); the directory is prepared by `build`.
    pub fn output(mut self, config: OutputConfig) -> Self {
        self.output = Some(config);
        self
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
    /// The equation of state (required).
    pub fn eos(mut self, eos: impl EquationOfState) -> Self {
        self.eos = Some(Eos::new(eos));
        self
    }
    /// A dissipation model with shear viscosity `mu` (Pa s).
    pub fn dissipation(mut self, model: DissipationModel, mu: f64) -> Self {
        self.dissipation = Some(Dissipation { model, mu });
        self
    }
    /// Viscous heating into the entropy (II.12) in the given form.
    pub fn entropy(mut self, form: EntropyForm) -> Self {
        self.entropy = Some(form);
        self
    }
    /// A uniform body force per unit mass (m/s^2).
    pub fn body_force(mut self, f: D::Vector) -> Self {
        self.body_force = Some(f);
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

    fn validate(&self) -> SphResult<()> {
        let positive = |name: &'static str, value: f64| {
            if value.is_finite() && value > 0.0 {
                Ok(())
            } else {
                Err(SphError::InvalidParameter {
                    name,
                    value,
                    reason: "must be finite and positive",
                })
            }
        };
        positive("h", self.kernel.h)?;
        positive("time_stepping.cfl", self.time_stepping.cfl)?;
        positive("time_stepping.viscous", self.time_stepping.viscous)?;
        positive("time_stepping.force", self.time_stepping.force)?;
        if !(self.time_stepping.dt_max > 0.0) {
            return Err(SphError::InvalidParameter {
                name: "time_stepping.dt_max",
                value: self.time_stepping.dt_max,
                reason: "must be positive",
            });
        }
        if let Some(dt) = self.time_stepping.fixed {
            positive("time_stepping.fixed", dt)?;
        }
        let eos = self.eos.as_ref().ok_or(SphError::InvalidParameter {
            name: "eos",
            value: f64::NAN,
            reason: "an equation of state is required (SimulationBuilder::eos)",
        })?;
        positive("eos reference density", eos.reference_density())?;
        positive("eos reference sound speed", eos.reference_sound_speed())?;
        if let Some(d) = &self.dissipation {
            if !(d.mu.is_finite() && d.mu >= 0.0) {
                return Err(SphError::InvalidParameter {
                    name: "mu",
                    value: d.mu,
                    reason: "must be finite and >= 0",
                });
            }
            if !d.lambda().is_finite() {
                return Err(SphError::InvalidParameter {
                    name: "lambda",
                    value: d.lambda(),
                    reason: "must be finite",
                });
            }
        }
        if let DensityForm::Continuity { delta } = self.density {
            if !(delta.is_finite() && delta >= 0.0) {
                return Err(SphError::InvalidParameter {
                    name: "density.delta",
                    value: delta,
                    reason: "must be finite and >= 0",
                });
            }
            if self.shifting.is_some() {
                return Err(SphError::InvalidParameter {
                    name: "density",
                    value: f64::NAN,
                    reason: "the continuity form integrates the density along the particles' motion; particle shifting moves them outside it (use one or the other)",
                });
            }
        }
        if let Some(f) = self.body_force
            && !f.is_finite()
        {
            return Err(SphError::InvalidParameter {
                name: "body_force",
                value: f64::NAN,
                reason: "must be finite",
            });
        }
        self.domain.validate(self.kernel.radius())
    }

    /// The run metadata written into every output file.
    fn metadata(&self) -> RunMetadata {
        let mut m = RunMetadata::default();
        let vec = |v: D::Vector| format!("{:?}", (0..D::N).map(|k| v.get(k)).collect::<Vec<_>>());
        m.set("version", env!("CARGO_PKG_VERSION"));
        m.set("scene", &self.name);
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
        m.set(
            "eos",
            self.eos.as_ref().map_or("none".into(), |e| e.describe()),
        );
        match &self.dissipation {
            Some(d) => {
                m.set("dissipation", d.model.name());
                m.set("mu", d.mu);
                m.set("lambda", d.lambda());
                m.set("kappa", d.bulk::<D>());
            }
            None => m.set("dissipation", "none"),
        }
        m.set(
            "entropy",
            self.entropy.map_or("none (isentropic)", |f| f.name()),
        );
        m.set("body_force", self.body_force.map_or("none".into(), vec));
        m.set(
            "integrator",
            "kick-drift-kick, dissipation at the predicted end-of-step velocity",
        );
        m.set("density", self.density.name());
        m.set("walls", self.walls.map_or("none", |w| w.slip.name()));
        m.set(
            "shifting",
            self.shifting
                .map_or("none".to_string(), |s| format!("{s:?}")),
        );
        let t = &self.time_stepping;
        m.set(
            "time_stepping",
            format!(
                "cfl={}, viscous={}, force={}, dt_max={}, fixed={:?}",
                t.cfl, t.viscous, t.force, t.dt_max, t.fixed
            ),
        );
        if let Some(o) = &self.output {
            m.set("codec", o.codec.name());
        }
        m
    }

    /// Checks the parameters and assembles World and schedule; prepares the output
    /// directory.
    pub fn build(self) -> SphResult<Simulation<D>> {
        self.validate()?;
        let mut world = World::new();
        world.insert_resource(bevy_ecs::error::FallbackErrorHandler(record_system_error));
        world.insert_resource(self.metadata());
        let mut columns = ParticleColumns::default();
        register_particle_columns::<D>(&mut columns);
        world.insert_resource(columns);
        world.insert_resource(self.domain.clone());
        world.insert_resource(self.kernel);
        world.insert_resource(self.eos.expect("validated"));
        world.insert_resource(self.time_stepping);
        world.insert_resource(Clock::default());
        world.insert_resource(RunStatus::default());
        world.insert_resource(NeighbourList::<D>::default());
        world.insert_resource(systems::eos::EosSummary::default());
        world.insert_resource(systems::timestep::StepReport::default());
        world.insert_resource(Diagnostics::default());
        world.insert_resource(DiagnosticsLog::default());

        let mut schedule = Schedule::new(SphStep);
        // Rayon runs inside the pair systems; bevy's own task pool would compete for the cores.
        schedule.set_executor(SingleThreadedExecutor::new());
        schedule.set_build_settings(ScheduleBuildSettings {
            ambiguity_detection: LogLevel::Error,
            ..Default::default()
        });
        // The algorithm's order, from the one list of sets.
        for pair in SphSystems::ALL.windows(2) {
            schedule.configure_sets(pair[0].before(pair[1]));
        }
        for set in SphSystems::ALL {
            schedule.configure_sets(set.run_if(healthy));
        }
        schedule.configure_sets(
            (SphSystems::Drift, SphSystems::Kick, SphSystems::Shifting).run_if(clock_ready),
        );

        use systems::*;
        schedule.add_systems((
            integrate::kick_drift::<D>.in_set(SphSystems::Drift),
            neighbours::find_neighbours::<D>.in_set(SphSystems::Neighbours),
            eos::equation_of_state.in_set(SphSystems::Eos),
            pressure::pressure_force::<D>.in_set(SphSystems::Pressure),
            integrate::kick::<D>.in_set(SphSystems::Kick),
            timestep::time_step::<D>.in_set(SphSystems::Timestep),
            diagnostics::diagnostics::<D>.in_set(SphSystems::Diagnostics),
        ));
        world.insert_resource(self.density);
        match self.density {
            DensityForm::Summation => {
                schedule.add_systems(density::summation_density::<D>.in_set(SphSystems::Density));
            }
            DensityForm::Continuity { .. } => {
                use density::molteni_colagrossi2009 as mc;
                schedule.add_systems((
                    mc::continuity_predict::<D>
                        .after(integrate::kick_drift::<D>)
                        .in_set(SphSystems::Drift),
                    mc::continuity_density::<D>.in_set(SphSystems::Density),
                ));
            }
        }
        if let Some(w) = self.walls {
            use walls::adami2012;
            world.insert_resource(w);
            schedule.add_systems((
                adami2012::move_walls::<D>
                    .after(integrate::kick_drift::<D>)
                    .in_set(SphSystems::Drift),
                adami2012::extrapolate_walls::<D>.in_set(SphSystems::Walls),
            ));
        }
        if let Some(d) = self.dissipation {
            world.insert_resource(d);
            let system = match d.model {
                DissipationModel::MonaghanClearyGingold => {
                    dissipation::monaghan_cleary_gingold::mcg_dissipation::<D>.into_configs()
                }
                DissipationModel::Morris => {
                    dissipation::morris1997::morris_dissipation::<D>.into_configs()
                }
                DissipationModel::Newtonian { .. } => {
                    dissipation::espanol_revenga2003::newtonian_dissipation::<D>.into_configs()
                }
            };
            schedule.add_systems(system.in_set(SphSystems::Dissipation));
        }
        if let Some(form) = self.entropy {
            world.insert_resource(form);
            schedule.add_systems(entropy::entropy_rate::<D>.in_set(SphSystems::Entropy));
        }
        if let Some(f) = self.body_force {
            world.insert_resource(BodyForce::<D>(f));
            schedule.add_systems(body_force::body_force::<D>.in_set(SphSystems::BodyForces));
        }
        let mut checks = self.checks;
        if self.shifting.is_some() || self.walls.is_some() {
            // Shifting is not conservative, and walls do work on the fluid (a moving wall,
            // the extrapolated wall pressure): total energy is no invariant there.
            checks.energy_rise = None;
        }
        world.insert_resource(checks);
        if checks.debug_invariants {
            for (k, &set) in SphSystems::ALL.iter().enumerate() {
                let check = invariant_check::<D>(set).after(set).in_set(SphChecks);
                match SphSystems::ALL.get(k + 1) {
                    Some(&next) => schedule.add_systems(check.before(next)),
                    None => schedule.add_systems(check),
                };
            }
        }
        if let Some(s) = self.shifting {
            world.insert_resource(s);
            schedule.add_systems(shifting::shift_particles::<D>.in_set(SphSystems::Shifting));
        }
        if let Some(config) = self.output {
            world.insert_resource(ParquetOutput::open(config)?);
            schedule.add_systems(output::write_output::<D>.in_set(SphSystems::Output));
        }
        Ok(Simulation {
            world,
            schedule,
            name: self.name,
            last_good: LastGood::default(),
            _d: PhantomData,
        })
    }
}

/// Particles per spawn batch (see [`Simulation::spawn_fluid`]).
const SPAWN_CHUNK: usize = 1 << 15;

/// A scene: the [`World`] of particles and resources plus the [`SphStep`] schedule.
pub struct Simulation<D: Dim> {
    world: World,
    schedule: Schedule,
    name: String,
    last_good: LastGood<D>,
    _d: PhantomData<D>,
}

/// The integrator state at the start of the current step (kept only for runs with output),
/// so that a failed step can still leave its last good state on disk.
struct LastGood<D: Dim> {
    clock: Option<Clock>,
    state: Vec<(D::Vector, D::Vector, f64, D::Vector, f64, f64)>,
    walls: Vec<D::Vector>,
}

impl<D: Dim> Default for LastGood<D> {
    fn default() -> Self {
        Self {
            clock: None,
            state: Vec::new(),
            walls: Vec::new(),
        }
    }
}

impl<D: Dim> LastGood<D> {
    fn capture(&mut self, world: &mut World) {
        self.clock = Some(world.resource::<Clock>().clone());
        self.state.clear();
        let mut q = world.query_filtered::<(
            &Position<D>,
            &Velocity<D>,
            &Entropy,
            &Force<D>,
            &EntropyRate,
            &Density,
        ), With<Fluid>>();
        self.state.extend(
            q.iter(world)
                .map(|(r, u, s, f, sdot, rho)| (r.0, u.0, s.0, f.0, sdot.0, rho.0)),
        );
        self.walls.clear();
        let mut w = world.query_filtered::<&Position<D>, (With<Wall>, Without<Fluid>)>();
        self.walls.extend(w.iter(world).map(|r| r.0));
    }

    /// Puts the captured state back; false if there is none or the particles changed.
    fn restore(&mut self, world: &mut World) -> bool {
        let Some(clock) = self.clock.take() else {
            return false;
        };
        let mut q = world.query_filtered::<(
            &mut Position<D>,
            &mut Velocity<D>,
            &mut Entropy,
            &mut Force<D>,
            &mut EntropyRate,
            &mut Density,
        ), With<Fluid>>();
        let mut w = world.query_filtered::<&mut Position<D>, (With<Wall>, Without<Fluid>)>();
        if q.iter(world).count() != self.state.len() || w.iter(world).count() != self.walls.len() {
            return false;
        }
        for ((mut r, mut u, mut s, mut f, mut sdot, mut rho), &(r0, u0, s0, f0, sdot0, rho0)) in
            q.iter_mut(world).zip(&self.state)
        {
            (r.0, u.0, s.0, f.0, sdot.0, rho.0) = (r0, u0, s0, f0, sdot0, rho0);
        }
        for (mut r, &r0) in w.iter_mut(world).zip(&self.walls) {
            r.0 = r0;
        }
        *world.resource_mut::<Clock>() = clock;
        true
    }
}

impl<D: Dim> std::fmt::Debug for Simulation<D> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Simulation")
            .field("name", &self.name)
            .field("dim", &D::NAME)
            .finish_non_exhaustive()
    }
}

impl<D: Dim> Simulation<D> {
    /// Starts a builder.
    pub fn builder() -> SimulationBuilder<D> {
        SimulationBuilder {
            domain: Domain::unbounded(),
            kernel: SmoothingKernel::new(KernelKind::WendlandC2, f64::NAN),
            eos: None,
            dissipation: None,
            entropy: None,
            body_force: None,
            time_stepping: TimeStepping::default(),
            name: "scene".into(),
            output: None,
            shifting: None,
            checks: StabilityChecks::default(),
            walls: None,
            density: DensityForm::Summation,
        }
    }

    /// The scene's name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The World.
    pub fn world(&self) -> &World {
        &self.world
    }

    /// The World, mutably (spawn particles, insert resources).
    pub fn world_mut(&mut self) -> &mut World {
        &mut self.world
    }

    /// The step schedule, for ordering a user system finely or inspecting the systems.
    pub fn schedule_mut(&mut self) -> &mut Schedule {
        &mut self.schedule
    }

    /// The schedule's label.
    pub fn label(&self) -> InternedScheduleLabel {
        self.schedule.label()
    }

    /// Adds systems into `set`; they run at that point of every step (and in the first force
    /// evaluation, for the force sets).
    pub fn add_systems<M>(
        &mut self,
        set: SphSystems,
        systems: impl IntoScheduleConfigs<ScheduleSystem, M>,
    ) -> &mut Self {
        self.schedule.add_systems(systems.in_set(set));
        self
    }

    /// Spawns one fluid particle.
    pub fn spawn(&mut self, particle: FluidParticle<D>) -> Entity {
        self.world.spawn(particle).id()
    }

    /// Spawns fluid particles at `positions` (m) with velocities `velocity(r)` (m/s), ids
    /// counting on from the particles already present, mass `rho0 dx^n` (kg, `rho0` the
    /// EOS reference density) and entropy 0 (the reference entropy of
    /// [`WeaklyCompressible`](crate::eos::WeaklyCompressible) by default; set [`Entropy`]
    /// afterwards for another thermal state).
    pub fn spawn_fluid(
        &mut self,
        positions: &[D::Vector],
        dx: f64,
        velocity: impl Fn(D::Vector) -> D::Vector,
    ) {
        let first = self.next_id();
        let rho0 = self.world.resource::<Eos>().reference_density();
        let mass = rho0 * pow_n::<D>(dx);
        self.world
            .resource_mut::<RunMetadata>()
            .set("particle_spacing", dx);
        // In chunks: a whole-scene batch of bundles would double the peak memory of set-up.
        for (c, chunk) in positions.chunks(SPAWN_CHUNK).enumerate() {
            let base = first + (c * SPAWN_CHUNK) as u64;
            let batch: Vec<FluidParticle<D>> = chunk
                .iter()
                .enumerate()
                .map(|(k, &r)| FluidParticle::new(base + k as u64, r, velocity(r), mass, 0.0))
                .collect();
            self.world.spawn_batch(batch);
        }
    }

    /// The next free particle id: one past the largest id of any particle (fluid or wall).
    fn next_id(&mut self) -> u64 {
        self.world
            .query::<&ParticleId>()
            .iter(&self.world)
            .map(|id| id.0 + 1)
            .max()
            .unwrap_or(0)
    }

    /// Spawns wall particles at `positions` (m) moving with `velocity(r)` (m/s), each of
    /// volume `dx^n` (the lattice cell of spacing `dx`, m), ids counting on from the
    /// particles already present. The scene needs [`SimulationBuilder::walls`].
    pub fn spawn_walls(
        &mut self,
        positions: &[D::Vector],
        dx: f64,
        velocity: impl Fn(D::Vector) -> D::Vector,
    ) {
        let first = self.next_id();
        let rho0 = self.world.resource::<Eos>().reference_density();
        let volume = pow_n::<D>(dx);
        for (c, chunk) in positions.chunks(SPAWN_CHUNK).enumerate() {
            let base = first + (c * SPAWN_CHUNK) as u64;
            let batch: Vec<WallParticle<D>> = chunk
                .iter()
                .enumerate()
                .map(|(k, &r)| WallParticle::new(base + k as u64, r, velocity(r), volume, rho0))
                .collect();
            self.world.spawn_batch(batch);
        }
    }

    /// Sets every mass to `rho0 V_i` with `V_i` from the current positions (II.16), so that
    /// summation density starts at `rho0` exactly; removes the lattice offset of
    /// summation density at small `h/dx`.
    pub fn calibrate_masses(&mut self, rho0: f64) -> SphResult<()> {
        self.run_once(systems::neighbours::find_neighbours::<D>)?;
        self.run_once(systems::density::summation_density::<D>)?;
        for (mut m, v) in self
            .world
            .query::<(&mut Mass, &Volume)>()
            .iter_mut(&mut self.world)
        {
            m.0 = rho0 * v.0;
        }
        Ok(())
    }

    fn run_once<M>(&mut self, system: impl IntoSystem<(), (), M>) -> SphResult<()> {
        self.world
            .run_system_once(system)
            .map_err(|e| SphError::System(e.to_string()))?;
        self.take_error()
    }

    fn take_error(&mut self) -> SphResult<()> {
        if let Some(message) = take_system_errors() {
            return Err(SphError::System(message));
        }
        match self.world.resource_mut::<RunStatus>().error.take() {
            Some(e) => Err(e),
            None => Ok(()),
        }
    }

    fn validate_particles(&mut self) -> SphResult<()> {
        let mut n = 0;
        for (id, r, u, m, s) in self
            .world
            .query_filtered::<(&ParticleId, &Position<D>, &Velocity<D>, &Mass, &Entropy), With<Fluid>>()
            .iter(&self.world)
        {
            n += 1;
            let bad = |quantity, value: f64, reason| SphError::InvalidParticle { id: id.0, quantity, value, reason };
            if !r.0.is_finite() {
                return Err(bad("position", f64::NAN, "must be finite"));
            }
            if !u.0.is_finite() {
                return Err(bad("velocity", f64::NAN, "must be finite"));
            }
            if !(m.0.is_finite() && m.0 > 0.0) {
                return Err(bad("mass", m.0, "must be finite and positive"));
            }
            if !s.0.is_finite() {
                return Err(bad("entropy", s.0, "must be finite"));
            }
        }
        if n == 0 {
            return Err(SphError::EmptyScene);
        }
        let with_walls = self.world.contains_resource::<WallBoundary>();
        for (id, r, u, v, fluid) in self
            .world
            .query_filtered::<(&ParticleId, &Position<D>, &Velocity<D>, &Volume, Has<Fluid>), With<Wall>>()
            .iter(&self.world)
        {
            let bad = |quantity, value: f64, reason| SphError::InvalidParticle { id: id.0, quantity, value, reason };
            if !with_walls {
                return Err(bad("wall", f64::NAN, "the scene has wall particles but no wall treatment (SimulationBuilder::walls)"));
            }
            if fluid {
                return Err(bad("wall", f64::NAN, "a particle cannot be both Fluid and Wall"));
            }
            if !r.0.is_finite() {
                return Err(bad("position", f64::NAN, "must be finite"));
            }
            if !u.0.is_finite() {
                return Err(bad("velocity", f64::NAN, "must be finite"));
            }
            if !(v.0.is_finite() && v.0 > 0.0) {
                return Err(bad("volume", v.0, "a wall particle's volume must be finite and positive"));
            }
        }
        Ok(())
    }

    /// Builds the schedule (reporting ambiguities), checks the particles and evaluates the
    /// forces of the initial state. Called by the first [`step`](Self::step) if needed.
    pub fn initialize(&mut self) -> SphResult<()> {
        if self.world.resource::<Clock>().ready {
            return Ok(());
        }
        self.schedule
            .initialize(&mut self.world)
            .map_err(|e| SphError::Schedule(e.to_string(self.schedule.graph(), &self.world)))?;
        self.validate_particles()?;
        self.schedule.run(&mut self.world);
        self.take_error()
    }

    /// Advances one step. With output every `dt` of simulated time, the step is shortened
    /// to land on the next output time.
    pub fn step(&mut self) -> SphResult<()> {
        self.initialize()?;
        let next = self
            .world
            .get_resource::<ParquetOutput>()
            .and_then(|o| o.next_time());
        if let Some(t_out) = next {
            let mut clock = self.world.resource_mut::<Clock>();
            let left = t_out - clock.time;
            if left > 0.0 && clock.dt > left {
                clock.dt = left;
            }
        }
        let keep = self.world.contains_resource::<ParquetOutput>();
        if keep {
            self.last_good.capture(&mut self.world);
        }
        self.schedule.run(&mut self.world);
        let result = self.take_error();
        if let Err(e) = &result {
            self.record_failure(e);
        }
        result
    }

    /// After a failed step of a run with output: flushes the diagnostics, writes the failing
    /// state under `failure/`, then puts the state of the start of the step (the last good
    /// one) back into the World and writes it as a regular, restartable snapshot in
    /// `particles/` (unless that step's snapshot exists). Best effort: the step's own error
    /// is what the caller gets; the World is left holding the last good state.
    fn record_failure(&mut self, error: &SphError) {
        let Some(mut out) = self.world.remove_resource::<ParquetOutput>() else {
            return;
        };
        let _ = out.flush_diagnostics::<D>(&mut self.world);
        let _ = out.write_failure::<D>(&mut self.world, error);
        if self.last_good.restore(&mut self.world) {
            // The continuity form's density is state (restored above); summation's is not.
            let summation = !matches!(
                self.world.get_resource::<DensityForm>(),
                Some(DensityForm::Continuity { .. })
            );
            if !summation {
                for (m, rho, mut v) in self
                    .world
                    .query_filtered::<(&Mass, &Density, &mut Volume), With<Fluid>>()
                    .iter_mut(&mut self.world)
                {
                    v.0 = m.0 / rho.0;
                }
            }
            let refreshed = self
                .run_once(systems::neighbours::find_neighbours::<D>)
                .is_ok()
                && (!summation
                    || self
                        .run_once(systems::density::summation_density::<D>)
                        .is_ok())
                && self.run_once(systems::eos::equation_of_state).is_ok();
            let step = self.world.resource::<Clock>().step;
            if refreshed && out.last_snapshot() != Some(step) {
                let _ = out.write_snapshot::<D>(&mut self.world);
            }
        }
        self.world.insert_resource(out);
    }

    /// Ends the run's output explicitly: writes a final snapshot (unless one was just
    /// written at this step) and the remaining diagnostics rows. Returns every file written.
    pub fn finish(&mut self) -> SphResult<Vec<std::path::PathBuf>> {
        let Some(mut out) = self.world.remove_resource::<ParquetOutput>() else {
            return Ok(Vec::new());
        };
        let step = self.world.resource::<Clock>().step;
        let mut result = Ok(());
        if out.last_snapshot() != Some(step) && self.world.resource::<Clock>().ready {
            result = out.write_snapshot::<D>(&mut self.world).map(|_| ());
        }
        let result = result.and_then(|_| out.flush_diagnostics::<D>(&mut self.world).map(|_| ()));
        let files = out.files.clone();
        self.world.insert_resource(out);
        result.map(|_| files)
    }

    /// Loads a `particles/` snapshot (written by a run of the same dimension) into this
    /// simulation, which must hold no particles yet, and continues from it: stepping on
    /// reproduces the original run bit for bit.
    pub fn restart_from(&mut self, path: impl AsRef<std::path::Path>) -> SphResult<()> {
        let path = path.as_ref();
        let snapshot = crate::output::restart::read_snapshot(path)?;
        snapshot.restore::<D>(&mut self.world, path)?;
        self.schedule
            .initialize(&mut self.world)
            .map_err(|e| SphError::Schedule(e.to_string(self.schedule.graph(), &self.world)))?;
        self.validate_particles()
    }

    /// Advances `n` steps.
    pub fn run_steps(&mut self, n: u64) -> SphResult<()> {
        for _ in 0..n {
            self.step()?;
        }
        Ok(())
    }

    /// Advances until `t_end` (s), shortening the last step to land on it.
    pub fn run_until(&mut self, t_end: f64) -> SphResult<()> {
        self.initialize()?;
        loop {
            let clock = self.world.resource::<Clock>();
            let left = t_end - clock.time;
            if left <= 1e-12 * t_end.abs().max(clock.dt) {
                return Ok(());
            }
            if clock.dt > left {
                self.world.resource_mut::<Clock>().dt = left;
            }
            self.step()?;
        }
    }

    /// The clock.
    pub fn clock(&self) -> &Clock {
        self.world.resource::<Clock>()
    }

    /// The latest diagnostics.
    pub fn diagnostics(&self) -> &Diagnostics {
        self.world.resource::<Diagnostics>()
    }

    /// Every step's diagnostics.
    pub fn diagnostics_log(&self) -> &[Diagnostics] {
        &self.world.resource::<DiagnosticsLog>().0
    }

    /// The names of the systems in the step schedule, in execution order (after
    /// [`initialize`](Self::initialize)).
    pub fn system_names(&self) -> Vec<String> {
        self.schedule
            .systems()
            .map(|it| it.map(|(_, s)| s.name().to_string()).collect())
            .unwrap_or_default()
    }

    /// Number of fluid particles.
    pub fn particle_count(&mut self) -> usize {
        self.world
            .query_filtered::<(), With<Fluid>>()
            .iter(&self.world)
            .count()
    }
}
