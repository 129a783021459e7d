//! Neighbour search: rebuilds the cell-ordered [`NeighbourList`] and each particle's
//! [`DenseIndex`] every step, or, with a Verlet skin ([`NeighbourSkin`]), when the particles
//! have moved far enough since the last build.

use crate::clock::Clock;
use crate::components::{DenseIndex, Fluid, Ghost, ParticleId, Position, Wall};
use crate::dim::{Dim, Vector};
use crate::distributed::{Ranks, ranks_of};
use crate::domain::Domain;
use crate::error::{SphError, SphResult};
use crate::kernel::SmoothingKernel;
use crate::neighbours::{CHUNK, GridFrame, NeighbourList};
use crate::output::RunMetadata;
use crate::plugin::{Scene, SphPlugin};
use crate::schedule::RunStatus;
use crate::simulation::Simulation;
use bevy_ecs::prelude::*;
use rayon::prelude::*;

/// The run-metadata key of the neighbour list's pair storage (`"half"` with [`HalfPairLoops`]).
pub const PAIR_STORAGE_KEY: &str = "pair_storage";

/// Each pair once: the neighbour list stores every unordered pair once
/// ([`NeighbourList::rebuild_half`]) and the density and the fused pressure and dissipation
/// pass add each pair's terms to both particles ([`NeighbourList::par_scatter_lanes`]), so
/// that `|r_ij|`, `F(r_ij)` and the model term are computed once per pair instead of twice
/// and the build tests half the candidates. The results differ from the full lists' in
/// round-off only (another summation order) and are the same for any number of threads; the
/// pair forces are antisymmetric to the last bit. Measured speed: `BENCHMARKS.md`, "Round
/// five".
///
/// Each plugin states whether its pair systems have half-list forms
/// ([`SphPlugin::pair_lists`]); [`validate`](SphPlugin::validate) refuses a scene with one
/// that has not, with [`SphError::Incompatible`] naming it and why. The built-in passes with
/// half forms: summation density, the built-in pressure force and one dissipation model in
/// the fused pass (the default), and the Fickian particle shifting
/// ([`ParticleShifting`](crate::systems::shifting::ParticleShifting)); walls, the other
/// shifting methods, the continuity density, the fourth-moment correction and a domain
/// decomposition read full lists. A user's pair system added without a plugin that says so,
/// and that reads the list through [`NeighbourList::par_compute`] or
/// [`par_compute_lanes`](NeighbourList::par_compute_lanes), panics on a half list, naming it.
#[derive(Copy, Clone, Debug, Default)]
pub struct HalfPairLoops;

impl<D: Dim> SphPlugin<D> for HalfPairLoops {
    fn name(&self) -> &'static str {
        "half_pair_loops"
    }
    fn describe(&self, m: &mut RunMetadata) {
        m.set(PAIR_STORAGE_KEY, "half");
    }
    fn validate(&self, scene: &Scene<'_, D>) -> SphResult<()> {
        for p in scene.plugins() {
            let lists = p.pair_lists(scene);
            if !lists.half {
                return Err(SphError::Incompatible {
                    plugin: "HalfPairLoops",
                    other: p.name(),
                    reason: format!(
                        "it reads full neighbour lists only ({}); leave HalfPairLoops out of \
                         this scene",
                        lists.why
                    ),
                });
            }
        }
        Ok(())
    }
    fn build(&self, sim: &mut Simulation<D>) -> SphResult<()> {
        sim.world_mut()
            .resource_mut::<NeighbourList<D>>()
            .set_half(true);
        Ok(())
    }
}

