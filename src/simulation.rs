//! The [`Simulation`]: a scene's World and its step schedule, and the run API (spawn, step,
//! finish, restart). Systems enter it through plugins ([`crate::plugin`]) or
//! [`Simulation::add_systems`], and a built-in system can be replaced or removed
//! ([`Simulation::replace_system`], [`Simulation::remove_system`]).

use crate::builder::SimulationBuilder;
use crate::components::*;
use crate::dim::{Dim, pow_n};
use crate::eos::Eos;
use crate::error::{SphError, SphResult};
use crate::output::{ParquetOutput, RunMetadata};
use crate::resources::*;
use crate::schedule::{Slot, SphSystems, take_system_errors};
use crate::state::{ParticleState, StateQuery};
use crate::systems;
use bevy_ecs::intern::Interned;
use bevy_ecs::prelude::*;
use bevy_ecs::schedule::{InternedScheduleLabel, ScheduleCleanupPolicy, ScheduleConfigs};
use bevy_ecs::system::{RunSystemOnce, ScheduleSystem};
use std::collections::HashMap;
use std::marker::PhantomData;

/// A scene: the [`World`] of particles and resources plus the [`SphStep`](crate::schedule::SphStep) schedule.
pub struct Simulation<D: Dim> {
    world: World,
    schedule: Schedule,
    name: String,
    last_good: LastGood<D>,
    /// Slots used so far per set.
    slots: HashMap<SphSystems, u32>,
    /// Which slot each system added by function was placed in (for `replace_system`).
    placed: Vec<(Interned<dyn SystemSet>, Slot)>,
    /// Systems standing in for several others (see [`Simulation::fuse_systems`]).
    fusions: Vec<Fusion<D>>,
    _d: PhantomData<D>,
}

/// One system standing in for several (a fused pair pass): what it replaced, where those
/// were, and how to put them back.
struct Fusion<D: Dim> {
    parts: Vec<Interned<dyn SystemSet>>,
    slots: Vec<Slot>,
    fused: Interned<dyn SystemSet>,
    /// Metadata key the fusion wrote.
    key: &'static str,
    /// Puts the parts back, one per slot of `slots`, in order (with [`Simulation::place`]).
    restore: fn(&mut Simulation<D>, &[Slot]),
}

/// The integrator state at the start of the current step (kept only for runs with output),
/// so that a failed step can still leave its last good state on disk.
struct LastGood<D: Dim> {
    clock: Option<Clock>,
    state: Vec<ParticleState<D>>,
    walls: Vec<D::Vector>,
    /// The queries, made once: a `World::query` per step costs an allocation each time and
    /// grows the World's bookkeeping (resident memory rose by ~16 bytes per step).
    queries: Option<(FluidStateQuery<D>, WallPositionQuery<D>)>,
}

type FluidStateQuery<D> = QueryState<StateQuery<D>, With<Fluid>>;
type WallPositionQuery<D> = QueryState<&'static mut Position<D>, (With<Wall>, Without<Fluid>)>;

impl<D: Dim> Default for LastGood<D> {
    fn default() -> Self {
        Self {
            clock: None,
            state: Vec::new(),
            walls: Vec::new(),
            queries: None,
        }
    }
}

impl<D: Dim> LastGood<D> {
    fn queries(&mut self, world: &mut World) -> (FluidStateQuery<D>, WallPositionQuery<D>) {
        self.queries
            .take()
            .unwrap_or_else(|| (world.query_filtered(), world.query_filtered()))
    }

    fn capture(&mut self, world: &mut World) {
        self.clock = Some(world.resource::<Clock>().clone());
        let (mut q, mut w) = self.queries(world);
        self.state.clear();
        self.state
            .extend(q.iter(world).map(|item| ParticleState::read(&item)));
        self.walls.clear();
        self.walls.extend(w.iter(world).map(|r| r.0));
        self.queries = Some((q, w));
    }

