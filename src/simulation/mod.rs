//! The [`Simulation`]: a scene's World and its step schedule, and the run API (spawn, step,
//! finish, restart). Systems enter it through plugins ([`crate::plugin`]) or
//! [`Simulation::add_systems`], and a built-in system can be replaced or removed
//! ([`Simulation::replace_system`], [`Simulation::remove_system`]).

mod spawn;
mod step;

use step::LastGood;

use crate::builder::SimulationBuilder;
use crate::clock::Clock;
use crate::components::*;
use crate::dim::Dim;
use crate::error::{SphError, SphResult};
use crate::output::RunMetadata;
use crate::schedule::{Slot, SphSystems};
use crate::systems::diagnostics::{Diagnostics, DiagnosticsLog};
use bevy_ecs::intern::Interned;
use bevy_ecs::prelude::*;
use bevy_ecs::schedule::{InternedScheduleLabel, ScheduleCleanupPolicy, ScheduleConfigs};
use bevy_ecs::system::ScheduleSystem;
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
    /// What the plugins need redone on a state put back into the World
    /// ([`Simulation::on_refresh`]).
    refreshes: Vec<Refresh<D>>,
    _d: PhantomData<D>,
}

/// When a registered refresh runs ([`Simulation::on_refresh`]).
#[derive(Copy, Clone, Debug, PartialEq, Eq, Hash)]
pub enum RefreshAfter {
    /// A failed step put the last good state back (a run with output, on one process), before
    /// that state is written as the snapshot to restart from: what the state does not hold
    /// and the snapshot shows (the neighbour list, the volumes, the pressures) is computed
    /// from it again.
    FailedStep,
    /// A snapshot was read ([`Simulation::restart_from`]): what the first step reads before
    /// it computes it (the continuity form's prediction reads the last step's neighbour list).
    Restart,
}

/// A plugin's refresh: what to run, after what, and where in the step it belongs.
struct Refresh<D: Dim> {
    after: RefreshAfter,
    set: SphSystems,
    name: &'static str,
    run: fn(&mut Simulation<D>) -> SphResult<()>,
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

impl<D: Dim> std::fmt::Debug for Simulation<D> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Simulation")
            .field("name", &self.name)
            .field("dim", &D::NAME)
            .finish_non_exhaustive()
    }
}

impl<D: Dim> Simulation<D> {
    /// Registers `run` to be done after `after` (a plugin's build does this for the state
    /// its systems derive: the density plugins their volumes, the equation of state its
    /// pressures). Refreshes run in the order of their `set` in the step, then of
    /// registration; `name` is for the error a failing one returns.
    pub fn on_refresh(
        &mut self,
        after: RefreshAfter,
        set: SphSystems,
        name: &'static str,
        run: fn(&mut Simulation<D>) -> SphResult<()>,
    ) -> &mut Self {
        self.refreshes.push(Refresh {
            after,
            set,
            name,
            run,
        });
        self
    }

    /// Runs the refreshes registered for `after`, in step order; the first error stops them.
    pub(crate) fn refresh(&mut self, after: RefreshAfter) -> SphResult<()> {
        let mut todo: Vec<(
            usize,
            SphSystems,
            &'static str,
            fn(&mut Self) -> SphResult<()>,
        )> = self
            .refreshes
            .iter()
            .enumerate()
            .filter(|(_, r)| r.after == after)
            .map(|(k, r)| (k, r.set, r.name, r.run))
            .collect();
        todo.sort_by_key(|&(k, set, ..)| (SphSystems::ALL.iter().position(|&s| s == set), k));
        for (_, _, name, run) in todo {
            run(self).map_err(|e| match e {
                SphError::System(m) => SphError::System(format!("refresh `{name}`: {m}")),
                e => e,
            })?;
        }
        Ok(())
    }

    /// The names of the refreshes registered for `after`, in the order they run.
    pub fn refresh_names(&self, after: RefreshAfter) -> Vec<&'static str> {
        let mut v: Vec<(Option<usize>, usize, &'static str)> = self
            .refreshes
            .iter()
            .enumerate()
            .filter(|(_, r)| r.after == after)
            .map(|(k, r)| (SphSystems::ALL.iter().position(|&s| s == r.set), k, r.name))
            .collect();
        v.sort();
        v.into_iter().map(|(.., n)| n).collect()
    }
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
            refreshes: Vec::new(),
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

    /// The clock.
    pub fn clock(&self) -> &Clock {
        self.world.resource::<Clock>()
    }

    /// The latest diagnostics: all zero until [`initialize`](Self::initialize) or the first
    /// step has evaluated them.
    pub fn diagnostics(&self) -> &Diagnostics {
        self.world.resource::<Diagnostics>()
    }

    /// The latest value of the plugins' diagnostics column `name` (over every rank; see
    /// [`DiagnosticsColumns`](crate::systems::diagnostics::DiagnosticsColumns)), `None` if
    /// no plugin registered it.
    pub fn diagnostics_column(&self, name: &str) -> Option<f64> {
        let k = self.diagnostics_column_index(name)?;
        Some(self.diagnostics().columns.get(k).copied().unwrap_or(0.0))
    }

    /// The slot of the plugins' diagnostics column `name` in every row's
    /// [`Diagnostics::columns`], `None` if no plugin registered it.
    pub fn diagnostics_column_index(&self, name: &str) -> Option<usize> {
        self.world
            .get_resource::<crate::systems::diagnostics::DiagnosticsColumns>()?
            .columns()
            .iter()
            .position(|c| c.name == name)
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