/// A Verlet skin (Verlet 1967, Phys. Rev. 159, 98): the neighbour list is built with radius
/// `R (1 + skin)` and kept while every particle has moved less than half the skin `R skin / 2`
/// since its build ([`NeighbourList::refresh`]); the neighbour system then only copies the
/// new positions in. Every pair closer than `R` stays in the list, so the sums are the same
/// to round-off (the pairs come in the order of the last build; the extra pairs beyond `R`
/// add exact zeros, the kernels vanish there); the builds are fewer, the pair loops test
/// `(1 + skin)^d` as many pairs. The rebuild decision is a maximum over the particles, the same
/// for any number of threads. [`NeighbourList::builds`] counts the builds.
///
/// For fluid-only scenes: its [`validate`](SphPlugin::validate) refuses walls and domain
/// decompositions (their lists and exchanges are sized by `R`). A restarted run rebuilds at
/// its first step, so it equals the uninterrupted one to round-off, not bit for bit. A user's
/// pair system on such a list weights each pair by the kernel (or tests `|r_ij| < R`): the
/// list holds pairs up to `R (1 + skin)` apart.
#[derive(Resource, Copy, Clone, Debug, PartialEq)]
pub struct NeighbourSkin {
    /// The skin as a fraction of the kernel support `R` (dimensionless, in `(0, 1]`).
    pub skin: f64,
}

impl Default for NeighbourSkin {
    /// `skin = 0.1`: in 2D 21% more pairs tested in the pair loops, a build every few steps
    /// at the CFL time step.
    fn default() -> Self {
        Self { skin: 0.1 }
    }
}

/// The run-metadata key of the neighbour skin (fraction of `R`, [`NeighbourSkin`]).
pub const NEIGHBOUR_SKIN_KEY: &str = "neighbour_skin";

impl<D: Dim> SphPlugin<D> for NeighbourSkin {
    fn name(&self) -> &'static str {
        "neighbour_skin_verlet1967"
    }
    fn describe(&self, m: &mut RunMetadata) {
        m.set(NEIGHBOUR_SKIN_KEY, self.skin.to_string());
    }
    fn validate(&self, scene: &Scene<'_, D>) -> SphResult<()> {
        if !(self.skin > 0.0 && self.skin <= 1.0) {
            return Err(SphError::InvalidParameter {
                name: "NeighbourSkin::skin",
                value: self.skin,
                reason: "must be in (0, 1] (a fraction of the kernel support)",
            });
        }
        for p in scene.plugins() {
            let lists = p.pair_lists(scene);
            if !lists.skin {
                return Err(SphError::Incompatible {
                    plugin: "NeighbourSkin",
                    other: p.name(),
                    reason: format!(
                        "it needs lists built with the kernel support exactly ({}); leave \
                         NeighbourSkin out of this scene",
                        lists.why
                    ),
                });
            }
        }
        Ok(())
    }
    fn build(&self, sim: &mut Simulation<D>) -> SphResult<()> {
        sim.world_mut().insert_resource(*self);
        Ok(())
    }
}

/// Scratch of the neighbour system, kept between steps so no step allocates.
#[derive(Default)]
pub struct NeighbourScratch<D: Dim> {
    points: Vec<D::Vector>,
    ids: Vec<u64>,
    /// One flag per point, or empty where no point is a wall (ghost).
    wall: Vec<bool>,
    ghost: Vec<bool>,
    /// The query's particles as runs `(length, wall, ghost)` in query order.
    runs: Vec<(usize, bool, bool)>,
}

