//! Scene geometry helpers: fluid blocks and the wall layers around them, on one Cartesian
//! lattice of spacing `dx` (m) with particles at cell centres, so that fluid and wall
//! particles continue the same lattice across the wall surface.
//!
//! A wall surface lies on a face of the fluid box; its particles fill `layers` cells
//! behind it, enough to cover the kernel support: [`wall_layers_for`] gives
//! `ceil(R / dx)`.

use crate::dim::{Dim, Vector};
use crate::distributed::Ranks;
use crate::domain::Domain;
use crate::error::SphResult;
use crate::kernel::SmoothingKernel;
use crate::neighbours::{GridFrame, NeighbourList};
use crate::systems::decomposition::points::SpreadPoints;
use crate::systems::density::kernel_sums;
use crate::systems::shifting::lind2012::shift_sums;
use crate::with_kernel;
use std::ops::Range;

/// The cell centres of the box `[lower, upper]` (m) on a lattice of spacing `dx`, in x-fastest
/// order. Each extent is rounded to a whole number of cells.
pub fn fluid_block<D: Dim>(lower: D::Vector, upper: D::Vector, dx: f64) -> Vec<D::Vector> {
    fluid_block_range::<D>(lower, upper, dx, 0..usize::MAX)
}

/// The points of [`fluid_block`] whose indices lie in `range`: a rank's share of a scene
/// built per rank ([`Share`]), without the rest of the block.
pub fn fluid_block_range<D: Dim>(
    lower: D::Vector,
    upper: D::Vector,
    dx: f64,
    range: Range<usize>,
) -> Vec<D::Vector> {
    let n = cell_counts::<D>(lower, upper, dx);
    let lattice = lattice_range::<D>(n, dx, range);
    lattice.into_iter().map(|p| lower + p).collect()
}

/// The number of points of [`fluid_block`].
pub fn fluid_block_len<D: Dim>(lower: D::Vector, upper: D::Vector, dx: f64) -> usize {
    lattice_len::<D>(cell_counts::<D>(lower, upper, dx))
}

/// The number of wall layers that covers the kernel support: `ceil(R / dx)`.
pub fn wall_layers_for(kernel: &SmoothingKernel, dx: f64) -> usize {
    (kernel.radius() / dx - 1e-9).ceil().max(1.0) as usize
}

/// Which faces of a box carry a wall: `walled[k] = [lower face, upper face]` of axis `k`.
pub type Faces = [[bool; 2]; 3];

/// All faces of a box walled (a closed tank or cavity).
pub const CLOSED: Faces = [[true; 2]; 3];

/// The wall particles around the fluid box `[lower, upper]`: `layers` lattice cells behind
/// every walled face, corners and edges included (so a corner sees a full support). Faces
/// not walled are open (a free surface) or periodic; no wall particle lies beyond them.
pub fn wall_layers<D: Dim>(
    lower: D::Vector,
    upper: D::Vector,
    dx: f64,
    layers: usize,
    walled: Faces,
) -> Vec<D::Vector> {
    wall_layers_range::<D>(lower, upper, dx, layers, walled, 0..usize::MAX)
}

/// The points of [`wall_layers`] whose indices lie in `range` (a rank's [`Share`]), found
/// by walking the lattice without holding the others.
pub fn wall_layers_range<D: Dim>(
    lower: D::Vector,
    upper: D::Vector,
    dx: f64,
    layers: usize,
    walled: Faces,
    range: Range<usize>,
) -> Vec<D::Vector> {
    let (extend, keep) = wall_cells::<D>(lower, upper, dx, layers, walled);
    let mut out = Vec::new();
    lattice_cells::<D>(lower, upper, dx, extend, keep, |index, p| {
        if range.contains(&index) {
            out.push(p);
        }
        index + 1 < range.end
    });
    out
}

