//! Domain decomposition of a distributed run ([`crate::distributed`]): slabs along one axis,
//! balanced by particle count, with a halo of ghost particles exchanged at the start of every
//! step.
//!
//! Rank `r` owns the fluid particles with `c_(r-1) <= x_a < c_r` along the decomposition axis
//! `a` (`c_(-1)`, `c_(size-1)` the domain's faces, or unbounded). Each step, after the drift
//! and before the neighbour search, [`exchange`]:
//! 1. drops last step's ghosts;
//! 2. re-balances when the particle counts differ by more than
//!    [`SlabDecomposition::rebalance_above`] (cuts at the count quantiles of all positions);
//! 3. moves every owned particle that has left the slab to its new owner (its integrator
//!    state, [`ParticleState`], its half-step state [`HalfStep`], id, mass and the
//!    [`Carried`] components the plugin names);
//! 4. sends a ghost copy of every owned particle within the halo width of another rank's
//!    slab (distance along the axis, through the periodic face when the axis is periodic).
//!
//! The exchange sits after the drift because the drift's own pair sums (the continuity
//! form's prediction) use the previous step's neighbour list, which the previous step's ghosts
//! complete; from the exchange on, every pair sum uses this step's list.
//!
//! The halo width is `halo_supports R`, `R` the kernel support radius. The rest of a step
//! chains neighbour sums up to 4 deep for an owned particle: density (1), the walls'
//! extrapolated pressure and the fourth-moment coefficients (2), pressure and dissipative
//! forces and the entropy rate (3), shifting with the kicked velocities (4). Ghosts nearer the
//! halo's outer edge than that see incomplete neighbourhoods, and their values never reach an
//! owned particle within the step. A scene with a deeper chain (a user's pair system reading
//! the result of another) sets a larger `halo_supports`.
//!
//! Wall particles are not decomposed: every rank holds all of them (a scene builds the same
//! walls on every rank), and computes their extrapolated values itself.
//!
//! A migrating particle is respawned on its new rank with the built-in fluid bundle, and a
//! ghost is that bundle plus [`Ghost`]. A component a user added to particles (a tracer, a
//! tag) travels with them, onto ghosts too, when it implements [`Carried`] and the plugin
//! names it ([`SlabDecomposition::carry`]); any other component stays behind with the old
//! entity, which is despawned.

use crate::components::{Fluid, FluidParticle, Ghost, HalfStep, Mass, ParticleId, Position};
use crate::dim::{Dim, Vector};
use crate::distributed::{Ranks, from_bytes, to_bytes};
use crate::error::{SphError, SphResult};
use crate::kernel::SmoothingKernel;
use crate::output::RunMetadata;
use crate::plugin::{Scene, SphPlugin};
use crate::resources::{Domain, RunStatus};
use crate::schedule::SphSystems;
use crate::simulation::Simulation;
use crate::state::{ParticleState, StateQuery};
use bevy_ecs::prelude::*;
use std::any::type_name;
use std::time::Instant;

/// A particle component that a distributed run moves with its particle to another rank and
/// copies onto the particle's ghosts, as `VALUES` numbers (register it with
/// [`SlabDecomposition::carry`]).
///
/// ```
/// use ecsph::prelude::*;
/// use ecsph::systems::decomposition::Carried;
///
/// /// A passive tracer concentration (kg/kg).
/// #[derive(Component, Clone, Copy, Debug, PartialEq)]
/// struct Tracer(f64);
///
/// impl Carried for Tracer {
///     const VALUES: usize = 1;
///     fn write(&self, out: &mut Vec<f64>) {
///         out.push(self.0);
///     }
///     fn read(values: &[f64]) -> Self {
///         Tracer(values[0])
///     }
/// }
/// ```
pub trait Carried: Component + Sized {
    /// How many `f64` values [`write`](Self::write) pushes.
    const VALUES: usize;
    /// Pushes exactly [`VALUES`](Self::VALUES) values (an integer travels as its `f64`
    /// value or as `f64::from_bits`, which keeps all 64 bits).
    fn write(&self, out: &mut Vec<f64>);
    /// The component from the [`VALUES`](Self::VALUES) values `write` pushed.
    fn read(values: &[f64]) -> Self;
}

