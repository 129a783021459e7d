//! The exchange that opens every step of a distributed run: re-cut, migration, and the
//! halo's ghosts overwritten in place (see the [module docs](super)).

use super::{Carrier, Decomposition, DomainDecomposition, Halo, HaloDepth, Partition, wire_width};
use crate::components::{Fluid, FluidParticle, Ghost, HalfStep, Mass, ParticleId, Position};
use crate::dim::{Dim, Vector};
use crate::distributed::{Ranks, from_bytes, to_bytes};
use crate::error::{SphError, SphResult};
use crate::kernel::SmoothingKernel;
use crate::resources::{Domain, RunStatus};
use crate::state::{ParticleState, StateQuery};
use bevy_ecs::archetype::ArchetypeId;
use bevy_ecs::component::ComponentId;
use bevy_ecs::prelude::*;
use std::time::Instant;

/// What travels of a particle.
struct Wire<D: Dim> {
    id: u64,
    mass: f64,
    state: ParticleState<D>,
    half: HalfStep<D>,
}

impl<D: Dim> Wire<D> {
    /// Values per particle on the wire, before the carried components.
    fn width() -> usize {
        2 + ParticleState::<D>::value_count() + D::N + 1
    }

    /// One particle on the wire: id (its bits), mass, the [`ParticleState`] values, then the
    /// half-step velocity and entropy.
    fn encode(&self, out: &mut Vec<f64>) {
        out.push(f64::from_bits(self.id));
        out.push(self.mass);
        self.state.push_values(out);
        out.extend((0..D::N).map(|k| self.half.velocity.get(k)));
        out.push(self.half.entropy);
    }

    fn decode(values: &[f64]) -> Self {
        let mut it = values.iter().copied();
        let id = it.next().unwrap_or_default().to_bits();
        let mass = it.next().unwrap_or_default();
        let state = ParticleState::<D>::from_values(&mut it);
        let mut velocity = D::Vector::ZERO;
        for k in 0..D::N {
            velocity.set(k, it.next().unwrap_or(f64::NAN));
        }
        let entropy = it.next().unwrap_or(f64::NAN);
        Self {
            id,
            mass,
            state,
            half: HalfStep { velocity, entropy },
        }
    }

    fn bundle(&self) -> FluidParticle<D> {
        let mut p = FluidParticle::<D>::new(
            self.id,
            self.state.position,
            self.state.velocity,
            self.mass,
            0.0,
        );
        self.state.write_bundle(&mut p);
        p.half_step = self.half;
        p
    }
}

/// The particles of every message in `got`, in source order, and their carried components'
/// wire values (`width` per particle) alongside; also the count from each source. Read
/// straight from the bytes (no copy of a message as `f64`s).
fn decode_all<D: Dim>(got: &[Vec<u8>], width: usize) -> (Vec<Wire<D>>, Vec<f64>, Vec<usize>) {
    let base = Wire::<D>::width();
    let row = 8 * (base + width);
    let total: usize = got.iter().map(|b| b.len() / row).sum();
    let (mut wires, mut extras, mut counts) = (
        Vec::with_capacity(total),
        Vec::with_capacity(total * width),
        Vec::with_capacity(got.len()),
    );
    let mut values = Vec::with_capacity(base + width);
    for bytes in got {
        let before = wires.len();
        for chunk in bytes.chunks_exact(row) {
            values.clear();
            values.extend(from_bytes(chunk));
            wires.push(Wire::decode(&values[..base]));
            extras.extend_from_slice(&values[base..]);
        }
        counts.push(wires.len() - before);
    }
    (wires, extras, counts)
}

/// Sets the carried components of `entities` from their wire rows.
fn place_carried(world: &mut World, entities: &[Entity], extras: &[f64], carried: &[Carrier]) {
    let width = wire_width(carried);
    let mut at = 0;
    for c in carried {
        (c.place)(world, entities, extras, width, at);
        at += 1 + c.values;
    }
}