    /// Puts the captured state back; false if there is none or the particles changed.
    fn restore(&mut self, world: &mut World) -> bool {
        let Some(clock) = self.clock.take() else {
            return false;
        };
        let (mut q, mut w) = self.queries(world);
        let same =
            q.iter(world).count() == self.state.len() && w.iter(world).count() == self.walls.len();
        if same {
            for (mut item, s) in q.iter_mut(world).zip(&self.state) {
                s.write(&mut item);
            }
            for (mut r, &r0) in w.iter_mut(world).zip(&self.walls) {
                r.0 = r0;
            }
            *world.resource_mut::<Clock>() = clock;
        }
        self.queries = Some((q, w));
        same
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
        SimulationBuilder::new()
    }

    /// An empty simulation: a World with the error handler installed and an empty step
    /// schedule. [`SimulationBuilder::build`] starts from it and builds the plugins into it.
    pub(crate) fn empty(name: String, metadata: RunMetadata) -> Self {
        let mut world = World::new();
        world.insert_resource(bevy_ecs::error::FallbackErrorHandler(
            crate::schedule::record_system_error,
        ));
        world.insert_resource(metadata);
        Simulation {
            world,
            schedule: crate::schedule::step_schedule(),
            name,
            last_good: LastGood::default(),
            slots: HashMap::new(),
            placed: Vec::new(),
            fusions: Vec::new(),
            _d: PhantomData,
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
    /// evaluation, for the force sets), after every system added to `set` before them, and in
    /// the order given when several are passed as a tuple. This is how a plugin adds its
    /// systems, so a user system sits beside a built-in one exactly as another built-in would:
    /// a user force added to [`SphSystems::BodyForces`] runs after gravity and accumulates into
    /// [`Force`] without an ambiguity.
    pub fn add_systems<M>(
        &mut self,
        set: SphSystems,
        systems: impl IntoScheduleConfigs<ScheduleSystem, M>,
    ) -> &mut Self {
        let slot = self.next_slot(set);
        self.schedule.add_systems(systems.chain().in_set(slot));
        self
    }

    /// Adds one system into `set` as [`add_systems`](Self::add_systems) does, and remembers its
    /// place so that [`replace_system`](Self::replace_system) can put another one there.
    pub fn add_system<M, N, S>(&mut self, set: SphSystems, system: S) -> &mut Self
    where
        S: IntoScheduleConfigs<ScheduleSystem, M> + IntoSystemSet<N> + Copy,
    {
        let key = system.into_system_set().intern();
        let slot = self.next_slot(set);
        self.placed.push((key, slot));
        self.schedule.add_systems(system.in_set(slot));
        self
    }

    fn next_slot(&mut self, set: SphSystems) -> Slot {
        let k = self.slots.entry(set).or_insert(0);
        let slot = Slot(set, *k);
        *k += 1;
        self.schedule.configure_sets(slot.in_set(set));
        if slot.1 > 0 {
            self.schedule
                .configure_sets(slot.after(Slot(set, slot.1 - 1)));
        }
        slot
    }

    /// Whether the system `s` (a system function) is in the step, added with
    /// [`add_system`](Self::add_system) and neither removed nor fused into another.
    pub fn has_system<N>(&self, s: impl IntoSystemSet<N>) -> bool {
        let key = s.into_system_set().intern();
        self.placed.iter().any(|(k, _)| *k == key)
    }

    /// Places `system` in `slot` (a place another system had: see
    /// [`fuse_systems`](Self::fuse_systems)), remembered as [`add_system`](Self::add_system) does.
    pub(crate) fn place<M, N, S>(&mut self, slot: Slot, system: S)
    where
        S: IntoScheduleConfigs<ScheduleSystem, M> + IntoSystemSet<N> + Copy,
    {
        self.placed.push((system.into_system_set().intern(), slot));
        self.schedule.add_systems(system.in_set(slot));
    }

    /// Puts `fused`, one system doing the work of `parts` (systems added with
    /// [`add_system`](Self::add_system)), at the place of the last of them, and records it
    /// in the run metadata under `key`. The fusion is an implementation detail the user never
    /// has to know about: [`replace_system`](Self::replace_system) or
    /// [`remove_system`](Self::remove_system) of any part first puts the parts back (`restore`
    /// places them again, one per slot, in order) and then acts on them.
    pub(crate) fn fuse_systems<M, N, S>(
        &mut self,
        parts: &[Interned<dyn SystemSet>],
        fused: S,
        key: &'static str,
        value: &str,
        restore: fn(&mut Simulation<D>, &[Slot]),
    ) -> SphResult<()>
    where
        S: IntoScheduleConfigs<ScheduleSystem, M> + IntoSystemSet<N> + Copy,
    {
        let mut slots = Vec::with_capacity(parts.len());
        for &part in parts {
            let Some(&(_, slot)) = self.placed.iter().find(|(k, _)| *k == part) else {
                return Err(SphError::Schedule(format!(
                    "fuse_systems: {part:?} is not in the schedule"
                )));
            };
            slots.push(slot);
        }
        for &part in parts {
            self.remove_placed(part)?;
        }
        let slot = *slots.last().expect("a fusion has parts");
        self.place(slot, fused);
        self.world.resource_mut::<RunMetadata>().set(key, value);
        self.fusions.push(Fusion {
            parts: parts.to_vec(),
            slots,
            fused: fused.into_system_set().intern(),
            key,
            restore,
        });
        Ok(())
    }

    /// Undoes every fusion that `key` is a part of (its parts back in their places); a
    /// fused system itself named by `key` just stops being a fusion.
    fn unfuse(&mut self, key: Interned<dyn SystemSet>) -> SphResult<()> {
        while let Some(k) = self
            .fusions
            .iter()
            .position(|f| f.fused == key || f.parts.contains(&key))
        {
            let f = self.fusions.remove(k);
            self.world.resource_mut::<RunMetadata>().set(f.key, "no");
            // (A fused system already gone with its whole set leaves nothing to put back.)
            if f.fused != key && self.placed.iter().any(|(k, _)| *k == f.fused) {
                self.remove_placed(f.fused)?;
                (f.restore)(self, &f.slots);
            }
        }
        Ok(())
    }

    /// Replaces the system `old` (a system function, e.g.
    /// `ecsph::systems::pressure::pressure_force::<D2>`) by `new`, at the same place of the step:
    /// same set, same position among the set's systems. Typed error if `old` is not in the
    /// schedule.
    pub fn replace_system<M, N, S>(
        &mut self,
        old: impl IntoSystemSet<N>,
        new: S,
    ) -> SphResult<&mut Self>
    where
        S: IntoScheduleConfigs<ScheduleSystem, M>,
    {
        let key = old.into_system_set().intern();
        self.unfuse(key)?;
        let Some(&(_, slot)) = self.placed.iter().find(|(k, _)| *k == key) else {
            return Err(SphError::Schedule(format!(
                "replace_system: {key:?} was not added with add_system (or was removed)"
            )));
        };
        self.remove_placed(key)?;
        let configs: ScheduleConfigs<ScheduleSystem> = new.chain().in_set(slot);
        self.schedule.add_systems(configs);
        Ok(self)
    }

    /// Removes the system `old` (a system function, or any system set) from the step; the
    /// order of the others is kept. Returns how many systems were removed; typed error if none.
    pub fn remove_system<N>(&mut self, old: impl IntoSystemSet<N>) -> SphResult<usize> {
        let key = old.into_system_set().intern();
        self.unfuse(key)?;
        self.remove_placed(key)
    }

    fn remove_placed(&mut self, key: Interned<dyn SystemSet>) -> SphResult<usize> {
        let n = self
            .schedule
            .remove_systems_in_set(
                key,
                &mut self.world,
                ScheduleCleanupPolicy::RemoveSystemsOnly,
            )
            .map_err(|e| SphError::Schedule(format!("remove_system {key:?}: {e}")))?;
        if n == 0 {
            return Err(SphError::Schedule(format!(
                "remove_system: {key:?} is not in the schedule"
            )));
        }
        self.placed.retain(|(k, _)| *k != key);
        Ok(n)
    }

    /// Spawns one fluid particle.
    pub fn spawn(&mut self, particle: FluidParticle<D>) -> Entity {
        self.world.spawn(particle).id()
    }

    /// Spawns fluid particles at `positions` (m) with velocities `velocity(r)` (m/s), ids
    /// counting on from the particles already present, mass `rho0 dx^n` (kg, `rho0` the
    /// EOS reference density) and entropy 0 (the reference entropy of
    /// [`WeaklyCompressible`](crate::eos::WeaklyCompressible) by default; set [`Entropy`]
    /// afterwards for another thermal state). Returns the spawned entities in the order of
    /// `positions`, so that a scene can attach its own components to them.
    ///
    /// ```
    /// use ecsph::bevy_ecs; // for the derive
    /// use ecsph::prelude::*;
    ///
    /// /// A marker a scene puts on some of its particles (dye, a probe's sample).
    /// #[derive(Component)]
    /// struct Dyed;
    ///
    /// let mut sim = Simulation::<D2>::builder()
    ///     .kernel(KernelKind::WendlandC2, 0.1)
    ///     .eos(WeaklyCompressible::linear(1.0, 10.0))
    ///     .build()?;
    /// let dx = 0.05;
    /// let left = sim.spawn_fluid(&ecsph::scene::lattice::<D2>([4, 8, 1], dx), dx, |_| DVec2::ZERO);
    /// for e in left {
    ///     sim.world_mut().entity_mut(e).insert(Dyed);
    /// }
    /// let world = sim.world_mut();
    /// assert_eq!(world.query_filtered::<(), With<Dyed>>().iter(world).count(), 32);
    /// # Ok::<(), SphError>(())
    /// ```
    pub fn spawn_fluid(
        &mut self,
        positions: &[D::Vector],
        dx: f64,
        velocity: impl Fn(D::Vector) -> D::Vector,
    ) -> Vec<Entity> {
        let first = self.next_id();
        self.spawn_fluid_from(first, positions, dx, velocity)
    }

    /// [`spawn_fluid`](Self::spawn_fluid) with ids counting from `first_id`: a rank's share
    /// of a scene built per rank ([`share`](Self::share)), whose ids are the indices of the
    /// whole scene's points.
    pub fn spawn_fluid_from(
        &mut self,
        first_id: u64,
        positions: &[D::Vector],
        dx: f64,
        velocity: impl Fn(D::Vector) -> D::Vector,
    ) -> Vec<Entity> {
        let rho0 = self.world.resource::<Eos>().reference_density();
        let mass = rho0 * pow_n::<D>(dx);
        self.world
            .resource_mut::<RunMetadata>()
            .set("particle_spacing", dx);
        self.spawn_each(positions, first_id, |id, r| {
            FluidParticle::<D>::new(id, r, velocity(r), mass, 0.0)
        })
    }

    /// This rank's share of a scene that each rank builds for itself: the whole scene
    /// without [`Ranks`](crate::distributed::Ranks). A scene helper spawns only
    /// [`Share::range`](crate::scene::Share::range) of its points; the first exchange of the
    /// domain decomposition sends each to its owner.
    ///
    /// ```
    /// use ecsph::prelude::*;
    /// use ecsph::scene::{Share, lattice_len, lattice_range};
    /// use ecsph::systems::decomposition::DomainDecomposition;
    ///
    /// // Each of 3 ranks spawns a third of a 12 x 12 lattice; after the first step each holds
    /// // its part of space, the 144 particles in all.
    /// let counts = ThreadRanks::run(3, |comm| {
    ///     let dx = 1.0 / 12.0;
    ///     let mut sim = Simulation::<D2>::builder()
    ///         .domain(Domain::periodic(DVec2::ZERO, DVec2::ONE))
    ///         .kernel(KernelKind::WendlandC2, 2.0 * dx)
    ///         .eos(WeaklyCompressible::linear(1.0, 10.0))
    ///         .add_plugin(DomainDecomposition::new(Ranks::new(comm)))
    ///         .build()?;
    ///     let share = sim.share();
    ///     let range = share.range(lattice_len::<D2>([12, 12, 1]));
    ///     let points = lattice_range::<D2>([12, 12, 1], dx, range.clone());
    ///     assert_eq!(points.len(), 48);
    ///     sim.spawn_fluid_from(range.start as u64, &points, dx, |_| DVec2::ZERO);
    ///     sim.step()?;
    ///     let world = sim.world_mut();
    ///     let mut owned = world.query_filtered::<(), (With<Fluid>, Without<Ghost>)>();
    ///     Ok::<_, SphError>(owned.iter(world).count())
    /// });
    /// let counts: Vec<usize> = counts.into_iter().collect::<SphResult<_>>()?;
    /// assert_eq!(counts.iter().sum::<usize>(), 144);
    /// # Ok::<(), SphError>(())
    /// ```
    pub fn share(&self) -> crate::scene::Share {
        self.ranks().map_or(crate::scene::Share::WHOLE, |r| {
            crate::scene::Share::new(r.rank(), r.size())
        })
    }

    /// The ranks of a distributed run (more than one), for a scene helper's collectives
    /// ([`crate::scene::relax_share`]); `None` on one process.
    pub fn ranks(&self) -> Option<&crate::distributed::Ranks> {
        self.world
            .get_resource::<crate::distributed::Ranks>()
            .filter(|r| r.size() > 1)
    }

    /// Spawns `make(id, r)` for every position, ids counting from `first`, in one batch over
    /// a lazy iterator: its exact length reserves the archetype's table once at its final
    /// size (no amortised doubling of every column) and no bundle is held beyond its row.
    fn spawn_each<B: Bundle<Effect: bevy_ecs::bundle::NoBundleEffect>>(
        &mut self,
        positions: &[D::Vector],
        first: u64,
        make: impl Fn(u64, D::Vector) -> B,
    ) -> Vec<Entity> {
        let batch = (first..).zip(positions).map(|(id, &r)| make(id, r));
        self.world.spawn_batch(batch).collect()
    }

    /// Despawns every fluid particle (ghosts of a distributed run included) and returns how
    /// many there were; walls and resources stay. What a scene does before
    /// [`restart_from`](Self::restart_from) when its builder already spawned the initial state:
    ///
    /// ```
    /// use ecsph::prelude::*;
    ///
    /// let mut sim = Simulation::<D2>::builder()
    ///     .kernel(KernelKind::WendlandC2, 0.1)
    ///     .eos(WeaklyCompressible::linear(1.0, 10.0))
    ///     .build()?;
    /// let dx = 0.05;
    /// sim.spawn_fluid(&ecsph::scene::lattice::<D2>([4, 8, 1], dx), dx, |_| DVec2::ZERO);
    /// assert_eq!(sim.despawn_fluid(), 32);
    /// assert_eq!(sim.particle_count(), 0);
    /// # Ok::<(), SphError>(())
    /// ```
    pub fn despawn_fluid(&mut self) -> usize {
        let fluid: Vec<Entity> = self
            .world
            .query_filtered::<Entity, With<Fluid>>()
            .iter(&self.world)
            .collect();
        for &e in &fluid {
            self.world.despawn(e);
        }
        fluid.len()
    }

    /// Despawns every wall particle (ghosts of a distributed run included) and returns how
    /// many there were: with [`despawn_fluid`](Self::despawn_fluid), what a scene with walls
    /// does before [`restart_from`](Self::restart_from) brings the snapshot's walls.
    pub fn despawn_walls(&mut self) -> usize {
        let walls: Vec<Entity> = self
            .world
            .query_filtered::<Entity, With<Wall>>()
            .iter(&self.world)
            .collect();
        for &e in &walls {
            self.world.despawn(e);
        }
        walls.len()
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
    /// particles already present. The scene needs [`SimulationBuilder::walls`]. Returns the
    /// spawned entities in the order of `positions`.
    pub fn spawn_walls(
        &mut self,
        positions: &[D::Vector],
        dx: f64,
        velocity: impl Fn(D::Vector) -> D::Vector,
    ) -> Vec<Entity> {
        let first = self.next_id();
        self.spawn_walls_from(first, positions, dx, velocity)
    }

    /// [`spawn_walls`](Self::spawn_walls) with ids counting from `first_id`: a rank's share
    /// of the walls of a scene built per rank ([`share`](Self::share)).
    pub fn spawn_walls_from(
        &mut self,
        first_id: u64,
        positions: &[D::Vector],
        dx: f64,
        velocity: impl Fn(D::Vector) -> D::Vector,
    ) -> Vec<Entity> {
        self.spawn_walls_with(first_id, positions, dx, velocity, |_| ())
    }

    /// Wall particles of volume `dx^n` and the rest density, each with `extra(r)`.
    fn spawn_walls_with<B: Bundle<Effect: bevy_ecs::bundle::NoBundleEffect>>(
        &mut self,
        first_id: u64,
        positions: &[D::Vector],
        dx: f64,
        velocity: impl Fn(D::Vector) -> D::Vector,
        extra: impl Fn(D::Vector) -> B,
    ) -> Vec<Entity> {
        let rho0 = self.world.resource::<Eos>().reference_density();
        let volume = pow_n::<D>(dx);
        self.spawn_each(positions, first_id, |id, r| {
            (
                WallParticle::<D>::new(id, r, velocity(r), volume, rho0),
                extra(r),
            )
        })
    }

    /// Spawns wall particles of wall body `body` at `positions` (m; their reference
    /// placement) on a lattice of spacing `dx` (m): they follow the motion of the
    /// [`PrescribedMotion`](crate::systems::walls::motion::PrescribedMotion) plugin of that body.
    pub fn spawn_wall_body(&mut self, positions: &[D::Vector], dx: f64, body: u32) -> Vec<Entity> {
        let first = self.next_id();
        self.spawn_wall_body_from(first, positions, dx, body)
    }

    /// [`spawn_wall_body`](Self::spawn_wall_body) with ids counting from `first_id`: a rank's
    /// share of a wall body of a scene built per rank ([`share`](Self::share)).
    pub fn spawn_wall_body_from(
        &mut self,
        first: u64,
        positions: &[D::Vector],
        dx: f64,
        body: u32,
    ) -> Vec<Entity> {
        let rest = |_| <D::Vector as crate::dim::Vector>::ZERO;
        self.spawn_walls_with(first, positions, dx, rest, |r| {
            crate::components::WallBody::<D> { body, reference: r }
        })
    }

    /// Sets every mass to `rho0 V_i` with `V_i` from the current positions (II.16), so that
    /// summation density starts at `rho0` exactly; removes the lattice offset of
    /// summation density at small `h/dx`.
    pub fn calibrate_masses(&mut self, rho0: f64) -> SphResult<()> {
        // A distributed run: each rank's own particles with the other ranks' around them
        // (the decomposition's first exchange; also what a scene built per rank needs).
        if self.ranks().is_some() {
            self.run_once(systems::decomposition::exchange::<D>)?;
        }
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

    /// Checks the particles ([`systems::checks::validate_particles`]). In a distributed run
    /// every rank gets the same verdict (a rank's share of a scene built per rank may hold a
    /// bad particle, or none at all: only an empty system is an empty scene).
    fn validate_particles(&mut self) -> SphResult<()> {
        let local = systems::checks::validate_particles::<D>(&mut self.world);
        let Some(ranks) = self.ranks().cloned() else {
            return local;
        };
        let empty = matches!(local, Err(SphError::EmptyScene));
        self.agree_across_ranks(if empty { Ok(()) } else { local })?;
        let mut held = [if empty { 0.0 } else { 1.0 }];
        ranks.sum(&mut held)?;
        if held[0] == 0.0 {
            return Err(SphError::EmptyScene);
        }
        Ok(())
    }

    /// Builds the schedule (reporting ambiguities), checks the particles, wraps those placed
    /// outside a periodic box into it, and evaluates the forces of the initial state. Called by the first [`step`](Self::step) if needed.
    pub fn initialize(&mut self) -> SphResult<()> {
        if self.world.resource::<Clock>().ready {
            return Ok(());
        }
        let _span = tracing::debug_span!("initialize").entered();
        self.schedule
            .initialize(&mut self.world)
            .map_err(|e| SphError::Schedule(e.to_string(self.schedule.graph(), &self.world)))?;
        self.validate_particles()?;
        self.wrap_into_periodic_box();
        self.schedule.run(&mut self.world);
        let result = self.take_error();
        self.agree_across_ranks(result)
    }

    /// A distributed run's closing agreement of a step ([`Ranks::end_step`]): this rank's
    /// result, or another rank's failure.
    ///
    /// [`Ranks::end_step`]: crate::distributed::Ranks::end_step
    fn agree_across_ranks(&mut self, result: SphResult<()>) -> SphResult<()> {
        let Some(ranks) = self.ranks().cloned() else {
            return result;
        };
        ranks.end_step(result.as_ref().err())?;
        result
    }

    /// Puts every particle placed outside a periodic box back into it (its periodic image),
    /// as the drift does with every particle that crosses a face: the cell grid and the
    /// minimum-image separations assume positions inside the box.
    fn wrap_into_periodic_box(&mut self) {
        let domain = self.world.resource::<Domain<D>>().clone();
        if !domain.periodic[..D::N].iter().any(|&p| p) {
            return;
        }
        let mut wrapped_count = 0usize;
        for mut r in self
            .world
            .query::<&mut Position<D>>()
            .iter_mut(&mut self.world)
        {
            let wrapped = domain.wrap(r.0);
            if wrapped != r.0 {
                r.0 = wrapped;
                wrapped_count += 1;
            }
        }
        if wrapped_count > 0 {
            tracing::warn!(
                particles = wrapped_count,
                "particles placed outside the periodic box were wrapped into it"
            );
        }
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
        let (step, time, limit_before) = {
            let c = self.world.resource::<Clock>();
            (c.step, c.time, c.limit)
        };
        let span = tracing::debug_span!("step", step, time).entered();
        self.schedule.run(&mut self.world);
        let result = self.take_error();
        let result = self.agree_across_ranks(result);
        match &result {
            Ok(()) => {
                let c = self.world.resource::<Clock>();
                tracing::debug!(dt = c.dt, limit = c.limit.name(), "step done");
                if c.limit != limit_before {
                    tracing::info!(
                        step = c.step,
                        time = c.time,
                        dt = c.dt,
                        "time step now limited by the {} limit (was {})",
                        c.limit.name(),
                        limit_before.name()
                    );
                }
            }
            Err(e) => {
                tracing::error!(error = %e, "step failed");
                drop(span);
                self.record_failure(e);
            }
        }
        result?;
        self.stop_if_requested()
    }

    /// After a completed step: if a [`StopRequest`](crate::stop::StopRequest) is pending,
    /// finishes the output and returns [`SphError::Interrupted`].
    fn stop_if_requested(&mut self) -> SphResult<()> {
        let local = self
            .world
            .get_resource::<crate::stop::StopRequest>()
            .and_then(|s| s.pending());
        // A distributed run stops after the same step on every rank, whichever was asked.
        let ranks = self.ranks().cloned();
        let (reason, on_rank) = match ranks {
            Some(ranks) => match ranks.agree_stop(local) {
                Some((rank, reason)) => (reason, Some((rank, ranks.size()))),
                None => return Ok(()),
            },
            None => match local {
                Some(reason) => (reason, None),
                None => return Ok(()),
            },
        };
        self.finish()?;
        let snapshot = self
            .world
            .get_resource::<ParquetOutput>()
            .and_then(|o| o.last_snapshot_path())
            .map(|p| p.display().to_string());
        let c = self.world.resource::<Clock>();
        let error = SphError::Interrupted {
            reason: match on_rank {
                Some((rank, size)) => format!("{} on rank {rank} of {size}", reason.describe()),
                None => reason.describe(),
            },
            exit_status: reason.exit_status(),
            step: c.step,
            time: c.time,
            snapshot,
        };
        tracing::info!(%error, "run stopped");
        Err(error)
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
        // A distributed run's step changed the particles a rank holds, and the refresh below
        // would wait for the other ranks: the failing state is all this rank leaves.
        let distributed = self.ranks().is_some();
        if !distributed && self.last_good.restore(&mut self.world) {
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
                && self
                    .run_once(systems::eos::equation_of_state::<Eos>)
                    .is_ok();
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
    /// simulation, which must hold no fluid particles yet ([`despawn_fluid`](Self::despawn_fluid)
    /// clears a scene's initial state), and continues from it: stepping on
    /// reproduces the original run bit for bit. A snapshot of a run split over ranks is
    /// the same step's files of every rank (`step-<step>.r*.parquet`), all of whose footers
    /// are checked; a run on one rank reads them whole, a rank of a distributed run reads
    /// the row groups that meet its part of space and keeps the rows in it
    /// ([`read_own_part`](crate::systems::decomposition::read_own_part)), so that a run
    /// on any number of ranks continues it and none holds the whole scene. A scene with the
    /// continuity form of the density continues bit for bit too, unless particles moved after
    /// the last neighbour search of the step written (shifting, a push-out from a wall): its
    /// first step's drift sums over a list rebuilt at the restored positions.
    pub fn restart_from(&mut self, path: impl AsRef<std::path::Path>) -> SphResult<()> {
        use crate::systems::decomposition::{Decomposition, DomainDecomposition, read_own_part};
        let path = path.as_ref();
        // Each rank of a distributed run reads the rows in its part of space, and every rank
        // agrees on the outcome (a damaged file is read by one rank only).
        let config = self
            .world
            .get_resource::<DomainDecomposition>()
            .filter(|c| c.ranks.size() > 1)
            .cloned();
        let (read, info) = match config {
            Some(config) => match read_own_part(&config, D::N, path) {
                Ok((snapshot, info)) => (Ok(snapshot), Some(info)),
                Err(e) => (Err(e), None),
            },
            None => (
                crate::output::restart::read_snapshot_share(path, self.share()),
                None,
            ),
        };
        let read = read.and_then(|snapshot| snapshot.restore::<D>(&mut self.world, path));
        self.agree_across_ranks(read)?;
        // The decomposition starts afresh, on whatever number of ranks this run has: its
        // first exchange cuts space as the read did, on the restored positions (or the first
        // drift's), so that it moves only what that drift carried across a cut.
        if let Some(mut d) = self.world.get_resource_mut::<Decomposition>() {
            *d = Decomposition::default();
            d.restart = info;
        }
        let c = self.world.resource::<Clock>();
        tracing::info!(path = %path.display(), step = c.step, time = c.time, "restarted from a snapshot");
        self.schedule
            .initialize(&mut self.world)
            .map_err(|e| SphError::Schedule(e.to_string(self.schedule.graph(), &self.world)))?;
        self.validate_particles()?;
        // The continuity form's prediction sums, in the drift of the first step, over the
        // neighbour list of the restored positions, which the uninterrupted run had built
        // in the step before: build it here (after the decomposition's first exchange in a
        // distributed run), or the first step would sum over the scene's initial list.
        if matches!(
            self.world.get_resource::<crate::resources::DensityForm>(),
            Some(crate::resources::DensityForm::Continuity { .. })
        ) {
            crate::systems::decomposition::exchange::<D>(&mut self.world);
            let exchanged = self.take_error();
            self.agree_across_ranks(exchanged)?;
            let mut listed = self.run_once(crate::systems::neighbours::find_neighbours::<D>);
            if listed.is_ok()
                && self
                    .world
                    .contains_resource::<crate::systems::decomposition::Halo>()
            {
                listed = self.run_once(crate::systems::decomposition::index_halo);
            }
            self.agree_across_ranks(listed)?;
        }
        Ok(())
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

    /// The latest diagnostics: all zero until [`initialize`](Self::initialize) or the first
    /// step has evaluated them.
    pub fn diagnostics(&self) -> &Diagnostics {
        self.world.resource::<Diagnostics>()
    }

    /// The diagnostics of the recent steps (all of them up to
    /// [`DiagnosticsLog::DEFAULT_CAPACITY`]; see [`DiagnosticsLog`]).
    pub fn diagnostics_log(&self) -> &[Diagnostics] {
        self.world.resource::<DiagnosticsLog>().rows()
    }

    /// The names of the systems in the step schedule, in execution order (after
    /// [`initialize`](Self::initialize)); the schedule's own tracing-span markers around each
    /// set are left out.
    pub fn system_names(&self) -> Vec<String> {
        self.schedule
            .systems()
            .map(|it| {
                it.map(|(_, s)| s.name().to_string())
                    .filter(|n| !crate::schedule::is_span_marker(n))
                    .collect()
            })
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