/// One registered [`Carried`] component: its wire width and how to copy it out of and into
/// an entity.
#[derive(Clone, Copy, Debug)]
struct Carrier {
    name: &'static str,
    values: usize,
    encode: fn(&World, Entity, &mut Vec<f64>),
    /// Inserts the component into every entity whose wire row (of `rows`, `width` values
    /// each) flags it present at `at`: one batch per component.
    insert: fn(&mut World, &[Entity], &[f64], usize, usize),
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

fn insert_carried<C: Carried>(
    world: &mut World,
    entities: &[Entity],
    rows: &[f64],
    width: usize,
    at: usize,
) {
    let batch: Vec<(Entity, C)> = entities
        .iter()
        .zip(rows.chunks_exact(width))
        .filter(|(_, row)| row[at] == 1.0)
        .map(|(&e, row)| (e, C::read(&row[at + 1..at + 1 + C::VALUES])))
        .collect();
    world.insert_batch(batch);
}

/// The slab decomposition plugin: the run's [`Ranks`], the [`Decomposition`] state and the
/// [`exchange`] system in [`SphSystems::Exchange`]. With one rank it adds nothing that acts.
///
/// Every rank builds the same scene (the same particles, ids and walls); the first exchange
/// keeps on each rank the particles of its slab.
#[derive(Resource, Clone, Debug)]
pub struct SlabDecomposition {
    /// The ranks of the run.
    pub ranks: Ranks,
    /// Axis of the slabs (0 = x); `None`: the longest extent of the initial fluid.
    pub axis: Option<usize>,
    /// Halo depth in kernel support radii: how many neighbour sums one step chains (see the
    /// [module docs](self)). Default 4.
    pub halo_supports: f64,
    /// Re-balance when the largest rank holds more than `1 + rebalance_above` times the mean
    /// count. Default 0.1.
    pub rebalance_above: f64,
    /// The user components that travel with their particles ([`carry`](Self::carry)).
    carried: Vec<Carrier>,
}

impl SlabDecomposition {
    /// Slabs over `ranks` with the defaults.
    pub fn new(ranks: Ranks) -> Self {
        Self {
            ranks,
            axis: None,
            halo_supports: 4.0,
            rebalance_above: 0.1,
            carried: Vec::new(),
        }
    }

    /// Moves the particle component `C` with its particle to a new rank and copies it onto
    /// the particle's ghosts (which a user's pair system may read as neighbours). Naming a
    /// component twice carries it once.
    pub fn carry<C: Carried>(mut self) -> Self {
        let name = type_name::<C>();
        if !self.carried.iter().any(|c| c.name == name) {
            self.carried.push(Carrier {
                name,
                values: C::VALUES,
                encode: encode_carried::<C>,
                insert: insert_carried::<C>,
            });
        }
        self
    }

    /// The type names of the carried components, in registration order.
    pub fn carried(&self) -> impl Iterator<Item = &'static str> + '_ {
        self.carried.iter().map(|c| c.name)
    }

    /// Slabs along `axis` (0 = x).
    pub fn axis(mut self, axis: usize) -> Self {
        self.axis = Some(axis);
        self
    }

    /// A halo `supports` kernel support radii deep.
    pub fn halo_supports(mut self, supports: f64) -> Self {
        self.halo_supports = supports;
        self
    }

    /// The imbalance above which the slabs are re-cut.
    pub fn rebalance_above(mut self, fraction: f64) -> Self {
        self.rebalance_above = fraction;
        self
    }
}

impl<D: Dim> SphPlugin<D> for SlabDecomposition {
    fn name(&self) -> &'static str {
        "slab_decomposition"
    }
    fn family(&self) -> Option<&'static str> {
        Some("decomposition")
    }
    fn validate(&self, _scene: &Scene<'_, D>) -> SphResult<()> {
        if let Some(a) = self.axis
            && a >= D::N
        {
            return Err(SphError::InvalidParameter {
                name: "SlabDecomposition::axis",
                value: a as f64,
                reason: "must be an axis of the scene's dimension",
            });
        }
        for (name, v) in [
            ("SlabDecomposition::halo_supports", self.halo_supports),
            ("SlabDecomposition::rebalance_above", self.rebalance_above),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(SphError::InvalidParameter {
                    name,
                    value: v,
                    reason: "must be finite and non-negative",
                });
            }
        }
        Ok(())
    }
    fn describe(&self, m: &mut RunMetadata) {
        m.set("ranks", self.ranks.size());
        m.set(
            "decomposition",
            format!(
                "slabs (axis {}, halo {} supports, rebalance above {})",
                self.axis.map_or("auto".to_string(), |a| a.to_string()),
                self.halo_supports,
                self.rebalance_above
            ),
        );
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
                "the SlabDecomposition plugin must come before the output (.output(..)): the \
                 output's file names carry the rank"
                    .into(),
            ));
        }
        world.insert_resource(self.ranks.clone());
        world.insert_resource(self.clone());
        world.insert_resource(Decomposition::default());
        sim.add_system(SphSystems::Exchange, exchange::<D>);
        Ok(())
    }
}