/// The owned fluid particles' entities and coordinates (the first `n` count).
fn owned<D: Dim>(world: &mut World) -> Vec<(Entity, [f64; 3])> {
    let mut q = world.query_filtered::<(Entity, &Position<D>), (With<Fluid>, Without<Ghost>)>();
    q.iter(world)
        .map(|(e, r)| {
            let mut x = [0.0; 3];
            for (k, x) in x.iter_mut().enumerate().take(D::N) {
                *x = r.0.get(k);
            }
            (e, x)
        })
        .collect()
}

/// Encodes the owned particles `entities` into the message `out` (little-endian `f64`s,
/// written straight as bytes: the message is the only copy).
fn encode_all<D: Dim>(world: &mut World, entities: &[Entity], carried: &[Carrier]) -> Vec<u8> {
    let mut q = world.query_filtered::<
        (&ParticleId, &Mass, &HalfStep<D>, StateQuery<D>),
        (With<Fluid>, Without<Ghost>),
    >();
    let width = Wire::<D>::width() + wire_width(carried);
    let mut out = Vec::with_capacity(8 * width * entities.len());
    let mut row = Vec::with_capacity(width);
    for &e in entities {
        if let Ok((id, m, half, s)) = q.get(world, e) {
            row.clear();
            Wire {
                id: id.0,
                mass: m.0,
                state: ParticleState::read(&s),
                half: *half,
            }
            .encode(&mut row);
            for c in carried {
                (c.encode)(world, e, &mut row);
            }
            out.extend(row.iter().flat_map(|v| v.to_le_bytes()));
        }
    }
    out
}

/// The exchange that opens every step of a distributed run (see the [module docs](super)).
/// Exclusive: it despawns and spawns particles.
pub fn exchange<D: Dim>(world: &mut World) {
    let Some(config) = world.get_resource::<DomainDecomposition>().cloned() else {
        return;
    };
    if config.ranks.size() < 2 {
        return;
    }
    let t0 = Instant::now();
    let radius = world.resource::<SmoothingKernel>().radius();
    let depth = world
        .get_resource::<HaloDepth>()
        .map_or(1.0, |d| d.supports);
    let domain = world.resource::<Domain<D>>().clone();
    let mut dec = world.remove_resource::<Decomposition>().unwrap_or_default();
    let mut halo = world
        .remove_resource::<Halo>()
        .unwrap_or_else(|| Halo::new(config.ranks.clone()));
    (dec.refresh_bytes, dec.refreshes) = halo.refreshed();
    dec.halo = config.halo_supports.max(depth) * radius;
    let result = exchange_in::<D>(world, &config, &domain, &mut dec, &mut halo);
    dec.seconds += t0.elapsed().as_secs_f64();
    dec.exchanges += 1;
    world.insert_resource(dec);
    world.insert_resource(halo);
    if let Err(e) = result {
        world.resource_mut::<RunStatus>().fail(e);
    }
}