/// The number of points of [`wall_layers`].
pub fn wall_layers_len<D: Dim>(
    lower: D::Vector,
    upper: D::Vector,
    dx: f64,
    layers: usize,
    walled: Faces,
) -> usize {
    let (extend, keep) = wall_cells::<D>(lower, upper, dx, layers, walled);
    let mut count = 0;
    lattice_cells::<D>(lower, upper, dx, extend, keep, |_, _| {
        count += 1;
        true
    });
    count
}

/// The lattice extension behind each face of [`wall_layers`], and which cells it keeps.
fn wall_cells<D: Dim>(
    lower: D::Vector,
    upper: D::Vector,
    dx: f64,
    layers: usize,
    walled: Faces,
) -> ([[usize; 2]; 3], impl Fn([isize; 3]) -> bool) {
    let mut extend = [[0usize; 2]; 3];
    for k in 0..D::N {
        for side in 0..2 {
            if walled[k][side] {
                extend[k][side] = layers;
            }
        }
    }
    let n = cell_counts::<D>(lower, upper, dx);
    let keep = move |c: [isize; 3]| (0..D::N).any(|k| c[k] < 0 || c[k] >= n[k] as isize);
    (extend, keep)
}

fn cell_counts<D: Dim>(lower: D::Vector, upper: D::Vector, dx: f64) -> [usize; 3] {
    let mut n = [1usize; 3];
    for (k, nk) in n.iter_mut().enumerate().take(D::N) {
        *nk = ((upper.get(k) - lower.get(k)) / dx).round().max(0.0) as usize;
    }
    n
}

/// Walks the cell centres of the box `[lower, upper]` extended by `extend[k]` cells below
/// and above along each axis, x fastest, and hands each kept one to `visit(index, point)`
/// (`index` counting the kept cells), until `visit` returns false.
fn lattice_cells<D: Dim>(
    lower: D::Vector,
    upper: D::Vector,
    dx: f64,
    extend: [[usize; 2]; 3],
    keep: impl Fn([isize; 3]) -> bool,
    mut visit: impl FnMut(usize, D::Vector) -> bool,
) {
    let n = cell_counts::<D>(lower, upper, dx);
    let range = |k: usize| -> std::ops::Range<isize> {
        if k < D::N {
            -(extend[k][0] as isize)..(n[k] + extend[k][1]) as isize
        } else {
            0..1
        }
    };
    let mut index = 0;
    for z in range(2) {
        for y in range(1) {
            for x in range(0) {
                let c = [x, y, z];
                if !keep(c) {
                    continue;
                }
                let mut p = lower;
                for (k, &ck) in c.iter().enumerate().take(D::N) {
                    p.set(k, lower.get(k) + (ck as f64 + 0.5) * dx);
                }
                let more = visit(index, p);
                index += 1;
                if !more {
                    return;
                }
            }
        }
    }
}

/// Cell-centred points of a regular lattice: `counts[k]` points along axis `k`, spacing `dx`
/// (m), starting at `dx/2` (so the lattice tiles the periodic box `[0, counts * dx)`).
pub fn lattice<D: Dim>(counts: [usize; 3], dx: f64) -> Vec<D::Vector> {
    lattice_range::<D>(counts, dx, 0..lattice_len::<D>(counts))
}

/// The number of points of [`lattice`]`(counts, ..)`.
pub fn lattice_len<D: Dim>(counts: [usize; 3]) -> usize {
    counts[..D::N].iter().product()
}

/// The points of [`lattice`]`(counts, dx)` whose indices (x fastest) lie in `range`: a rank's
/// share of a scene built per rank ([`Share`]), without the rest of the lattice.
pub fn lattice_range<D: Dim>(counts: [usize; 3], dx: f64, range: Range<usize>) -> Vec<D::Vector> {
    let end = range.end.min(lattice_len::<D>(counts));
    let (nx, ny) = (counts[0].max(1), counts[1].max(1));
    (range.start.min(end)..end)
        .map(|index| {
            let (i, j, k) = (index % nx, index / nx % ny, index / (nx * ny));
            let c = [
                (i as f64 + 0.5) * dx,
                (j as f64 + 0.5) * dx,
                (k as f64 + 0.5) * dx,
            ];
            D::Vector::from_slice(&c[..D::N])
        })
        .collect()
}