/// The decomposition's state and what the last exchange did (a resource).
#[derive(Resource, Clone, Debug, Default)]
pub struct Decomposition {
    /// Axis of the slabs.
    pub axis: usize,
    /// The `size - 1` interior cuts (m), increasing: rank `r` owns `[cuts[r-1], cuts[r])`.
    pub cuts: Vec<f64>,
    /// Halo width (m).
    pub halo: f64,
    /// Fluid particles this rank owns after the last exchange.
    pub owned: usize,
    /// Ghosts it received.
    pub ghosts: usize,
    /// Particles it sent to a new owner in the last exchange.
    pub migrated: usize,
    /// Particles it sent to a new owner so far.
    pub migrated_total: usize,
    /// Bytes it sent in the last exchange (migration and halo).
    pub bytes_sent: usize,
    /// `max / mean - 1` of the owned counts at the last exchange.
    pub imbalance: f64,
    /// Re-balances so far.
    pub rebalances: u64,
    /// Exchanges so far.
    pub exchanges: u64,
    /// Wall time spent in the exchange so far (s).
    pub seconds: f64,
    started: bool,
}

impl Decomposition {
    /// Whether the first exchange has run: from then on this rank's World holds its slab and
    /// halo, not the whole system.
    pub fn started(&self) -> bool {
        self.started
    }

    /// The rank owning axis coordinate `x`.
    pub fn owner(&self, x: f64) -> usize {
        self.cuts.partition_point(|&c| c <= x)
    }
}

/// What travels of a particle.
struct Wire<D: Dim> {
    id: u64,
    mass: f64,
    state: ParticleState<D>,
    half: HalfStep<D>,
}

/// One particle on the wire: id (its bits), mass, the [`ParticleState`] values, then the
/// half-step velocity and entropy.
fn encode<D: Dim>(p: &Wire<D>, out: &mut Vec<f64>) {
    out.push(f64::from_bits(p.id));
    out.push(p.mass);
    p.state.push_values(out);
    out.extend((0..D::N).map(|k| p.half.velocity.get(k)));
    out.push(p.half.entropy);
}

/// The particles in `bytes` into `out`, and their carried components' wire values
/// (`width` per particle, see [`encode_carried`]) into `extras`.
fn decode<D: Dim>(
    bytes: &[u8],
    width: usize,
    out: &mut Vec<FluidParticle<D>>,
    extras: &mut Vec<f64>,
) {
    let base = 2 + ParticleState::<D>::value_count() + D::N + 1;
    let values: Vec<f64> = from_bytes(bytes).collect();
    for chunk in values.chunks_exact(base + width) {
        let mut it = chunk[..base].iter().copied();
        let id = it.next().unwrap_or_default().to_bits();
        let mass = it.next().unwrap_or_default();
        let state = ParticleState::<D>::from_values(&mut it);
        let mut p = FluidParticle::<D>::new(id, state.position, state.velocity, mass, 0.0);
        state.write_bundle(&mut p);
        for k in 0..D::N {
            p.half_step.velocity.set(k, it.next().unwrap_or(f64::NAN));
        }
        p.half_step.entropy = it.next().unwrap_or(f64::NAN);
        out.push(p);
        extras.extend_from_slice(&chunk[base..]);
    }
}

/// Spawns the particles that arrived (as ghosts when `ghost`) with their carried components.
fn spawn_arrived<D: Dim>(
    world: &mut World,
    arrived: Vec<FluidParticle<D>>,
    extras: &[f64],
    carried: &[Carrier],
    ghost: bool,
) {
    let entities: Vec<Entity> = if ghost {
        world
            .spawn_batch(arrived.into_iter().map(|p| (p, Ghost)))
            .collect()
    } else {
        world.spawn_batch(arrived).collect()
    };
    if carried.is_empty() {
        return;
    }
    let width = wire_width(carried);
    let mut at = 0;
    for c in carried {
        (c.insert)(world, &entities, extras, width, at);
        at += 1 + c.values;
    }
}

/// Wire values per particle of the carried components.
fn wire_width(carried: &[Carrier]) -> usize {
    carried.iter().map(|c| 1 + c.values).sum()
}