fn exchange_in<D: Dim>(
    world: &mut World,
    config: &DomainDecomposition,
    domain: &Domain<D>,
    dec: &mut Decomposition,
    halo: &mut Halo,
) -> SphResult<()> {
    let ranks = &config.ranks;
    let (me, size) = (ranks.rank(), ranks.size());
    let mut bytes_sent = 0;
    let mut migrated = 0;
    // The owned particles after the re-cut and the migration: what the halo scans.
    let particles: Vec<(Entity, [f64; 3])>;
    if !dec.started {
        // Any ghosts are stale (a restart replaced the particles).
        let stale: Vec<Entity> = world
            .query_filtered::<Entity, With<Ghost>>()
            .iter(world)
            .collect();
        for e in stale {
            world.despawn(e);
        }
        let all = owned::<D>(world);
        dec.started = true;
        if replicated(world, ranks, &all)? {
            // Every rank built the whole scene: the same cuts everywhere, no message needed.
            let mut x: Vec<[f64; 3]> = all.iter().map(|p| p.1).collect();
            dec.partition = Partition::new(&mut x, D::N, size, config.partitioning);
            let (mine, others): (Vec<_>, Vec<_>) =
                all.into_iter().partition(|p| dec.owner(p.1) == me);
            for (e, _) in others {
                world.despawn(e);
            }
            particles = mine;
        } else {
            // Each rank holds its share of the scene (built or read per rank): cut at the
            // quantiles of all of them, found collectively, and send every particle to its
            // owner.
            unique_ids(world, ranks)?;
            let x: Vec<[f64; 3]> = all.iter().map(|p| p.1).collect();
            dec.partition = Partition::distributed(ranks, &x, D::N, config.partitioning)?;
            drop(x);
            let (kept, sent, bytes) = migrate::<D>(world, config, dec, all)?;
            particles = kept;
            migrated = sent;
            bytes_sent += bytes;
        }
    } else {
        let before = owned::<D>(world);
        // Re-cut on the counts of the step's start.
        let mut counts = vec![0.0; size];
        counts[me] = before.len() as f64;
        ranks.sum(&mut counts)?;
        let total: f64 = counts.iter().sum();
        let max = counts.iter().cloned().fold(0.0, f64::max);
        dec.imbalance = if total > 0.0 {
            max / (total / size as f64) - 1.0
        } else {
            0.0
        };
        if dec.imbalance > config.rebalance_above {
            let x: Vec<[f64; 3]> = before.iter().map(|p| p.1).collect();
            dec.partition = Partition::distributed(ranks, &x, D::N, config.partitioning)?;
            dec.rebalances += 1;
        }
        let (kept, sent, bytes) = migrate::<D>(world, config, dec, before)?;
        particles = kept;
        migrated = sent;
        bytes_sent += bytes;
    }

    // The halo: every owned particle within `dec.halo` of the box around another rank's
    // particles goes to that rank.
    let send: Vec<Vec<Entity>> = halo_lists::<D, _>(ranks, domain, dec.halo, &particles, |p| p.1)?
        .into_iter()
        .map(|list| list.into_iter().map(|i| particles[i as usize].0).collect())
        .collect();
    let out: Vec<Vec<u8>> = send
        .iter()
        .map(|entities| encode_all::<D>(world, entities, &config.carried))
        .collect();
    bytes_sent += out.iter().map(Vec::len).sum::<usize>();
    let got = ranks.all_to_all(out)?;
    let (arrived, extras, counts) = decode_all::<D>(&got, wire_width(&config.carried));
    drop(got);
    let (entities, spawned, despawned) = place_ghosts::<D>(world, &arrived, &config.carried);
    place_carried(world, &entities, &extras, &config.carried);
    let mut recv = Vec::with_capacity(size);
    let mut at = 0;
    for c in counts {
        recv.push(entities[at..at + c].to_vec());
        at += c;
    }
    halo.reset(send, recv);
    dec.ghosts = arrived.len();
    dec.ghosts_spawned = spawned;
    dec.ghosts_despawned = despawned;
    dec.owned = particles.len();
    dec.migrated = migrated;
    dec.migrated_total += migrated;
    dec.bytes_sent = bytes_sent;
    Ok(())
}

