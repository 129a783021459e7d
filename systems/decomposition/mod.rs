//! Domain decomposition of a distributed run ([`crate::distributed`]): each rank owns the
//! fluid particles of one part of space ([`partition`]: recursive coordinate bisection by
//! default, or slabs), and holds ghost copies of the other ranks' particles within one kernel
//! support of its own ([`halo`]).
//!
//! # Each rank holds only its part
//! A scene is built either whole on every rank, or per rank: each rank spawns only its
//! [`Share`](crate::scene::Share) of the scene's points
//! ([`Simulation::share`](crate::simulation::Simulation::share), the Taylor-Green starts,
//! whose packing runs spread over the ranks too: [`relax_share`](crate::scene::relax_share)),
//! and a restart reads only the row groups that meet its part of space and keeps their rows
//! in it ([`read_own_part`]). The first
//! exchange tells the two apart (every rank holding the same ids, or shares, which must not
//! overlap), for the fluid and for the walls separately, cuts space at the quantiles of the
//! fluid particles, found collectively without gathering them ([`Partition::distributed`]),
//! and sends every particle, fluid or wall, to the owner of its part. A
//! [`DomainDecomposition::memory_budget`] refuses, before the particles are spawned, a
//! scene that would not fit a rank ([`budget`]). A rank's neighbour search stores only the
//! cells around its particles and ghosts, in the whole system's cell lattice
//! ([`NeighbourList::cells`](crate::neighbours::NeighbourList::cells)).
//!
//! Each step, after the drift and before the neighbour search, [`exchange`]:
//! 1. re-cuts the parts when the particle counts differ by more than
//!    [`DomainDecomposition::rebalance_above`] (at the count quantiles of all positions, by
//!    histograms summed over the ranks);
//! 2. moves every owned particle that has left its part to its new owner: a fluid particle
//!    with its integrator state, [`ParticleState`](crate::state::ParticleState), its
//!    half-step state [`HalfStep`](crate::components::HalfStep), id, mass, volume and the
//!    [`Carried`] components the plugin names; a wall particle (one of a moving wall, or of
//!    a part re-cut) with its [`WallParticle`](crate::components::WallParticle) fields, its
//!    surface velocity, wall body and acceleration where it has them, and the same carried
//!    components;
//! 3. sends every owned fluid particle within the halo width of one of another rank's fluid
//!    or wall particles (through the periodic faces) to that rank, and every owned wall
//!    particle within the halo width of one of another rank's fluid particles, where each
//!    overwrites the fields of a ghost entity kept from the last step (ghosts are spawned or
//!    despawned only when their number changes). The candidates are the particles within the
//!    width of the box around the other rank's; the ranks swap the candidates' positions and
//!    each keeps those within the width of one of the other's (`DomainDecomposition::trim_halo`;
//!    a halo measured from the box takes a layer of particles the other rank's never come
//!    within one support of: along a cut, its particles lie up to half a spacing inside the
//!    box's face).
//!
//! The exchange sits after the drift because the drift's own pair sums (the continuity
//! form's prediction) use the previous step's neighbour list, whose ghosts the previous step's
//! refreshes left equal to their owners; from the exchange on, every pair sum uses this
//! step's list.
//!
//! # One support deep
//! A ghost gets no neighbour list of its own, so a halo one support `R` deep holds every
//! neighbour of every owned particle, and nothing else is computed on it: the values a later
//! pair sum reads of a neighbour are refreshed on the ghosts from their owners: the density
//! and volume right after the density system (in the Density set), the force and entropy
//! rate before the kick (so that the ghosts' kick and next drift are their owners'), and the
//! position and velocity after the shifting (these two [`HaloRefresh`] sets, by this plugin);
//! the walls' extrapolated pressure and no-slip velocity after the walls plugin computes
//! them on the walls each rank owns ([`refresh_wall_ghosts`]; the fluid within one support
//! of an owned wall is in the halo, since the halo is measured from the box around the
//! rank's walls too); per-particle arrays of a method (the fourth-moment coefficients, the
//! kernel-gradient correction, the density diffusion's gradients) are refreshed by the
//! system that computes them ([`Halo::refresh`]). A scene whose step chains pair sums
//! without a refresh between them declares a deeper halo ([`require_halo_supports`]).
//!
//! A migrating particle is respawned on its new rank with the built-in fluid or wall bundle,
//! and a ghost carries that bundle plus [`Ghost`](crate::components::Ghost). A component a user
//! added to particles (a tracer, a tag) travels with them, onto ghosts too, when it
//! implements [`Carried`] and the plugin names it ([`DomainDecomposition::carry`]); any other
//! component stays behind with the old entity, which is despawned.