/// The owned fluid particles' entities and axis coordinates: all the exchange scans.
fn owned_axis<D: Dim>(world: &mut World, axis: usize) -> Vec<(Entity, f64)> {
    let mut q = world.query_filtered::<(Entity, &Position<D>), (With<Fluid>, Without<Ghost>)>();
    q.iter(world).map(|(e, r)| (e, r.0.get(axis))).collect()
}

/// Encodes the particles `entities` (owned fluid) into `out`.
fn encode_all<D: Dim>(
    world: &mut World,
    entities: &[Entity],
    carried: &[Carrier],
    out: &mut Vec<f64>,
) {
    let mut q = world.query_filtered::<
        (&ParticleId, &Mass, &HalfStep<D>, StateQuery<D>),
        (With<Fluid>, Without<Ghost>),
    >();
    out.reserve(
        entities.len() * (2 + ParticleState::<D>::value_count() + D::N + 1 + wire_width(carried)),
    );
    for &e in entities {
        if let Ok((id, m, half, s)) = q.get(world, e) {
            encode(
                &Wire {
                    id: id.0,
                    mass: m.0,
                    state: ParticleState::read(&s),
                    half: *half,
                },
                out,
            );
            for c in carried {
                (c.encode)(world, e, out);
            }
        }
    }
}

/// The exchange that opens every step of a distributed run (see the [module docs](self)).
/// Exclusive: it despawns and spawns particles.
pub fn exchange<D: Dim>(world: &mut World) {
    let Some(config) = world.get_resource::<SlabDecomposition>().cloned() else {
        return;
    };
    if config.ranks.size() < 2 {
        return;
    }
    let t0 = Instant::now();
    let radius = world.resource::<SmoothingKernel>().radius();
    let domain = world.resource::<Domain<D>>().clone();
    let mut dec = world.remove_resource::<Decomposition>().unwrap_or_default();
    let result = exchange_in::<D>(world, &config, radius, &domain, &mut dec);
    dec.seconds += t0.elapsed().as_secs_f64();
    dec.exchanges += 1;
    world.insert_resource(dec);
    if let Err(e) = result {
        world.resource_mut::<RunStatus>().fail(e);
    }
}

