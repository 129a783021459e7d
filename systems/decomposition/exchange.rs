//! The exchange that opens every step of a distributed run: re-cut, migration, and the
//! halo's ghosts overwritten in place (see the [module docs](super)).

use super::wire::{Class, FluidClass, WallClass, coords};
use super::{
    Carrier, Decomposition, DomainDecomposition, Halo, HaloDepth, Partition, carrier, reach,
    wire_width,
};
use crate::components::{
    Fluid, Ghost, ParticleId, Position, SurfaceVelocity, Wall, WallAcceleration, WallBody,
};
use crate::dim::Dim;
use crate::distributed::{Ranks, from_bytes, to_bytes};
use crate::domain::Domain;
use crate::error::{SphError, SphResult};
use crate::kernel::SmoothingKernel;
use crate::schedule::RunStatus;
use crate::systems::walls::WallBoundary;
use bevy_ecs::archetype::ArchetypeId;
use bevy_ecs::prelude::*;
use std::time::Instant;

/// The particles of every message in `got`, in source order, and their carried components'
/// wire values (`width` per particle) alongside; also the count from each source. Read
/// straight from the bytes (no copy of a message as `f64`s).
fn decode_all<D: Dim, C: Class<D>>(
    got: &[Vec<u8>],
    width: usize,
) -> (Vec<C::Wire>, Vec<f64>, Vec<usize>) {
    let base = C::width();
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
            wires.push(C::decode(&values[..base]));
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

/// The owned particles of class `M` (`Fluid` or `Wall`): entities and coordinates (the
/// first `n` count).
fn owned<D: Dim, M: Component>(world: &mut World) -> Vec<(Entity, [f64; 3])> {
    let mut q = world.query_filtered::<(Entity, &Position<D>), (With<M>, Without<Ghost>)>();
    q.iter(world).map(|(e, r)| (e, coords::<D>(r.0))).collect()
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

/// The built-in wall components that travel with a wall particle (and onto its ghosts),
/// then the plugin's carried ones: [`WallBody`] before [`WallAcceleration`], which it
/// requires, so that a body's particle arrives with its own acceleration.
fn wall_carriers<D: Dim>(config: &DomainDecomposition) -> Vec<Carrier> {
    let mut carriers = vec![
        carrier::<SurfaceVelocity<D>>(),
        carrier::<WallBody<D>>(),
        carrier::<WallAcceleration<D>>(),
    ];
    carriers.extend(config.carried.iter().copied());
    carriers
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
    // Every rank runs the same plugins: the walls' collectives happen everywhere or nowhere.
    let walled = world.contains_resource::<WallBoundary>();
    let wall_carried = wall_carriers::<D>(config);
    let mut bytes_sent = 0;
    let (mut migrated, mut walls_migrated) = (0, 0);
    // The owned particles after the re-cut and the migration: what the halo scans.
    let particles: Vec<(Entity, [f64; 3])>;
    let mut walls: Vec<(Entity, [f64; 3])> = Vec::new();
    let mut moves = |world: &mut World,
                     dec: &Decomposition,
                     before: Vec<(Entity, [f64; 3])>,
                     wall: bool|
     -> SphResult<Vec<(Entity, [f64; 3])>> {
        let (kept, sent, bytes) = if wall {
            migrate::<D, WallClass>(world, ranks, dec, before, &wall_carried)?
        } else {
            migrate::<D, FluidClass>(world, ranks, dec, before, &config.carried)?
        };
        migrated += sent;
        if wall {
            walls_migrated += sent;
        }
        bytes_sent += bytes;
        Ok(kept)
    };
    if !dec.started {
        // Any ghosts are stale (a restart replaced the particles).
        let stale: Vec<Entity> = world
            .query_filtered::<Entity, With<Ghost>>()
            .iter(world)
            .collect();
        for e in stale {
            world.despawn(e);
        }
        let all = owned::<D, Fluid>(world);
        dec.started = true;
        if replicated::<Fluid>(world, ranks, all.len())? {
            // Every rank built the whole scene: the same cuts everywhere, no message needed.
            let mut x: Vec<[f64; 3]> = all.iter().map(|p| p.1).collect();
            dec.partition = Partition::new(&mut x, D::N, size, config.partitioning);
            particles = keep_own(world, me, dec, all);
        } else {
            // Each rank holds its share of the scene (built or read per rank): cut at the
            // quantiles of all of them, found collectively, and send every particle to its
            // owner.
            unique_ids::<Fluid>(world, ranks)?;
            let x: Vec<[f64; 3]> = all.iter().map(|p| p.1).collect();
            dec.partition = Partition::distributed(ranks, &x, D::N, config.partitioning)?;
            drop(x);
            particles = moves(world, dec, all, false)?;
        }
        if walled {
            // The walls, whole on every rank or a share of them, go to the owners of their
            // parts of space like the fluid.
            let all = owned::<D, Wall>(world);
            walls = if replicated::<Wall>(world, ranks, all.len())? {
                keep_own(world, me, dec, all)
            } else {
                unique_ids::<Wall>(world, ranks)?;
                moves(world, dec, all, true)?
            };
        }
    } else {
        let before = owned::<D, Fluid>(world);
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
        particles = moves(world, dec, before, false)?;
        if walled {
            // Moving walls cross the cuts, and a re-cut moves the cuts over fixed ones.
            let before = owned::<D, Wall>(world);
            walls = moves(world, dec, before, true)?;
        }
    }

    // The halo: every owned fluid particle within `dec.halo` of another rank's fluid and
    // walls (the walls are extrapolated from the fluid around them), and every owned wall
    // particle within `dec.halo` of its fluid; the candidates are those within it of the
    // box around them, trimmed to reach (`reach`) unless the plugin says not to.
    let fluid_box = Bounds::around(particles.iter().map(|p| p.1), D::N);
    let all_box = fluid_box.union(&Bounds::around(walls.iter().map(|p| p.1), D::N));
    let boxes = gather_boxes(ranks, &[all_box, fluid_box])?;
    let mut fluid_send = send_lists::<D, _>(me, &boxes[0], domain, dec.halo, &particles, |p| p.1);
    let mut wall_send = if walled {
        send_lists::<D, _>(me, &boxes[1], domain, dec.halo, &walls, |p| p.1)
    } else {
        vec![Vec::new(); size]
    };
    if config.trim_halo {
        bytes_sent += reach::trim::<D>(
            ranks,
            domain,
            dec.halo,
            (all_box.lower, all_box.upper),
            reach::Candidates {
                fluid_at: &particles,
                fluid: &mut fluid_send,
                walls_at: &walls,
                walls: &mut wall_send,
            },
        )?;
    }
    let fluid =
        ghost_exchange::<D, FluidClass>(world, ranks, &particles, fluid_send, &config.carried)?;
    bytes_sent += fluid.2;
    let wall_halo = if walled {
        let w = ghost_exchange::<D, WallClass>(world, ranks, &walls, wall_send, &wall_carried)?;
        bytes_sent += w.2;
        (w.0, w.1)
    } else {
        (vec![Vec::new(); size], vec![Vec::new(); size])
    };
    dec.ghosts = fluid.1.iter().map(Vec::len).sum();
    dec.wall_ghosts = wall_halo.1.iter().map(Vec::len).sum();
    dec.ghosts_spawned = fluid.3;
    dec.ghosts_despawned = fluid.4;
    halo.reset((fluid.0, fluid.1), wall_halo);
    dec.owned = particles.len();
    dec.walls = walls.len();
    dec.migrated = migrated;
    dec.migrated_total += migrated;
    dec.walls_migrated_total += walls_migrated;
    dec.bytes_sent = bytes_sent;
    Ok(())
}

/// Despawns the particles of `all` (held by every rank) that another rank owns; returns
/// this rank's.
fn keep_own(
    world: &mut World,
    me: usize,
    dec: &Decomposition,
    all: Vec<(Entity, [f64; 3])>,
) -> Vec<(Entity, [f64; 3])> {
    let (mine, others): (Vec<_>, Vec<_>) = all.into_iter().partition(|p| dec.owner(p.1) == me);
    for (e, _) in others {
        world.despawn(e);
    }
    mine
}

/// Sends the owned particles `send[q]` (indices into `owned`) of class `C` to rank `q` as
/// ghosts, and writes those that arrive into this rank's ghost entities of the class.
/// Returns the halo's lists (sent and arrived entities, by rank), the bytes sent and the
/// ghost entities spawned and despawned.
#[allow(clippy::type_complexity)]
fn ghost_exchange<D: Dim, C: Class<D>>(
    world: &mut World,
    ranks: &Ranks,
    owned: &[(Entity, [f64; 3])],
    send: Vec<Vec<u32>>,
    carried: &[Carrier],
) -> SphResult<(Vec<Vec<Entity>>, Vec<Vec<Entity>>, usize, usize, usize)> {
    let send: Vec<Vec<Entity>> = send
        .into_iter()
        .map(|list| list.into_iter().map(|i| owned[i as usize].0).collect())
        .collect();
    let out: Vec<Vec<u8>> = send
        .iter()
        .map(|entities| C::encode(world, entities, carried))
        .collect();
    let bytes = out.iter().map(Vec::len).sum::<usize>();
    let got = ranks.all_to_all(out)?;
    let (arrived, extras, counts) = decode_all::<D, C>(&got, wire_width(carried));
    drop(got);
    let (entities, spawned, despawned) = place_ghosts::<D, C>(world, &arrived, carried);
    place_carried(world, &entities, &extras, carried);
    let mut recv = Vec::with_capacity(counts.len());
    let mut at = 0;
    for c in counts {
        recv.push(entities[at..at + c].to_vec());
        at += c;
    }
    Ok((send, recv, bytes, spawned, despawned))
}

/// Sends every particle of `before` (this rank's owned ones of class `C`) that lies outside
/// its part to its owner, and spawns those that arrive. Returns the owned particles after
/// it, how many left and the bytes sent.
fn migrate<D: Dim, C: Class<D>>(
    world: &mut World,
    ranks: &Ranks,
    dec: &Decomposition,
    before: Vec<(Entity, [f64; 3])>,
    carried: &[Carrier],
) -> SphResult<(Vec<(Entity, [f64; 3])>, usize, usize)> {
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
        .map(|entities| C::encode(world, entities, carried))
        .collect();
    for e in leaving.into_iter().flatten() {
        world.despawn(e);
    }
    let bytes = send.iter().map(Vec::len).sum::<usize>();
    let got = ranks.all_to_all(send)?;
    let (arrived, extras, _) = decode_all::<D, C>(&got, wire_width(carried));
    drop(got);
    let entities = C::spawn(world, &arrived);
    place_carried(world, &entities, &extras, carried);
    staying.extend(
        entities
            .iter()
            .zip(&arrived)
            .map(|(&e, w)| (e, coords::<D>(C::position(w)))),
    );
    Ok((staying, migrated, bytes))
}

/// Whether every rank holds the same `count` owned particles of class `M` (each built the
/// whole scene), rather than a share of them: every rank's count and the sum of a hash of
/// its ids are equal, and not zero. One collective. (Disjoint shares with equal counts and
/// equal id hash sums would need a 64-bit hash collision.)
fn replicated<M: Component>(world: &mut World, ranks: &Ranks, count: usize) -> SphResult<bool> {
    let mut q = world.query_filtered::<&ParticleId, (With<M>, Without<Ghost>)>();
    let hash = q
        .iter(world)
        .fold(0u64, |h, id| h.wrapping_add(crate::math::mix64(id.0)));
    let mine = [f64::from_bits(count as u64), f64::from_bits(hash)];
    let every = ranks.all_gather(&to_bytes(&mine))?;
    let first: Vec<f64> = from_bytes(&every[0]).collect();
    Ok(count > 0
        && every.iter().all(|b| {
            from_bytes(b)
                .zip(&first)
                .all(|(a, b)| a.to_bits() == b.to_bits())
        }))
}

/// Checks that no particle id of class `M` is held by two ranks at the start (shares built
/// per rank must not overlap): each id is sent to the rank its hash names, which looks for
/// repeats; every rank returns the same verdict. One exchange of 8 bytes per particle and
/// one agreement.
fn unique_ids<M: Component>(world: &mut World, ranks: &Ranks) -> SphResult<()> {
    let size = ranks.size();
    let mut send = vec![Vec::<u8>::new(); size];
    let mut q = world.query_filtered::<&ParticleId, (With<M>, Without<Ghost>)>();
    for id in q.iter(world) {
        send[(crate::math::mix64(id.0) % size as u64) as usize].extend(id.0.to_le_bytes());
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

/// Writes the arrived ghosts of class `C` into the ghost entities of the class this rank
/// already holds, spawning or despawning only the difference in number. Returns the ghost
/// entities in arrival order and how many were spawned and despawned.
///
/// Only a ghost that holds nothing but the class's ghost bundle and the carried components
/// is reused: one to which a system added a component of its own would carry that value
/// over to the particle it now stands for.
fn place_ghosts<D: Dim, C: Class<D>>(
    world: &mut World,
    arrived: &[C::Wire],
    carried: &[Carrier],
) -> (Vec<Entity>, usize, usize) {
    let mut allowed = C::ghost_components(world);
    allowed.extend(carried.iter().map(|c| (c.id)(world)));
    let ghosts: Vec<Entity> = world
        .query_filtered::<Entity, (With<C::Marker>, With<Ghost>)>()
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
    C::overwrite(world, &pool, arrived);
    let spawned = arrived.len() - reuse;
    pool.extend(C::spawn_ghosts(world, &arrived[reuse..]));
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

impl Bounds {
    /// The box around `points` (empty for none).
    fn around(points: impl Iterator<Item = [f64; 3]>, n: usize) -> Self {
        let mut b = Bounds {
            lower: [f64::INFINITY, 0.0, 0.0],
            upper: [f64::NEG_INFINITY, 0.0, 0.0],
        };
        let mut held = false;
        for x in points {
            if !held {
                (b.lower, b.upper, held) = (x, x, true);
            }
            for (k, &xk) in x.iter().enumerate().take(n) {
                b.lower[k] = b.lower[k].min(xk);
                b.upper[k] = b.upper[k].max(xk);
            }
        }
        b.lower[n..].fill(0.0);
        b.upper[n..].fill(0.0);
        if !held {
            b.lower[0] = f64::INFINITY;
            b.upper[0] = f64::NEG_INFINITY;
        }
        b
    }

    /// The box around both.
    fn union(&self, other: &Bounds) -> Self {
        if self.is_empty() {
            return *other;
        }
        if other.is_empty() {
            return *self;
        }
        Bounds {
            lower: std::array::from_fn(|k| self.lower[k].min(other.lower[k])),
            upper: std::array::from_fn(|k| self.upper[k].max(other.upper[k])),
        }
    }
}

/// Every rank's boxes `mine` (the same number on every rank): `result[k][q]` is rank `q`'s
/// `k`-th box. One collective.
fn gather_boxes(ranks: &Ranks, mine: &[Bounds]) -> SphResult<Vec<Vec<Bounds>>> {
    let values: Vec<f64> = mine
        .iter()
        .flat_map(|b| b.lower.into_iter().chain(b.upper))
        .collect();
    let every = ranks.all_gather(&to_bytes(&values))?;
    let mut out = vec![Vec::with_capacity(every.len()); mine.len()];
    for bytes in &every {
        let v: Vec<f64> = from_bytes(bytes).collect();
        for (k, out) in out.iter_mut().enumerate() {
            let at = &v[6 * k..6 * k + 6];
            out.push(Bounds {
                lower: [at[0], at[1], at[2]],
                upper: [at[3], at[4], at[5]],
            });
        }
    }
    Ok(out)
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
    let mine = Bounds::around(items.iter().map(&at), D::N);
    let boxes = gather_boxes(ranks, &[mine])?;
    Ok(send_lists::<D, T>(
        ranks.rank(),
        &boxes[0],
        domain,
        width,
        items,
        at,
    ))
}

/// Which of this rank's (`me`) `items` each rank `q` holds as ghosts: those within `width`
/// (m) of `boxes[q]` (through the periodic faces), as indices into `items` in their order.
fn send_lists<D: Dim, T>(
    me: usize,
    boxes: &[Bounds],
    domain: &Domain<D>,
    width: f64,
    items: &[T],
    at: impl Fn(&T) -> [f64; 3],
) -> Vec<Vec<u32>> {
    let mine = Bounds::around(items.iter().map(&at), D::N);
    let periods = periods(domain);
    let near: Vec<usize> = (0..boxes.len())
        .filter(|&q| q != me && !boxes[q].is_empty() && !mine.is_empty())
        .filter(|&q| mine.gap(&boxes[q], &periods, D::N) < width)
        .collect();
    let mut send = vec![Vec::<u32>::new(); boxes.len()];
    for (i, item) in items.iter().enumerate() {
        let x = at(item);
        for &q in &near {
            if boxes[q].distance(x, &periods, D::N) < width {
                send[q].push(i as u32);
            }
        }
    }
    send
}

/// The period of each axis of `domain` (`None`: not periodic).
fn periods<D: Dim>(domain: &Domain<D>) -> [Option<f64>; 3] {
    std::array::from_fn(|k| (k < D::N && domain.is_periodic(k)).then(|| domain.length(k)))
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