pub mod budget;
mod exchange;
pub mod halo;
pub mod partition;
pub(crate) mod points;
mod reach;
pub mod restart;
mod wire;

pub use budget::MemoryBudget;
pub use exchange::exchange;
pub use halo::{
    Carried, Halo, HaloDepth, HaloRefresh, HaloValue, index_halo, refresh_ghosts,
    refresh_wall_ghosts, require_halo_supports,
};
pub use partition::{Partition, Partitioning};
pub use restart::{RestartRead, read_own_part};

use crate::components::{Density, EntropyRate, Force, Position, Velocity, Volume};
use crate::dim::Dim;
use crate::distributed::Ranks;
use crate::error::{SphError, SphResult};
use crate::output::RunMetadata;
use crate::plugin::{Family, PairLists, Scene, SphPlugin};
use crate::schedule::SphSystems;
use crate::schedule::healthy;
use crate::simulation::Simulation;
use bevy_ecs::prelude::*;
use std::any::type_name;

/// One registered [`Carried`] component: its wire width and how to copy it out of and into
/// an entity.
#[derive(Clone, Copy, Debug)]
struct Carrier {
    name: &'static str,
    values: usize,
    encode: fn(&World, Entity, &mut Vec<f64>),
    /// Inserts the component into every entity whose wire row (of `rows`, `width` values
    /// each) flags it present at `at`, and removes it from the others (a ghost entity
    /// reused for another particle): one batch per component.
    place: fn(&mut World, &[Entity], &[f64], usize, usize),
    /// The component's id in a World.
    id: fn(&mut World) -> bevy_ecs::component::ComponentId,
}

/// Wire form of a carried component: a presence flag (1 or 0), then its values (`NaN` when
/// absent), so that a particle without it arrives without it.
fn encode_carried<C: Carried>(world: &World, e: Entity, out: &mut Vec<f64>) {
    match world.get::<C>(e) {
        Some(c) => {
            out.push(1.0);
            let at = out.len();
            c.write(out);
            debug_assert_eq!(
                out.len() - at,
                C::VALUES,
                "Carried::write of {}",
                type_name::<C>()
            );
            // A wrong `VALUES` would shift every later value: keep the width.
            out.resize(at + C::VALUES, f64::NAN);
        }
        None => {
            out.push(0.0);
            out.extend(std::iter::repeat_n(f64::NAN, C::VALUES));
        }
    }
}

fn place_carried<C: Carried>(
    world: &mut World,
    entities: &[Entity],
    rows: &[f64],
    width: usize,
    at: usize,
) {
    let mut absent = Vec::new();
    let batch: Vec<(Entity, C)> = entities
        .iter()
        .zip(rows.chunks_exact(width))
        .filter_map(|(&e, row)| {
            if row[at] == 1.0 {
                Some((e, C::read(&row[at + 1..at + 1 + C::VALUES])))
            } else {
                absent.push(e);
                None
            }
        })
        .collect();
    world.insert_batch(batch);
    for e in absent {
        if let Ok(mut e) = world.get_entity_mut(e) {
            e.remove::<C>();
        }
    }
}

