//! Spawning and removing particles, and the masses of a new scene.

use super::*;
use crate::components::*;
use crate::dim::{Dim, pow_n};
use crate::error::SphResult;
use crate::output::RunMetadata;
use crate::systems;
use crate::systems::eos::Eos;
use bevy_ecs::prelude::*;

impl<D: Dim> Simulation<D> {
    /// Spawns one fluid particle.
    pub fn spawn(&mut self, particle: FluidParticle<D>) -> Entity {
        self.world.spawn(particle).id()
    }

    /// Spawns fluid particles at `positions` (m) with velocities `velocity(r)` (m/s), ids
    /// counting on from the particles already present, mass `rho0 dx^n` (kg, `rho0` the
    /// EOS reference density) and entropy 0 (the reference entropy of
    /// [`WeaklyCompressible`](crate::systems::eos::WeaklyCompressible) by default; set [`Entropy`]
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

    /// Spawns `make(id, r)` for every position, ids counting from `first`, in one batch over
    /// a lazy iterator: its exact length reserves the archetype's table once at its final
    /// size (no amortised doubling of every column) and no bundle is held beyond its row.
    pub(super) fn spawn_each<B: Bundle<Effect: bevy_ecs::bundle::NoBundleEffect>>(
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
        self.despawn_all::<With<Fluid>>()
    }

    /// Despawns every wall particle (ghosts of a distributed run included) and returns how
    /// many there were: with [`despawn_fluid`](Self::despawn_fluid), what a scene with walls
    /// does before [`restart_from`](Self::restart_from) brings the snapshot's walls.
    pub fn despawn_walls(&mut self) -> usize {
        self.despawn_all::<With<Wall>>()
    }

    fn despawn_all<F: bevy_ecs::query::QueryFilter>(&mut self) -> usize {
        let all: Vec<Entity> = self
            .world
            .query_filtered::<Entity, F>()
            .iter(&self.world)
            .collect();
        for &e in &all {
            self.world.despawn(e);
        }
        all.len()
    }

    /// The next free particle id: one past the largest id of any particle (fluid or wall).
    pub(super) fn next_id(&mut self) -> u64 {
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
    pub(super) fn spawn_walls_with<B: Bundle<Effect: bevy_ecs::bundle::NoBundleEffect>>(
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
        self.run_once(crate::neighbours::find_neighbours::<D>)?;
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
}