/// A rank's share of a scene that every rank of a distributed run builds for itself
/// ([`Simulation::share`](crate::simulation::Simulation::share)): the contiguous range of a
/// generator's point indices `rank * total / ranks .. (rank + 1) * total / ranks`. The
/// domain decomposition's first exchange then sends each particle to the rank that owns its
/// part of space, so that no rank ever holds the whole scene; ids are the indices, as when
/// one rank builds it all.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Share {
    /// This rank.
    pub rank: usize,
    /// Number of ranks.
    pub ranks: usize,
}

impl Share {
    /// The whole scene (one rank).
    pub const WHOLE: Share = Share { rank: 0, ranks: 1 };

    /// The share of `rank` of `ranks` (a `rank` past the last is clamped to it).
    pub fn new(rank: usize, ranks: usize) -> Self {
        let ranks = ranks.max(1);
        Self {
            rank: rank.min(ranks - 1),
            ranks,
        }
    }

    /// This rank's indices of `total` points.
    pub fn range(&self, total: usize) -> Range<usize> {
        let at = |r: usize| (total as u128 * r as u128 / self.ranks as u128) as usize;
        at(self.rank)..at(self.rank + 1)
    }
}

/// A fluid block at rest in a tank (the box of the tank's fluid side): where a tank scene's
/// particles go, for [`spawn_tank`].
#[derive(Clone, Copy, Debug)]
pub struct Tank<D: Dim> {
    /// The fluid block `[lower, upper]` (m), a whole number of cells of `dx`.
    pub fluid: (D::Vector, D::Vector),
    /// The box whose faces carry the walls (m), and which faces do.
    pub walls: (D::Vector, D::Vector, Faces),
    /// Lattice spacing (m) and wall layers.
    pub dx: f64,
    /// See [`dx`](Self::dx).
    pub layers: usize,
    /// The wall body the walls belong to (`None`: fixed walls).
    pub body: Option<u32>,
}

/// Spawns this rank's share ([`Simulation::share`](crate::simulation::Simulation::share)) of
/// a tank's fluid at rest and of its walls, each generated alone, with the ids one rank gives
/// them (the fluid's indices, then the walls' after them); the first exchange of a
/// distributed run sends each particle to its owner. Returns the whole scene's particle
/// count.
pub fn spawn_tank<D: Dim>(sim: &mut crate::simulation::Simulation<D>, tank: &Tank<D>) -> usize {
    let share = sim.share();
    let (dx, (lower, upper)) = (tank.dx, tank.fluid);
    let fluid = fluid_block_len::<D>(lower, upper, dx);
    let range = share.range(fluid);
    let points = fluid_block_range::<D>(lower, upper, dx, range.clone());
    sim.spawn_fluid_from(range.start as u64, &points, dx, |_| D::Vector::ZERO);
    let (lower, upper, faces) = tank.walls;
    let walls = wall_layers_len::<D>(lower, upper, dx, tank.layers, faces);
    let range = share.range(walls);
    let points = wall_layers_range::<D>(lower, upper, dx, tank.layers, faces, range.clone());
    let first = (fluid + range.start) as u64;
    match tank.body {
        Some(body) => sim.spawn_wall_body_from(first, &points, dx, body),
        None => sim.spawn_walls_from(first, &points, dx, |_| D::Vector::ZERO),
    };
    fluid + walls
}