/// Sends every particle of `before` (this rank's owned ones) that lies outside its part to
/// its owner, and spawns those that arrive. Returns the owned particles after it, how many
/// left and the bytes sent.
fn migrate<D: Dim>(
    world: &mut World,
    config: &DomainDecomposition,
    dec: &Decomposition,
    before: Vec<(Entity, [f64; 3])>,
) -> SphResult<(Vec<(Entity, [f64; 3])>, usize, usize)> {
    let ranks = &config.ranks;
    let (me, size) = (ranks.rank(), ranks.size());
    let mut leaving = vec![Vec::<Entity>::new(); size];
    let mut staying = Vec::with_capacity(before.len());
    for (e, x) in before {
        let q = dec.owner(x);
        if q != me {
            leaving[q].push(e);
        } else {
            staying.push((e, x));
        }
    }
    let migrated = leaving.iter().map(Vec::len).sum();
    let send: Vec<Vec<u8>> = leaving
        .iter()
        .map(|entities| encode_all::<D>(world, entities, &config.carried))
        .collect();
    for e in leaving.into_iter().flatten() {
        world.despawn(e);
    }
    let bytes = send.iter().map(Vec::len).sum::<usize>();
    let got = ranks.all_to_all(send)?;
    let width = wire_width(&config.carried);
    let (arrived, extras, _) = decode_all::<D>(&got, width);
    drop(got);
    let entities: Vec<Entity> = world
        .spawn_batch(arrived.iter().map(Wire::bundle).collect::<Vec<_>>())
        .collect();
    place_carried(world, &entities, &extras, &config.carried);
    staying.extend(entities.iter().zip(&arrived).map(|(&e, w)| {
        let mut x = [0.0; 3];
        for (k, x) in x.iter_mut().enumerate().take(D::N) {
            *x = w.state.position.get(k);
        }
        (e, x)
    }));
    Ok((staying, migrated, bytes))
}

/// Whether every rank holds the same particles (each built the whole scene), rather than
/// a share of them: every rank's count and the sum of a hash of its ids are equal, and not
/// zero. One collective. (Disjoint shares with equal counts and equal id hash sums would
/// need a 64-bit hash collision.)
fn replicated(world: &mut World, ranks: &Ranks, all: &[(Entity, [f64; 3])]) -> SphResult<bool> {
    let mut q = world.query_filtered::<&ParticleId, (With<Fluid>, Without<Ghost>)>();
    let hash = q
        .iter(world)
        .fold(0u64, |h, id| h.wrapping_add(crate::testing::mix64(id.0)));
    let mine = [f64::from_bits(all.len() as u64), f64::from_bits(hash)];
    let every = ranks.all_gather(&to_bytes(&mine))?;
    let first: Vec<f64> = from_bytes(&every[0]).collect();
    Ok(!all.is_empty()
        && every.iter().all(|b| {
            from_bytes(b)
                .zip(&first)
                .all(|(a, b)| a.to_bits() == b.to_bits())
        }))
}

/// Checks that no particle id is held by two ranks at the start (shares built per rank
/// must not overlap): each id is sent to the rank its hash names, which looks for
/// repeats; every rank returns the same verdict. One exchange of 8 bytes per particle and
/// one agreement.
fn unique_ids(world: &mut World, ranks: &Ranks) -> SphResult<()> {
    let size = ranks.size();
    let mut send = vec![Vec::<u8>::new(); size];
    let mut q = world.query_filtered::<&ParticleId, (With<Fluid>, Without<Ghost>)>();
    for id in q.iter(world) {
        send[(crate::testing::mix64(id.0) % size as u64) as usize].extend(id.0.to_le_bytes());
    }
    let got = ranks.all_to_all(send)?;
    let mut ids: Vec<u64> = got
        .iter()
        .flat_map(|b| b.chunks_exact(8))
        .map(|c| u64::from_le_bytes(c.try_into().expect("8 bytes")))
        .collect();
    ids.sort_unstable();
    let repeat = ids.windows(2).find(|w| w[0] == w[1]).map(|w| w[0]);
    // The smallest repeated id over the ranks (as `-id` under a maximum; ids below 2^53
    // are exact in an f64, and a larger one is reported as the nearest).
    let mut worst = [repeat.map_or(f64::NEG_INFINITY, |id| -(id as f64))];
    ranks.max(&mut worst)?;
    if worst[0].is_finite() {
        return Err(SphError::InvalidParticle {
            id: (-worst[0]) as u64,
            quantity: "id",
            value: -worst[0],
            reason: "held by more than one rank at the start of a distributed run: the \
                     shares a scene builds or reads per rank must not overlap",
        });
    }
    Ok(())
}