/// The [`Carrier`] of `C`.
fn carrier<C: Carried>() -> Carrier {
    Carrier {
        name: type_name::<C>(),
        values: C::VALUES,
        encode: encode_carried::<C>,
        place: place_carried::<C>,
        id: |w| w.register_component::<C>(),
    }
}

/// Wire values per particle of the carried components.
fn wire_width(carried: &[Carrier]) -> usize {
    carried.iter().map(|c| 1 + c.values).sum()
}

/// The domain decomposition plugin: the run's [`Ranks`], the [`Decomposition`] and [`Halo`]
/// state, the [`exchange`] system in [`SphSystems::Exchange`] and the built-in stages' halo
/// refreshes. With one rank it adds nothing that acts.
///
/// Every rank builds the same scene (the same particles, ids and walls), or its share of
/// the fluid and of the walls; the first exchange leaves on each rank the particles of its
/// part.
///
/// ```
/// use ecsph::prelude::*;
/// use ecsph::systems::decomposition::{DomainDecomposition, Partitioning};
///
/// // Two ranks as threads of this process; under `mpirun`, `MpiRanks` (feature `mpi`).
/// let states = ThreadRanks::run(2, |comm| {
///     let d = DomainDecomposition::new(Ranks::new(comm)).partitioning(Partitioning::Bisection);
///     assert_eq!(d.partitioning, Partitioning::Bisection);
///     d.halo_supports
/// });
/// assert_eq!(states, [1.0, 1.0]);
/// ```
#[derive(Resource, Clone, Debug)]
pub struct DomainDecomposition {
    /// The ranks of the run.
    pub ranks: Ranks,
    /// How space is divided (default: recursive coordinate bisection).
    pub partitioning: Partitioning,
    /// The least halo depth in kernel support radii (default 1); the run uses the larger of
    /// this and what the scene's systems declare ([`HaloDepth`]).
    pub halo_supports: f64,
    /// Re-cut when the largest rank holds more than `1 + rebalance_above` times the mean
    /// count. Default 0.1.
    pub rebalance_above: f64,
    /// The most memory a rank may hold (`None`: no limit), checked by
    /// [`Simulation::check_memory_budget`] before a scene spawns its particles.
    pub budget: Option<MemoryBudget>,
    /// Whether a rank holds as ghosts only the other ranks' particles within the halo width
    /// of one of its own (default), rather than all those within it of the box around them
    /// (57% of the owned particles against 65% on the 3D Taylor-Green vortex in 32^3 cubes,
    /// for 8 bytes per coordinate of a candidate in one more all-to-all). The same bits
    /// either way.
    pub trim_halo: bool,
    /// The user components that travel with their particles ([`carry`](Self::carry)).
    carried: Vec<Carrier>,
}

impl DomainDecomposition {
    /// Recursive coordinate bisection over `ranks` with the defaults.
    pub fn new(ranks: Ranks) -> Self {
        Self {
            ranks,
            partitioning: Partitioning::default(),
            halo_supports: 1.0,
            rebalance_above: 0.1,
            budget: None,
            trim_halo: true,
            carried: Vec::new(),
        }
    }

    /// Moves the particle component `C` with its particle to a new rank and copies it onto
    /// the particle's ghosts (which a user's pair system may read as neighbours). Naming a
    /// component twice carries it once.
    pub fn carry<C: Carried>(mut self) -> Self {
        let name = type_name::<C>();
        if !self.carried.iter().any(|c| c.name == name) {
            self.carried.push(carrier::<C>());
        }
        self
    }

    /// The type names of the carried components, in registration order.
    pub fn carried(&self) -> impl Iterator<Item = &'static str> + '_ {
        self.carried.iter().map(|c| c.name)
    }

    /// How space is divided.
    pub fn partitioning(mut self, how: Partitioning) -> Self {
        self.partitioning = how;
        self
    }

    /// Slabs along `axis` (0 = x).
    pub fn axis(self, axis: usize) -> Self {
        self.partitioning(Partitioning::Slabs(Some(axis)))
    }