/// A 2D hexagonal lattice of spacing `dx` (m) with `nx` points per row and `ny` rows (even
/// for periodicity), rows `dx sqrt(3)/2` apart, odd rows shifted by `dx/2`.
pub fn hex_lattice(nx: usize, ny: usize, dx: f64) -> Vec<glam::DVec2> {
    let dy = dx * 3f64.sqrt() / 2.0;
    (0..ny)
        .flat_map(|j| {
            (0..nx).map(move |i| {
                let shift = if j % 2 == 1 { 0.5 } else { 0.0 };
                glam::DVec2::new((i as f64 + 0.25 + shift) * dx, (j as f64 + 0.5) * dy)
            })
        })
        .collect()
}

/// Relaxes `points` towards a uniform, isotropic arrangement (particle packing in the spirit
/// of Colagrossi et al. 2012, Comput. Phys. Commun. 183): `iterations` steps of
/// `r_i += D sum_j [1 + R (W_ij / W(dx))^4] F_ij r_ij V_j` (the Fickian shift of Lind et al.
/// 2012 with Sun et al.'s 2017 anti-clumping term, `R = 0.2`), `D = 0.05 h^2`, each move capped
/// at `0.1 dx`, `V_j = 1 / sum_k W_jk`. A regular lattice is a fixed point; start from a
/// perturbed one. Meant for periodic boxes, whose faces wrap: the points must lie inside
/// `domain`, and a free surface is not treated (its points drift outwards, down the
/// concentration gradient). Returns the relative spread (standard deviation over mean) of
/// `sum_j W_ij` after the last step (0 for no points).
///
/// The points' ids are their indices; [`relax_share`] is the same packing with the points
/// spread over the ranks of a distributed run, and gives the same positions bit for bit.
pub fn relax<D: Dim>(
    points: &mut [D::Vector],
    domain: &Domain<D>,
    kernel: &SmoothingKernel,
    dx: f64,
    iterations: usize,
) -> f64 {
    relax_share(points, 0, domain, kernel, dx, iterations, None)
        .expect("a packing on one process exchanges nothing and cannot fail")
}

/// [`relax`] of a point set spread over the ranks of a distributed run, each rank holding
/// only its share: `points` are this rank's, with ids `first_id..first_id + points.len()`
/// (the indices of the whole set, disjoint between ranks, as from
/// [`Share::range`]). Collective: every rank calls it with the same `domain`, `kernel`, `dx`
/// and `iterations`. The ranks first trade the points so that each holds a part of a
/// bisection of them all, and then, per iteration, the others' points within one kernel
/// support as ghosts (their positions, then their volumes `V_j`); at the end each point goes
/// back to the rank and the slot it came from. No rank holds more than its part and its halo.
///
/// Every point's neighbour sums run over the same neighbours in the same order on any
/// number of ranks and threads (full lists, cells of the whole set, ids in a cell in
/// ascending order), so the packed positions are those of one rank bit for bit; the returned
/// spread is reduced over the ranks and equal to round-off. `ranks: None` (or one rank) is
/// [`relax`] with ids from `first_id`.
pub fn relax_share<D: Dim>(
    points: &mut [D::Vector],
    first_id: u64,
    domain: &Domain<D>,
    kernel: &SmoothingKernel,
    dx: f64,
    iterations: usize,
    ranks: Option<&Ranks>,
) -> SphResult<f64> {
    let ranks = ranks.filter(|r| r.size() > 1);
    let ids: Vec<u64> = (first_id..).take(points.len()).collect();
    let mut set = match ranks {
        Some(r) => SpreadPoints::<D>::scatter(r, points, &ids)?,
        None => SpreadPoints::local(points.to_vec(), ids),
    };
    let packed = pack(&mut set, domain, kernel, dx, iterations, ranks);
    let packed = packed.and_then(|spread| set.gather_into(first_id, points).map(|_| spread));
    match ranks {
        // Every rank returns the same verdict.
        Some(r) => r.end_step(packed.as_ref().err()).and(packed),
        None => packed,
    }
}