/// Writes the arrived ghosts into the ghost entities this rank already holds, spawning or
/// despawning only the difference in number. Returns the ghost entities in arrival order and
/// how many were spawned and despawned.
///
/// Only a ghost that holds nothing but the ghost bundle and the carried components is
/// reused: one to which a system added a component of its own would carry that value over to
/// the particle it now stands for.
fn place_ghosts<D: Dim>(
    world: &mut World,
    arrived: &[Wire<D>],
    carried: &[Carrier],
) -> (Vec<Entity>, usize, usize) {
    let mut allowed: Vec<ComponentId> = world
        .register_bundle::<(FluidParticle<D>, Ghost)>()
        .contributed_components()
        .to_vec();
    allowed.extend(carried.iter().map(|c| (c.id)(world)));
    let ghosts: Vec<Entity> = world
        .query_filtered::<Entity, (With<Fluid>, With<Ghost>)>()
        .iter(world)
        .collect();
    let mut pure: Vec<(ArchetypeId, bool)> = Vec::new();
    let (mut pool, mut stale) = (Vec::with_capacity(ghosts.len()), Vec::new());
    for e in ghosts {
        let entity = world.entity(e);
        let archetype = entity.archetype();
        let id = archetype.id();
        let ok = match pure.iter().find(|p| p.0 == id) {
            Some(p) => p.1,
            None => {
                let ok = archetype.components().iter().all(|c| allowed.contains(c));
                pure.push((id, ok));
                ok
            }
        };
        if ok { pool.push(e) } else { stale.push(e) }
    }
    let reuse = pool.len().min(arrived.len());
    stale.extend(pool.split_off(reuse));
    let despawned = stale.len();
    for e in stale {
        world.despawn(e);
    }
    let mut q = world.query_filtered::<
        (&mut ParticleId, &mut Mass, &mut HalfStep<D>, StateQuery<D>),
        With<Ghost>,
    >();
    for (&e, w) in pool.iter().zip(arrived) {
        if let Ok((mut id, mut m, mut half, mut s)) = q.get_mut(world, e) {
            id.0 = w.id;
            m.0 = w.mass;
            *half = w.half;
            w.state.write(&mut s);
        }
    }
    let spawned = arrived.len() - reuse;
    pool.extend(
        world.spawn_batch(
            arrived[reuse..]
                .iter()
                .map(|w| (w.bundle(), Ghost))
                .collect::<Vec<_>>(),
        ),
    );
    (pool, spawned, despawned)
}

/// An axis-aligned box (m): the bounds of a rank's particles.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Bounds {
    lower: [f64; 3],
    upper: [f64; 3],
}

impl Bounds {
    fn is_empty(&self) -> bool {
        self.lower[0] > self.upper[0]
    }

    /// Distance from `x` to the box, the minimum image along periodic axes (period `Some`).
    fn distance(&self, x: [f64; 3], periods: &[Option<f64>; 3], n: usize) -> f64 {
        let mut d2 = 0.0;
        for k in 0..n {
            let (lo, hi) = (self.lower[k], self.upper[k]);
            let g = if x[k] >= lo && x[k] <= hi {
                0.0
            } else {
                match periods[k] {
                    Some(l) => (lo - x[k]).rem_euclid(l).min((x[k] - hi).rem_euclid(l)),
                    None => (lo - x[k]).max(x[k] - hi),
                }
            };
            d2 += g * g;
        }
        d2.sqrt()
    }

    /// A lower bound of the distance between two boxes (exact along open axes, zero along
    /// periodic ones): which ranks can share a halo at all.
    fn gap(&self, other: &Bounds, periods: &[Option<f64>; 3], n: usize) -> f64 {
        let mut d2: f64 = 0.0;
        for (k, period) in periods.iter().enumerate().take(n) {
            if period.is_none() {
                let g = (other.lower[k] - self.upper[k])
                    .max(self.lower[k] - other.upper[k])
                    .max(0.0);
                d2 += g * g;
            }
        }
        d2.sqrt()
    }
}