    /// A halo at least `supports` kernel support radii deep.
    pub fn halo_supports(mut self, supports: f64) -> Self {
        self.halo_supports = supports;
        self
    }

    /// Ghosts of the other ranks' particles within the halo width of one of this rank's
    /// (`true`, the default) or of the box around them (`false`: no trimming exchange).
    pub fn trim_halo(mut self, trim: bool) -> Self {
        self.trim_halo = trim;
        self
    }

    /// At most `bytes` (resident memory) per rank: a scene whose estimate exceeds it is
    /// refused before its particles are allocated ([`SphError::MemoryBudget`], naming the
    /// fewest ranks it needs). The estimate's bytes per particle are
    /// [`MemoryBudget::DEFAULT_BYTES_PER_PARTICLE`] unless [`MemoryBudget`] is set whole.
    pub fn memory_budget(mut self, bytes: u64) -> Self {
        self.budget = Some(MemoryBudget {
            bytes_per_rank: bytes,
            bytes_per_particle: None,
        });
        self
    }

    /// The budget with its own bytes per particle.
    pub fn with_budget(mut self, budget: MemoryBudget) -> Self {
        self.budget = Some(budget);
        self
    }

    /// The imbalance above which the parts are re-cut.
    pub fn rebalance_above(mut self, fraction: f64) -> Self {
        self.rebalance_above = fraction;
        self
    }
}

/// The sets of a step after which the plugin refreshes ghosts, each with the set that
/// follows it.
const REFRESH_POINTS: [(SphSystems, SphSystems); 3] = [
    (SphSystems::Neighbours, SphSystems::Density),
    (SphSystems::Entropy, SphSystems::Kick),
    (SphSystems::Shifting, SphSystems::Timestep),
];

impl<D: Dim> SphPlugin<D> for DomainDecomposition {
    fn name(&self) -> &'static str {
        "domain_decomposition"
    }
    fn pair_lists(&self, _scene: &Scene<'_, D>) -> PairLists {
        PairLists::FULL_EXACT.because("the halo is one support deep")
    }
    fn family(&self) -> Option<Family> {
        Some(Family::of::<DecompositionFamily>())
    }
    fn validate(&self, _scene: &Scene<'_, D>) -> SphResult<()> {
        if let Partitioning::Slabs(Some(a)) = self.partitioning
            && a >= D::N
        {
            return Err(SphError::InvalidParameter {
                name: "DomainDecomposition::partitioning",
                value: a as f64,
                reason: "slabs must be cut along an axis of the scene's dimension",
            });
        }
        for (name, v) in [
            ("DomainDecomposition::halo_supports", self.halo_supports),
            ("DomainDecomposition::rebalance_above", self.rebalance_above),
        ] {
            crate::error::require_non_negative(name, v)?;
        }
        Ok(())
    }
    fn describe(&self, m: &mut RunMetadata) {
        m.set("ranks", self.ranks.size());
        let how = match self.partitioning {
            Partitioning::Bisection => "recursive coordinate bisection".to_string(),
            Partitioning::Slabs(a) => format!(
                "slabs along axis {}",
                a.map_or("auto".to_string(), |a| a.to_string())
            ),
        };
        m.set(
            "decomposition",
            format!(
                "{how}, halo at least {} supports, rebalance above {}",
                self.halo_supports, self.rebalance_above
            ),
        );
        if let Some(b) = self.budget {
            m.set("memory_budget_bytes_per_rank", b.bytes_per_rank);
        }
        if !self.carried.is_empty() {
            m.set(
                "decomposition_carried",
                self.carried().collect::<Vec<_>>().join(", "),
            );
        }
    }
    fn build(&self, sim: &mut Simulation<D>) -> SphResult<()> {
        let world = sim.world_mut();
        if world.contains_resource::<crate::output::ParquetOutput>() {
            return Err(SphError::Schedule(
                "the DomainDecomposition plugin must come before the output (.output(..)): \
                 the output's file names carry the rank"
                    .into(),
            ));
        }
        world.insert_resource(self.ranks.clone());
        world.insert_resource(self.clone());
        world.insert_resource(Decomposition::default());
        world.insert_resource(Halo::new(self.ranks.clone()));
        if !world.contains_resource::<HaloDepth>() {
            world.insert_resource(HaloDepth::default());
        }
        sim.add_system(SphSystems::Exchange, exchange::<D>);
        let schedule = sim.schedule_mut();
        for (set, next) in REFRESH_POINTS {
            schedule.configure_sets(HaloRefresh(set).after(set).before(next).run_if(healthy));
        }
        schedule.add_systems(index_halo.in_set(HaloRefresh(SphSystems::Neighbours)));
        schedule.add_systems(
            (refresh_ghosts::<Force<D>>, refresh_ghosts::<EntropyRate>)
                .chain()
                .in_set(HaloRefresh(SphSystems::Entropy)),
        );
        schedule.add_systems(
            (refresh_ghosts::<Position<D>>, refresh_ghosts::<Velocity<D>>)
                .chain()
                .in_set(HaloRefresh(SphSystems::Shifting)),
        );
        Ok(())
    }
    /// After every plugin's build: the density and volume refreshed on the ghosts in a slot
    /// of the Density set after the density plugin's system, so that every later system of
    /// the step, a user's in the Density set too, reads its neighbours' complete values.
    fn finish(&self, sim: &mut Simulation<D>) -> SphResult<()> {
        sim.add_systems(
            SphSystems::Density,
            (refresh_ghosts::<Density>, refresh_ghosts::<Volume>),
        );
        Ok(())
    }
}