/// The iterations of [`relax_share`] on a rank's points; returns the spread.
fn pack<D: Dim>(
    set: &mut SpreadPoints<D>,
    domain: &Domain<D>,
    kernel: &SmoothingKernel,
    dx: f64,
    iterations: usize,
    ranks: Option<&Ranks>,
) -> SphResult<f64> {
    let mut total = [set.owned as f64];
    if let Some(r) = ranks {
        r.sum(&mut total)?;
    }
    if total[0] == 0.0 {
        return Ok(0.0);
    }
    let mut list = NeighbourList::<D>::default();
    let (mut sums, mut vol, mut by_query, mut w_ref, mut delta) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let (h, radius) = (kernel.h, kernel.radius());
    let diffusion = 0.05 * h * h;
    let cap = 0.1 * dx;
    for it in 0..=iterations {
        set.halo(domain, radius)?;
        // The cells of the whole set: its bounds (min and max are exact) and count.
        let mut frame = GridFrame::of::<D>(set.own());
        if let Some(r) = ranks {
            let mut b: Vec<f64> = (0..3).map(|k| -frame.lower[k]).chain(frame.upper).collect();
            r.max(&mut b)?;
            frame.lower = std::array::from_fn(|k| -b[k]);
            frame.upper = std::array::from_fn(|k| b[3 + k]);
        }
        frame.points = total[0] as usize;
        list.frame = Some(frame);
        list.rebuild_with_ghosts(&set.points, &set.ids, &[], &set.ghost, domain, radius);
        with_kernel!(kernel.kind, K => kernel_sums::<D, K>(&list, h, &mut sums));
        if it == iterations {
            break;
        }
        // `V_j` of the ghosts from their owners, whose sums saw their whole neighbourhood.
        by_query.clear();
        by_query.extend((0..set.points.len()).map(|k| 1.0 / sums[list.dense_of(k)]));
        set.refresh(&mut by_query)?;
        vol.resize(by_query.len(), 0.0);
        for (k, &v) in by_query.iter().enumerate() {
            vol[list.dense_of(k)] = v;
        }
        with_kernel!(kernel.kind, K => shift_sums::<D, K>(&list, h, 0.2, &vol, &mut w_ref, &mut delta));
        for (k, p) in set.own_mut().iter_mut().enumerate() {
            let mut dr = delta[list.dense_of(k)] * diffusion;
            let len = dr.length();
            if len > cap {
                dr *= cap / len;
            }
            *p = domain.wrap(*p + dr);
        }
    }
    // The spread of the owned points' sums, reduced over the ranks.
    let own = |k: usize| sums[list.dense_of(k)];
    let mut acc = [(0..set.owned).map(own).sum::<f64>()];
    if let Some(r) = ranks {
        r.sum(&mut acc)?;
    }
    let mean = acc[0] / total[0];
    let mut var = [(0..set.owned).map(|k| (own(k) - mean).powi(2)).sum::<f64>()];
    if let Some(r) = ranks {
        r.sum(&mut var)?;
    }
    Ok((var[0] / total[0]).sqrt() / mean)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dim::{D2, D3};
    use crate::kernel::KernelKind;
    use glam::{DVec2, DVec3};

    /// A scene's shares of its fluid block and walls, built per rank, are the whole
    /// generator's points in order, cut where `Share::range` says, for 1 to 5 ranks; the
    /// counts are the whole lists' lengths, and the wall count is the shell's volume.
    #[test]
    fn shares_of_a_block_and_its_walls_tile_the_whole() {
        let (lo, hi, dx) = (DVec3::new(0.1, 0.0, -0.2), DVec3::new(0.7, 0.5, 0.2), 0.1);
        let faces = [[true, true], [true, false], [false, true]];
        let walls = wall_layers::<D3>(lo, hi, dx, 2, faces);
        let block = fluid_block::<D3>(lo, hi, dx);
        assert_eq!(block.len(), 6 * 5 * 4);
        assert_eq!(fluid_block_len::<D3>(lo, hi, dx), block.len());
        // (6 + 4) x (5 + 2) x (4 + 2) cells less the block's.
        assert_eq!(walls.len(), 10 * 7 * 6 - 120);
        assert_eq!(wall_layers_len::<D3>(lo, hi, dx, 2, faces), walls.len());
        for ranks in 1..=5 {
            let (mut w, mut b) = (Vec::new(), Vec::new());
            for rank in 0..ranks {
                let share = Share::new(rank, ranks);
                w.extend(wall_layers_range::<D3>(
                    lo,
                    hi,
                    dx,
                    2,
                    faces,
                    share.range(walls.len()),
                ));
                b.extend(fluid_block_range::<D3>(
                    lo,
                    hi,
                    dx,
                    share.range(block.len()),
                ));
            }
            assert_eq!(w, walls, "{ranks} ranks' walls");
            assert_eq!(b, block, "{ranks} ranks' blocks");
        }
        let flat = wall_layers::<D2>(DVec2::ZERO, DVec2::new(1.0, 0.5), 0.25, 1, CLOSED);
        assert_eq!(flat.len(), 6 * 4 - 8);
    }

    /// Packing: a regular lattice is a fixed point, and a lattice perturbed by half a spacing
    /// relaxes to a spread of `sum_j W_ij` an order of magnitude below its start, the same
    /// for any thread count.
    #[test]
    fn relax_makes_a_perturbed_lattice_uniform_and_keeps_a_lattice() {
        let dx = 1.0 / 24.0;
        let domain = Domain::<D2>::periodic(DVec2::ZERO, DVec2::ONE);
        let kernel = SmoothingKernel::new(KernelKind::WendlandC2, 2.0 * dx);
        let mut regular = lattice::<D2>([24, 24, 1], dx);
        let before = regular.clone();
        let spread = relax::<D2>(&mut regular, &domain, &kernel, dx, 20);
        let moved = regular
            .iter()
            .zip(&before)
            .map(|(a, b)| (*a - *b).length())
            .fold(0.0, f64::max);
        assert!(moved < 1e-12 * dx && spread < 1e-12, "{moved} {spread}");

        let mut points = before.clone();
        crate::testing::perturb(&mut points, 0.5 * dx, 3);
        for p in &mut points {
            *p = domain.wrap(*p);
        }
        let start = relax::<D2>(&mut points.clone(), &domain, &kernel, dx, 0);
        let end = relax::<D2>(&mut points, &domain, &kernel, dx, 500);
        eprintln!("spread of sum W: {start:.3e} -> {end:.3e}");
        // Measured 6.5e-2 -> 5.2e-3: an order of magnitude.
        assert!(end < 0.1 * start, "{start} -> {end}");
        // Thread-count independence of the packing itself.
        let mut again = before.clone();
        crate::testing::perturb(&mut again, 0.5 * dx, 3);
        for p in &mut again {
            *p = domain.wrap(*p);
        }
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap();
        pool.install(|| relax::<D2>(&mut again, &domain, &kernel, dx, 500));
        assert_eq!(again, points);
    }

    /// The packing spread over 2, 3 and 4 ranks (each rank given a contiguous share of the
    /// points, as a scene built per rank has) moves every point exactly as one rank does, in
    /// 2D and 3D; a rank with no points takes part.
    #[test]
    fn relax_share_packs_the_same_points_on_any_rank_count() {
        use crate::distributed::{Ranks, ThreadRanks};
        fn case<D: Dim>(counts: [usize; 3], iterations: usize) {
            let dx = 1.0 / counts[0] as f64;
            let upper = D::Vector::from_slice(&[1.0, 1.0, counts[2] as f64 * dx][..D::N]);
            let domain = Domain::<D>::periodic(D::Vector::ZERO, upper);
            let kernel = SmoothingKernel::new(KernelKind::WendlandC2, 2.0 * dx);
            let mut whole = lattice::<D>(counts, dx);
            crate::testing::perturb(&mut whole, 0.4 * dx, 7);
            for p in &mut whole {
                *p = domain.wrap(*p);
            }
            let mut one = whole.clone();
            let spread = relax::<D>(&mut one, &domain, &kernel, dx, iterations);
            assert!(spread > 0.0);
            for size in [2, 3, 4, 5] {
                let got = ThreadRanks::run(size, |comm| {
                    let ranks = Ranks::new(comm);
                    // The last rank gives no points when there are five.
                    let share = Share::new(ranks.rank(), size.min(4));
                    let range = if ranks.rank() < 4 {
                        share.range(whole.len())
                    } else {
                        0..0
                    };
                    let mut points = whole[range.clone()].to_vec();
                    let spread = relax_share::<D>(
                        &mut points,
                        range.start as u64,
                        &domain,
                        &kernel,
                        dx,
                        iterations,
                        Some(&ranks),
                    )
                    .unwrap();
                    (points, spread)
                });
                let packed: Vec<D::Vector> = got.iter().flat_map(|g| g.0.clone()).collect();
                assert!(packed == one, "{size} ranks moved the points differently");
                for (_, s) in &got {
                    assert!((s - spread).abs() <= 1e-12 * spread, "{s} against {spread}");
                }
            }
        }
        case::<D2>([20, 20, 1], 20);
        case::<D3>([9, 9, 9], 5);
    }

    /// Ranks that give overlapping id ranges get the same typed error on every rank.
    #[test]
    fn relax_share_refuses_overlapping_ids() {
        use crate::distributed::{Ranks, ThreadRanks};
        let dx = 0.1;
        let domain = Domain::<D2>::periodic(DVec2::ZERO, DVec2::ONE);
        let kernel = SmoothingKernel::new(KernelKind::WendlandC2, 2.0 * dx);
        let got = ThreadRanks::run(2, |comm| {
            let ranks = Ranks::new(comm);
            let mut points = lattice::<D2>([10, 10, 1], dx);
            // Both ranks claim ids 0..100.
            relax_share::<D2>(&mut points, 0, &domain, &kernel, dx, 2, Some(&ranks))
        });
        for g in got {
            let e = g.expect_err("overlapping ids");
            assert!(e.to_string().contains("id"), "{e}");
        }
    }

    #[test]
    fn tank_walls_surround_the_fluid_and_leave_the_top_open() {
        let dx = 0.1;
        let (lo, hi) = (DVec2::ZERO, DVec2::new(2.0, 1.0));
        let fluid = fluid_block::<D2>(lo, hi, dx);
        assert_eq!(fluid.len(), 20 * 10);
        let walls = wall_layers::<D2>(lo, hi, dx, 3, [[true, true], [true, false], [false; 2]]);
        // Two side walls 3 x 10 plus a floor 3 x (20 + 6).
        assert_eq!(walls.len(), 2 * 3 * 10 + 3 * 26);
        for w in &walls {
            assert!(
                w.x < 0.0 || w.x > 2.0 || w.y < 0.0,
                "{w} is inside the fluid box"
            );
            assert!(w.y < 1.0, "{w} is above the open top");
        }
        // No wall particle coincides with a fluid one: the lattices interleave exactly.
        let min = walls
            .iter()
            .flat_map(|w| fluid.iter().map(move |f| (*w - *f).length()))
            .fold(f64::INFINITY, f64::min);
        assert!((min - dx).abs() < 1e-12, "{min}");
        let k = SmoothingKernel::new(KernelKind::WendlandC2, 1.3 * dx);
        assert_eq!(wall_layers_for(&k, dx), 3);
        let k = SmoothingKernel::new(KernelKind::WendlandC2, 1.5 * dx);
        assert_eq!(wall_layers_for(&k, dx), 3);
    }

    #[test]
    fn closed_box_in_3d() {
        let walls = wall_layers::<D3>(DVec3::ZERO, DVec3::ONE, 0.25, 2, CLOSED);
        assert_eq!(walls.len(), 8usize.pow(3) - 4usize.pow(3));
    }
}