fn exchange_in<D: Dim>(
    world: &mut World,
    config: &SlabDecomposition,
    radius: f64,
    domain: &Domain<D>,
    dec: &mut Decomposition,
) -> SphResult<()> {
    let ranks = &config.ranks;
    let (me, size) = (ranks.rank(), ranks.size());
    let width = wire_width(&config.carried);
    let ghosts: Vec<Entity> = world
        .query_filtered::<Entity, With<Ghost>>()
        .iter(world)
        .collect();
    for e in ghosts {
        world.despawn(e);
    }
    let mut bytes_sent = 0;
    let mut migrated = 0;
    if !dec.started {
        // Every rank holds the whole scene: the same cuts everywhere, no message needed.
        dec.axis = match config.axis {
            Some(a) => a,
            None => {
                let positions: Vec<D::Vector> = world
                    .query_filtered::<&Position<D>, (With<Fluid>, Without<Ghost>)>()
                    .iter(world)
                    .map(|r| r.0)
                    .collect();
                let frame = crate::neighbours::GridFrame::of::<D>(&positions);
                (0..D::N)
                    .max_by(|&a, &b| {
                        (frame.upper[a] - frame.lower[a])
                            .total_cmp(&(frame.upper[b] - frame.lower[b]))
                    })
                    .unwrap_or(0)
            }
        };
        let particles = owned_axis::<D>(world, dec.axis);
        let mut x: Vec<f64> = particles.iter().map(|p| p.1).collect();
        dec.cuts = cuts(&mut x, size);
        dec.halo = config.halo_supports * radius;
        dec.started = true;
        for &(e, x) in &particles {
            if dec.owner(x) != me {
                world.despawn(e);
            }
        }
    } else {
        let particles = owned_axis::<D>(world, dec.axis);
        // Re-balance on the counts of the step's start.
        let mut counts = vec![0.0; size];
        counts[me] = particles.len() as f64;
        ranks.sum(&mut counts)?;
        let total: f64 = counts.iter().sum();
        let max = counts.iter().cloned().fold(0.0, f64::max);
        dec.imbalance = if total > 0.0 {
            max / (total / size as f64) - 1.0
        } else {
            0.0
        };
        if dec.imbalance > config.rebalance_above {
            let local: Vec<f64> = particles.iter().map(|p| p.1).collect();
            let mut x: Vec<f64> = ranks
                .all_gather(&to_bytes(&local))?
                .iter()
                .flat_map(|b| from_bytes(b).collect::<Vec<_>>())
                .collect();
            dec.cuts = cuts(&mut x, size);
            dec.rebalances += 1;
        }
        let mut leaving = vec![Vec::<Entity>::new(); size];
        for &(e, x) in &particles {
            let q = dec.owner(x);
            if q != me {
                leaving[q].push(e);
            }
        }
        let mut send = vec![Vec::<f64>::new(); size];
        for (q, entities) in leaving.iter().enumerate() {
            encode_all::<D>(world, entities, &config.carried, &mut send[q]);
            migrated += entities.len();
        }
        for e in leaving.into_iter().flatten() {
            world.despawn(e);
        }
        let send: Vec<Vec<u8>> = send.iter().map(|v| to_bytes(v)).collect();
        bytes_sent += send.iter().map(Vec::len).sum::<usize>();
        let (mut arrived, mut extras) = (Vec::new(), Vec::new());
        for bytes in ranks.all_to_all(send)? {
            decode::<D>(&bytes, width, &mut arrived, &mut extras);
        }
        spawn_arrived::<D>(world, arrived, &extras, &config.carried, false);
    }
    let particles = owned_axis::<D>(world, dec.axis);
    // The halo: a copy of every owned particle within `halo` of another rank's slab.
    let length = domain
        .is_periodic(dec.axis)
        .then(|| domain.length(dec.axis));
    let slab = |q: usize| -> (f64, f64) {
        let lo = if q == 0 {
            length.map_or(f64::NEG_INFINITY, |_| domain.lower.get(dec.axis))
        } else {
            dec.cuts[q - 1]
        };
        let hi = if q == size - 1 {
            length.map_or(f64::INFINITY, |_| domain.upper.get(dec.axis))
        } else {
            dec.cuts[q]
        };
        (lo, hi)
    };
    let slabs: Vec<(f64, f64)> = (0..size).map(slab).collect();
    let distance = |x: f64, (lo, hi): (f64, f64)| -> f64 {
        if x >= lo && x < hi {
            0.0
        } else if let Some(l) = length {
            (lo - x).rem_euclid(l).min((x - hi).rem_euclid(l))
        } else if x < lo {
            lo - x
        } else {
            x - hi
        }
    };
    let mut halo = vec![Vec::<Entity>::new(); size];
    for &(e, x) in &particles {
        for (q, out) in halo.iter_mut().enumerate() {
            if q != me && distance(x, slabs[q]) < dec.halo {
                out.push(e);
            }
        }
    }
    let mut send = vec![Vec::<f64>::new(); size];
    for (q, entities) in halo.iter().enumerate() {
        encode_all::<D>(world, entities, &config.carried, &mut send[q]);
    }
    let send: Vec<Vec<u8>> = send.iter().map(|v| to_bytes(v)).collect();
    bytes_sent += send.iter().map(Vec::len).sum::<usize>();
    let (mut arrived, mut extras) = (Vec::new(), Vec::new());
    for bytes in ranks.all_to_all(send)? {
        decode::<D>(&bytes, width, &mut arrived, &mut extras);
    }
    dec.ghosts = arrived.len();
    spawn_arrived::<D>(world, arrived, &extras, &config.carried, true);
    dec.owned = particles.len();
    dec.migrated = migrated;
    dec.migrated_total += migrated;
    dec.bytes_sent = bytes_sent;
    Ok(())
}

/// The `size - 1` cuts at the count quantiles of the coordinates `x` (sorted in place).
fn cuts(x: &mut [f64], size: usize) -> Vec<f64> {
    x.sort_unstable_by(f64::total_cmp);
    (1..size)
        .map(|r| {
            if x.is_empty() {
                0.0
            } else {
                x[(r * x.len() / size).min(x.len() - 1)]
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cuts_split_by_count_and_owners_follow() {
        let mut x: Vec<f64> = (0..10).rev().map(|k| k as f64).collect();
        let c = cuts(&mut x, 3);
        assert_eq!(c, [3.0, 6.0]);
        let d = Decomposition {
            cuts: c,
            ..Default::default()
        };
        let owners: Vec<usize> = (0..10).map(|k| d.owner(k as f64)).collect();
        assert_eq!(owners, [0, 0, 0, 1, 1, 1, 2, 2, 2, 2]);
    }
}