/// Bins the fluid and wall particles, sorts them by cell and lists the pairs within the
/// kernel support `R = support * h`. Fails (through [`RunStatus`]) on a non-finite position or
/// a particle outside a bounded domain.
///
/// In a distributed run ([`Ranks`]) the grid is the whole system's: its bounds and point
/// count (owned fluid and wall particles) are reduced over the ranks, so that the cells, and with them the order of every neighbour list, are those of
/// the one-rank run; the rank stores only the window of cells that holds its particles.
pub fn find_neighbours<D: Dim>(
    mut list: ResMut<NeighbourList<D>>,
    kernel: Res<SmoothingKernel>,
    domain: Res<Domain<D>>,
    clock: Res<Clock>,
    mut status: ResMut<RunStatus>,
    ranks: Option<Res<Ranks>>,
    decomposition: Option<Res<crate::systems::decomposition::Decomposition>>,
    skin: Option<Res<NeighbourSkin>>,
    mut particles: Query<
        (
            &Position<D>,
            &ParticleId,
            &mut DenseIndex,
            Has<Wall>,
            Has<Ghost>,
        ),
        Or<(With<Fluid>, With<Wall>)>,
    >,
    mut scratch: Local<NeighbourScratch<D>>,
) {
    let NeighbourScratch {
        points,
        ids,
        wall,
        ghost,
        runs,
    } = &mut *scratch;
    wall.clear();
    ghost.clear();
    runs.clear();
    // Every particle in one table of fluid (no walls, no ghosts: the common scene): the
    // list reads the table's own position and id columns, in query order, without a copy.
    let one_table = particles.contiguous_iter().ok().and_then(|mut tables| {
        match (tables.next(), tables.next()) {
            (Some((r, id, _, false, false)), None) => {
                Some((Position::<D>::as_vectors(r), ParticleId::as_u64s(id)))
            }
            _ => None,
        }
    });
    let (points, ids): (&[D::Vector], &[u64]) = if let Some(columns) = one_table {
        // The copies of another kind of scene are not kept for this one.
        *points = Vec::new();
        *ids = Vec::new();
        columns
    } else {
        points.clear();
        ids.clear();
        // The positions and ids in query order: table by table where the query is dense (a
        // stream of slices), entity by entity otherwise. The wall and ghost flags are
        // constant along a run of particles, so they are filled only for a scene that has
        // such particles.
        let mut run = |len: usize, is_wall: bool, is_ghost: bool| match runs.last_mut() {
            Some(last) if (last.1, last.2) == (is_wall, is_ghost) => last.0 += len,
            _ => runs.push((len, is_wall, is_ghost)),
        };
        match particles.contiguous_iter() {
            Ok(tables) => {
                for (r, id, _, is_wall, is_ghost) in tables {
                    points.extend(r.iter().map(|r| r.0));
                    ids.extend(id.iter().map(|id| id.0));
                    run(r.len(), is_wall, is_ghost);
                }
            }
            Err(_) => {
                for (r, id, _, is_wall, is_ghost) in &particles {
                    points.push(r.0);
                    ids.push(id.0);
                    run(1, is_wall, is_ghost);
                }
            }
        }
        (&points[..], &ids[..])
    };
    if runs.iter().any(|r| r.1) {
        wall.extend(
            runs.iter()
                .flat_map(|&(len, w, _)| std::iter::repeat_n(w, len)),
        );
    }
    if runs.iter().any(|r| r.2) {
        ghost.extend(
            runs.iter()
                .flat_map(|&(len, _, g)| std::iter::repeat_n(g, len)),
        );
    }
    // The first particle (in query order) that is non-finite or outside the domain, found in
    // parallel chunks.
    let inside = &*domain;
    let bad = |r: &D::Vector| !r.is_finite() || !inside.contains(*r);
    if let Some(c) = points
        .par_chunks(CHUNK)
        .position_first(|c| c.iter().any(bad))
    {
        let k = c * CHUNK + points[c * CHUNK..].iter().position(bad).unwrap_or(0);
        let (r, id) = (points[k], ids[k]);
        let position: Vec<f64> = (0..D::N).map(|k| r.get(k)).collect();
        status.fail(if r.is_finite() {
            SphError::OutsideDomain {
                step: clock.step,
                time: clock.time,
                id,
                position,
                lower: (0..D::N).map(|k| domain.lower.get(k)).collect(),
                upper: (0..D::N).map(|k| domain.upper.get(k)).collect(),
            }
        } else {
            SphError::NonFinite {
                step: clock.step,
                time: clock.time,
                id,
                position,
                quantity: "position",
                stage: "Neighbours",
                cause: "the position was already non-finite before the neighbour search (an earlier step or the initial state)".into(),
            }
        });
        return;
    }
    // Before the first exchange every rank holds the whole scene: nothing to reduce.
    let partitioned = decomposition.is_some_and(|d| d.started());
    let support = kernel.radius();
    let skinned = skin.filter(|_| wall.is_empty() && !partitioned);
    let radius = skinned
        .as_ref()
        .map_or(support, |s| support * (1.0 + s.skin));
    if skinned.is_some() && list.refresh(points, ids, &domain, radius, support) {
        // The same particles in the same order: the dense indices stand.
        return;
    }
    list.frame = None;
    if let Some(ranks) = ranks_of(ranks.as_deref()).filter(|_| partitioned) {
        // Bounds over everything present (ghosts are other ranks' owned particles), count of
        // the owned fluid and walls.
        let mut frame = GridFrame::of::<D>(points);
        let owned = points.len() - ghost.iter().filter(|&&g| g).count();
        let mut extremes = [0.0; 6];
        for k in 0..3 {
            extremes[k] = -frame.lower[k];
            extremes[3 + k] = frame.upper[k];
        }
        let mut count = [owned as f64];
        if let Err(e) = ranks.max(&mut extremes).and_then(|_| ranks.sum(&mut count)) {
            status.fail(e);
            return;
        }
        for k in 0..3 {
            frame.lower[k] = -extremes[k];
            frame.upper[k] = extremes[3 + k];
        }
        frame.points = count[0] as usize;
        list.frame = Some(frame);
    }
    list.rebuild_with_ghosts(points, ids, wall, ghost, &domain, radius);
    list.keep_anchor(skinned.is_some());
    if let Some((a, b)) = list.coincident {
        status.fail(SphError::CoincidentParticles {
            step: clock.step,
            time: clock.time,
            a: list.ids[a],
            b: list.ids[b],
            position: (0..D::N).map(|k| list.positions[a].get(k)).collect(),
        });
    }
    match particles.contiguous_iter_mut() {
        Ok(tables) => {
            let mut start = 0;
            for (_, _, mut dense, _, _) in tables {
                let new = &list.dense[start..start + dense.len()];
                start += dense.len();
                dense
                    .par_chunks_mut(CHUNK)
                    .zip(new.par_chunks(CHUNK))
                    .for_each(|(dense, new)| {
                        for (d, &n) in dense.iter_mut().zip(new) {
                            d.0 = n;
                        }
                    });
            }
        }
        Err(_) => {
            for ((_, _, mut dense, _, _), &d) in particles.iter_mut().zip(&list.dense) {
                dense.0 = d;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dim::D2;
    use crate::testing::LatticeWorld;
    use bevy_ecs::system::RunSystemOnce;
    use glam::DVec2;

    #[test]
    fn dense_index_is_a_permutation_and_lists_are_symmetric() {
        let mut world = LatticeWorld::<D2>::new([12, 9], 0.1, 1.3)
            .perturbed(0.2, 5)
            .build();
        world.run_system_once(find_neighbours::<D2>).unwrap();
        let dense: Vec<u32> = world
            .query::<&DenseIndex>()
            .iter(&world)
            .map(|d| d.0)
            .collect();
        let list = world.resource::<NeighbourList<D2>>();
        let mut seen = vec![false; list.len()];
        for d in dense.iter().map(|&d| DenseIndex(d)) {
            assert!(!seen[d.0 as usize]);
            seen[d.0 as usize] = true;
        }
        assert!(seen.iter().all(|&s| s));
        for i in 0..list.len() {
            for &j in list.of(i) {
                assert!(
                    list.of(j as usize).contains(&(i as u32)),
                    "pair ({i}, {j}) is one-sided"
                );
            }
        }
        // ~ pi (1.3 * 2)^2 = 21 neighbours on average at h/dx = 1.3.
        let mean = list.pair_count() as f64 / list.len() as f64;
        assert!((18.0..24.0).contains(&mean), "mean neighbour count {mean}");
    }

    /// The list read straight from one table's columns is the one gathered from several
    /// tables: the same cell order, positions, ids and pairs (only the dense indices' query
    /// order differs).
    #[test]
    fn the_list_does_not_depend_on_how_the_particles_are_stored() {
        #[derive(Component)]
        struct Tagged;
        let build = || {
            LatticeWorld::<D2>::new([17, 11], 0.1, 1.3)
                .perturbed(0.2, 9)
                .build()
        };
        let mut one = build();
        one.run_system_once(find_neighbours::<D2>).unwrap();
        let mut two = build();
        let every_third: Vec<Entity> = two
            .query_filtered::<(Entity, &ParticleId), With<Fluid>>()
            .iter(&two)
            .filter(|(_, id)| id.0 % 3 == 0)
            .map(|(e, _)| e)
            .collect();
        for e in every_third {
            two.entity_mut(e).insert(Tagged);
        }
        two.run_system_once(find_neighbours::<D2>).unwrap();
        let tables = |w: &World| {
            let fluid = w.components().component_id::<Fluid>().unwrap();
            w.archetypes()
                .iter()
                .filter(|a| !a.is_empty() && a.contains(fluid))
                .count()
        };
        assert_eq!((tables(&one), tables(&two)), (1, 2), "one table, then two");
        let (a, b) = (
            one.resource::<NeighbourList<D2>>(),
            two.resource::<NeighbourList<D2>>(),
        );
        assert_eq!(a.ids, b.ids);
        assert_eq!(a.positions, b.positions);
        assert_eq!(a.pair_count(), b.pair_count());
        for i in 0..a.len() {
            assert_eq!(a.of(i), b.of(i), "neighbours of {i}");
        }
        for w in [&mut one, &mut two] {
            let pairs: Vec<(u64, u32)> = w
                .query::<(&ParticleId, &DenseIndex)>()
                .iter(w)
                .map(|(id, d)| (id.0, d.0))
                .collect();
            let list = w.resource::<NeighbourList<D2>>();
            for (id, d) in pairs {
                assert_eq!(list.ids[d as usize], id, "dense index of particle {id}");
            }
        }
    }

    #[test]
    fn coincident_particles_are_reported() {
        let mut world = LatticeWorld::<D2>::new([4, 4], 0.1, 1.3).build();
        let ids: Vec<(Entity, u64)> = world
            .query::<(Entity, &ParticleId)>()
            .iter(&world)
            .map(|(e, id)| (e, id.0))
            .collect();
        let p = *world.get::<Position<D2>>(ids[5].0).unwrap();
        *world.get_mut::<Position<D2>>(ids[9].0).unwrap() = p;
        world.run_system_once(find_neighbours::<D2>).unwrap();
        let err = world.resource::<RunStatus>().error.clone().unwrap();
        let SphError::CoincidentParticles { a, b, .. } = err else {
            panic!("{err}")
        };
        let mut pair = [a, b];
        pair.sort();
        assert_eq!(pair, [ids[5].1.min(ids[9].1), ids[5].1.max(ids[9].1)]);
    }

    #[test]
    fn the_first_bad_position_in_query_order_is_reported_for_any_thread_count() {
        // 10 000 particles: three chunks of the parallel check, a bad position in the second
        // and one in the third.
        let mut world = LatticeWorld::<D2>::new([100, 100], 0.01, 1.3).build();
        let ids: Vec<u64> = world
            .query::<&ParticleId>()
            .iter(&world)
            .map(|id| id.0)
            .collect();
        let (first, second) = (ids[5000], ids[9000]);
        for (id, mut r) in world
            .query::<(&ParticleId, &mut Position<D2>)>()
            .iter_mut(&mut world)
        {
            if id.0 == first {
                r.0.y = f64::NAN;
            } else if id.0 == second {
                r.0.x = f64::INFINITY;
            }
        }
        for threads in [1, 2] {
            world.insert_resource(RunStatus::default());
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap()
                .install(|| world.run_system_once(find_neighbours::<D2>).unwrap());
            let err = world.resource::<RunStatus>().error.clone().unwrap();
            assert!(
                matches!(err, SphError::NonFinite { id, quantity: "position", .. } if id == first),
                "{threads} thread(s): {err}"
            );
        }
    }

    #[test]
    fn particle_outside_a_bounded_domain_is_reported() {
        let mut world = LatticeWorld::<D2>::new([4, 4], 0.1, 1.3).build();
        world.insert_resource(Domain::<D2>::bounded(DVec2::ZERO, DVec2::splat(0.3)));
        world.run_system_once(find_neighbours::<D2>).unwrap();
        let err = world.resource::<RunStatus>().error.clone().unwrap();
        assert!(matches!(err, SphError::OutsideDomain { .. }), "{err}");
        assert!(err.to_string().contains("outside the domain"));
    }
}