/// Which of this rank's `items` (at `at(item)`) each rank holds as ghosts: those within
/// `width` (m) of the box around that rank's own (the distance through the periodic faces),
/// by rank, as indices into `items` in their order. One collective (the boxes).
pub(super) fn halo_lists<D: Dim, T>(
    ranks: &Ranks,
    domain: &Domain<D>,
    width: f64,
    items: &[T],
    at: impl Fn(&T) -> [f64; 3],
) -> SphResult<Vec<Vec<u32>>> {
    let (me, size) = (ranks.rank(), ranks.size());
    let boxes = boxes::<D>(ranks, items.iter().map(&at))?;
    let periods = periods(domain);
    let near: Vec<usize> = (0..size)
        .filter(|&q| q != me && !boxes[q].is_empty())
        .filter(|&q| boxes[me].gap(&boxes[q], &periods, D::N) < width)
        .collect();
    let mut send = vec![Vec::<u32>::new(); size];
    for (i, item) in items.iter().enumerate() {
        let x = at(item);
        for &q in &near {
            if boxes[q].distance(x, &periods, D::N) < width {
                send[q].push(i as u32);
            }
        }
    }
    Ok(send)
}

/// The period of each axis of `domain` (`None`: not periodic).
fn periods<D: Dim>(domain: &Domain<D>) -> [Option<f64>; 3] {
    std::array::from_fn(|k| (k < D::N && domain.is_periodic(k)).then(|| domain.length(k)))
}

/// Every rank's box around its owned particles (empty where a rank owns none).
fn boxes<D: Dim>(
    ranks: &Ranks,
    particles: impl Iterator<Item = [f64; 3]>,
) -> SphResult<Vec<Bounds>> {
    let mut held = false;
    let mut mine = [
        f64::INFINITY,
        f64::INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::NEG_INFINITY,
        f64::NEG_INFINITY,
    ];
    for x in particles {
        held = true;
        for k in 0..D::N {
            mine[k] = mine[k].min(x[k]);
            mine[3 + k] = mine[3 + k].max(x[k]);
        }
    }
    if !held {
        mine = [f64::INFINITY, 0.0, 0.0, f64::NEG_INFINITY, 0.0, 0.0];
    }
    Ok(ranks
        .all_gather(&to_bytes(&mine))?
        .iter()
        .map(|b| {
            let v: Vec<f64> = from_bytes(b).collect();
            Bounds {
                lower: [v[0], v[1], v[2]],
                upper: [v[3], v[4], v[5]],
            }
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn distances_to_a_box_take_the_periodic_image() {
        let b = Bounds {
            lower: [0.2, 0.2, 0.0],
            upper: [0.4, 0.6, 0.0],
        };
        let open = [None; 3];
        let periodic = [Some(1.0), Some(1.0), None];
        assert_eq!(b.distance([0.3, 0.5, 0.0], &open, 2), 0.0);
        assert!((b.distance([0.5, 0.5, 0.0], &open, 2) - 0.1).abs() < 1e-15);
        assert!((b.distance([0.5, 0.7, 0.0], &open, 2) - 0.02f64.sqrt()).abs() < 1e-15);
        // Across the periodic face in x: 0.95 is 0.25 from 0.2 through x = 1 = 0.
        assert!((b.distance([0.95, 0.3, 0.0], &periodic, 2) - 0.25).abs() < 1e-15);
        assert!((b.distance([0.95, 0.3, 0.0], &open, 2) - 0.55).abs() < 1e-15);
        let far = Bounds {
            lower: [0.7, 0.0, 0.0],
            upper: [0.9, 1.0, 0.0],
        };
        assert!((b.gap(&far, &open, 2) - 0.3).abs() < 1e-15);
        assert_eq!(b.gap(&far, &periodic, 2), 0.0);
    }
}