/// The decomposition's state and what the last exchange did (a resource).
#[derive(Resource, Clone, Debug, Default)]
pub struct Decomposition {
    /// The parts of space the ranks own.
    pub partition: Partition,
    /// Halo width (m).
    pub halo: f64,
    /// Fluid particles this rank owns after the last exchange.
    pub owned: usize,
    /// Wall particles it owns.
    pub walls: usize,
    /// Fluid ghosts it holds.
    pub ghosts: usize,
    /// Wall ghosts it holds.
    pub wall_ghosts: usize,
    /// Fluid ghost entities it spawned in the last exchange (their number grew), and
    /// despawned.
    pub ghosts_spawned: usize,
    /// See [`ghosts_spawned`](Self::ghosts_spawned).
    pub ghosts_despawned: usize,
    /// Particles (fluid and walls) it sent to a new owner in the last exchange.
    pub migrated: usize,
    /// Particles (fluid and walls) it sent to a new owner so far.
    pub migrated_total: usize,
    /// Of those, wall particles.
    pub walls_migrated_total: usize,
    /// Bytes it sent in the last exchange (migration and halo).
    pub bytes_sent: usize,
    /// Bytes it sent in the halo refreshes of the step before the last exchange, and how many
    /// refreshes there were.
    pub refresh_bytes: usize,
    /// See [`refresh_bytes`](Self::refresh_bytes).
    pub refreshes: usize,
    /// `max / mean - 1` of the owned counts at the last exchange.
    pub imbalance: f64,
    /// Re-cuts so far.
    pub rebalances: u64,
    /// Exchanges so far.
    pub exchanges: u64,
    /// Wall time spent in the exchange so far (s).
    pub seconds: f64,
    /// What this rank read of the snapshot the run restarted from (`None`: it did not).
    pub restart: Option<RestartRead>,
    started: bool,
}

impl Decomposition {
    /// Whether the first exchange has run: from then on this rank's World holds its part and
    /// halo, not the whole system.
    pub fn started(&self) -> bool {
        self.started
    }

    /// The rank owning the point `x` (m; the first `n` coordinates count).
    pub fn owner(&self, x: [f64; 3]) -> usize {
        self.partition.owner(x)
    }
}

/// The domain-decomposition family (a scene holds at most one plugin of it): the marker of
/// [`Family::of`](crate::plugin::Family::of).
pub enum DecompositionFamily {}
