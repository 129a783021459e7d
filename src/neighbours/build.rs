use super::grid::{Block, Grid, gather, room};
use super::scan::scan;
use super::*;
use crate::dim::{Dim, Vector};
use crate::domain::Domain;
use crate::simd::Lanes;
use crate::simd::SyncPtr;
use rayon::prelude::*;

/// What the parallel neighbour build shares between its blocks.
pub(super) struct BuildCtx<'a, D: Dim> {
    pub(super) positions: &'a [D::Vector],
    pub(super) coords: &'a [Vec<f64>; 3],
    pub(super) cell_start: &'a [u32],
    pub(super) domain: &'a Domain<D>,
    pub(super) grid: Grid,
    pub(super) exact: bool,
    pub(super) lengths: [f64; 3],
    pub(super) r2: f64,
    pub(super) n: usize,
    pub(super) half: bool,
    /// Per dense index: a ghost, which gets no list of its own (empty: none is).
    pub(super) ghost: &'a [bool],
}

/// The half list's window of `i` among `n` particles: `j` is stored with `i` when
/// `0 < (j - i) mod n <= lim`, `lim = (n - 1) / 2`, plus `n / 2` for the first half of the
/// indices when `n` is even (the pairs at exactly half the ring, taken once from the lower
/// index). Every unordered pair is then stored exactly once, and with the cell order's
/// locality `j` lies close after `i` (modulo `n` across a periodic face).
#[inline(always)]
pub(super) fn half_window(i: usize, n: usize) -> usize {
    (n - 1) / 2 + usize::from(n.is_multiple_of(2) && i < n / 2)
}

/// `(s, e)` cut to `i`'s half window `(i, i + lim]` (mod `n`): at most two ranges, the
/// second wrapping to the start of the order.
#[inline(always)]
pub(super) fn cut_to_window((s, e): (usize, usize), i: usize, n: usize) -> [(usize, usize); 2] {
    let end = i + half_window(i, n) + 1;
    let clip = |(a, b): (usize, usize)| {
        let (a, b) = (a.max(s), b.min(e));
        if a < b { (a, b) } else { (e, e) }
    };
    [clip((i + 1, end.min(n))), clip((0, end.saturating_sub(n)))]
}

/// [`build_block`] on the AVX2 lanes.
///
/// # Safety
/// The CPU must support AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
pub(super) unsafe fn build_block_avx2<D: Dim>(ctx: &BuildCtx<'_, D>, b: usize, block: &mut Block) {
    build_block::<D, crate::simd::x86::Avx>(ctx, b, block)
}

/// The neighbours of block `b` of dense indices, scanning candidates four at a time in `L`.
#[inline(always)]
pub(super) fn build_block<D: Dim, L: Lanes>(ctx: &BuildCtx<'_, D>, b: usize, block: &mut Block) {
    let BuildCtx {
        positions,
        coords,
        cell_start,
        domain,
        grid,
        exact,
        lengths,
        r2,
        n,
        half,
        ghost,
    } = *ctx;
    let Block {
        counts,
        list,
        used,
        tested,
        same,
        reach,
        stencil,
    } = block;
    counts.clear();
    *used = 0;
    *tested = 0;
    *same = None;
    *reach = 0;
    let mut last_cell = u32::MAX;
    // The block's largest `(j - i) mod n` (half build), kept in a register.
    let mut far = 0usize;
    for i in b * BLOCK..((b + 1) * BLOCK).min(n) {
        if !ghost.is_empty() && ghost[i] {
            counts.push(0);
            continue;
        }
        let pi = positions[i];
        let c = grid.coords(pi, D::N);
        let lc = grid.linear(c) as u32;
        if lc != last_cell {
            grid.stencil(c, D::N, lengths, stencil);
            last_cell = lc;
        }
        let before = *used;
        for &(first, last, shift) in stencil.iter() {
            let (s, e) = (cell_start[first as usize], cell_start[last as usize + 1]);
            let shift = D::Vector::from_slice(&shift[..D::N]);
            if exact {
                let qi = pi - shift;
                // The particle itself lies in its own cell's range (zero shift):
                // scan around it rather than test `j != i` per candidate.
                let (s, e) = (s as usize, e as usize);
                let around = if half {
                    // The window starts after `i`: the particle itself is never in it.
                    cut_to_window((s, e), i, n)
                } else if shift == D::Vector::ZERO && (s..e).contains(&i) {
                    [(s, i), (i + 1, e)]
                } else {
                    [(s, e), (e, e)]
                };
                for (s, e) in around {
                    if s == e {
                        continue;
                    }
                    room(list, *used, e - s);
                    *tested += e - s;
                    let at = *used;
                    let q = [0, 1, 2].map(|k| if k < D::N { qi.get(k) } else { 0.0 });
                    let (cnt, maybe_same) =
                        scan::<L>(q, D::N, coords, (s, e), r2, &mut list[at..at + (e - s)]);
                    *used += cnt;
                    if half && cnt > 0 {
                        // Within a cut range `(j - i) mod n` grows with `j`: its last
                        // neighbour reaches furthest.
                        let j = list[*used - 1] as usize;
                        far = far.max(if j > i { j - i } else { j + n - i });
                    }
                    if maybe_same && same.is_none() {
                        let j = list[at..*used]
                            .iter()
                            .copied()
                            .find(|&j| (qi - positions[j as usize]).length_squared() == 0.0);
                        *same = j.map(|j| (i as u32, j));
                    }
                }
            } else {
                // A periodic axis with < 3 cells: stencil cells repeat, so the
                // shift is not unique; take the per-pair minimum image.
                room(list, *used, (e - s) as usize);
                let lim = half_window(i, n);
                for j in s..e {
                    if half && (j as usize + n - i) % n > lim {
                        continue;
                    }
                    *tested += 1;
                    let d2 = domain
                        .separation(pi, positions[j as usize])
                        .length_squared();
                    if d2 < r2 && j as usize != i {
                        list[*used] = j;
                        *used += 1;
                        if half {
                            far = far.max((j as usize + n - i) % n);
                        }
                        if d2 == 0.0 && same.is_none() {
                            *same = Some((i as u32, j));
                        }
                    }
                }
            }
        }
        counts.push((*used - before) as u32);
    }
    *reach = far;
    // Keep the room within a sixteenth (plus one particle's candidates) of this build's need:
    // counts change little between builds, and one dense build does not hold memory for good.
    if list.len() > *used + *used / 16 + 1024 {
        list.truncate(*used + *used / 32 + 512);
        list.shrink_to_fit();
    }
}

impl<D: Dim> NeighbourList<D> {
    /// [`rebuild`](Self::rebuild), but each unordered pair stored once, with the particle
    /// from which the other lies less than half the cell order ahead (modulo `N`): about
    /// half the candidates tested and half the pairs stored. For pair passes that add each
    /// pair's term to both particles with [`par_scatter_lanes`](Self::par_scatter_lanes)
    /// (the density and the fused force pass have such forms); the full-list passes refuse it.
    pub fn rebuild_half(
        &mut self,
        points: &[D::Vector],
        ids: &[u64],
        domain: &Domain<D>,
        radius: f64,
    ) {
        self.half = true;
        self.rebuild(points, ids, domain, radius);
    }

    /// Verlet's reuse of a list built with a skin (Verlet 1967, Phys. Rev. 159, 98): when
    /// the list was built with radius `R + s` ([`keep_anchor`](Self::keep_anchor) after the
    /// build), the same particles (`ids` in the same query order, no walls) are now at
    /// `points` and every one has moved less than `s / 2` since (minimum image), then every
    /// pair now closer than `support = R` is still in the list: `|r_ij| <= |r_ij^now| + 2
    /// max |dr| < R + s`. Then the list's positions become `points` (the pairs and their order
    /// stay; the pair loops' kernels vanish on the pairs now beyond `R`) and the call returns
    /// `true`; otherwise it changes nothing and returns `false` (rebuild).
    pub fn refresh(
        &mut self,
        points: &[D::Vector],
        ids: &[u64],
        domain: &Domain<D>,
        radius: f64,
        support: f64,
    ) -> bool {
        let n = points.len();
        let skin = radius - support;
        if !(skin > 0.0)
            || self.radius != radius
            || !self.anchored
            || self.coords[..D::N].iter().any(|c| c.len() != n)
            || self.dense.len() != n
            || self.order.len() != n
            || self.positions.len() != n
            || ids.len() != n
            || self.walls > 0
            || self.domain != *domain
        {
            return false;
        }
        // In chunks, each checked to its end: a parallel `all` over single particles pays
        // its short-circuit flag per particle (2-3x the check itself, measured).
        let (dense, own, coords) = (&self.dense, &self.ids, &self.coords);
        let anchor = |d: usize| {
            let mut a = [0.0; 3];
            for (k, c) in a.iter_mut().zip(coords).take(D::N) {
                *k = c[d];
            }
            D::Vector::from_slice(&a[..D::N])
        };
        let same = dense
            .par_chunks(CHUNK)
            .zip(points.par_chunks(CHUNK).zip(ids.par_chunks(CHUNK)))
            .all(|(dense, (points, ids))| {
                let mut ok = true;
                for ((&d, &p), &id) in dense.iter().zip(points).zip(ids) {
                    let d = d as usize;
                    ok &= own[d] == id
                        && 4.0 * domain.separation(p, anchor(d)).length_squared() < skin * skin;
                }
                ok
            });
        if !same {
            return false;
        }
        // The copy into cell order as a gather through `order` (dense -> query index), so
        // that it runs in parallel chunks of the output.
        gather(&mut self.positions, &self.order, points);
        true
    }

    /// Rebuilds the list for `points` (in query order), `ids` alongside, support radius `R`.
    /// Reuses its allocations.
    pub fn rebuild(&mut self, points: &[D::Vector], ids: &[u64], domain: &Domain<D>, radius: f64) {
        self.rebuild_with_walls(points, ids, &[], domain, radius);
    }

    /// [`rebuild`](Self::rebuild) for a scene with walls: `wall[k]` flags the `k`-th point
    /// (empty: none is a wall).
    pub fn rebuild_with_walls(
        &mut self,
        points: &[D::Vector],
        ids: &[u64],
        wall: &[bool],
        domain: &Domain<D>,
        radius: f64,
    ) {
        self.rebuild_with_ghosts(points, ids, wall, &[], domain, radius);
    }

    /// [`rebuild_with_walls`](Self::rebuild_with_walls) for a rank of a distributed run:
    /// `ghost[k]` flags the `k`-th point as a ghost (another rank's particle; empty: none is).
    /// A ghost appears in the lists of the other points within `R` but gets no list of its
    /// own: every value it carries is its owner's (the halo refreshes of
    /// [`crate::systems::decomposition`]), so a pair sum over its neighbourhood, which the
    /// halo cuts short, would be work thrown away. Full lists only.
    pub fn rebuild_with_ghosts(
        &mut self,
        points: &[D::Vector],
        ids: &[u64],
        wall: &[bool],
        ghost: &[bool],
        domain: &Domain<D>,
        radius: f64,
    ) {
        let n = points.len();
        let half = self.half;
        assert!(
            wall.is_empty() || wall.len() == n,
            "one wall flag per point"
        );
        assert!(
            ghost.is_empty() || ghost.len() == n,
            "one ghost flag per point"
        );
        assert!(
            !half || !ghost.iter().any(|&g| g),
            "a half list stores each pair once and cannot leave a ghost without a list"
        );
        self.radius = radius;
        self.domain = domain.clone();
        self.builds += 1;
        self.anchored = false;
        let grid = Grid::new::<D>(points, domain, radius, self.frame.as_ref());

        // Stable counting sort by cell, in `parts` contiguous runs of the query order: one
        // histogram per run, each run scattered from its own offsets within every cell, so
        // the result is that of one stable sort for any number of runs (threads). `dense`
        // holds each point's cell until it is overwritten with the dense indices (one buffer
        // of `n` less at the build's peak). The `resize`s below write only when `n` changed.
        let cells = grid.total();
        self.dense.resize(n, 0);
        self.dense
            .par_chunks_mut(CHUNK)
            .zip(points.par_chunks(CHUNK))
            .for_each(|(dense, points)| {
                for (c, p) in dense.iter_mut().zip(points) {
                    *c = grid.linear(grid.coords(*p, D::N)) as u32;
                }
            });
        let part = n.div_ceil(rayon::current_num_threads().min(n / SORT_RUN).max(1));
        let parts = n.div_ceil(part.max(1));
        self.fill.clear();
        self.fill.resize(parts * cells, 0);
        self.fill
            .par_chunks_mut(cells.max(1))
            .zip(self.dense.par_chunks(part.max(1)))
            .for_each(|(counts, dense)| {
                for &c in dense {
                    counts[c as usize] += 1;
                }
            });
        // Cell starts, and each run's first slot in every cell (runs in query order).
        self.cell_start.clear();
        self.cell_start.resize(cells + 1, 0);
        let mut acc = 0u32;
        for c in 0..cells {
            self.cell_start[c] = acc;
            for r in 0..parts {
                let slot = &mut self.fill[r * cells + c];
                (*slot, acc) = (acc, acc + *slot);
            }
        }
        self.cell_start[cells] = acc;
        // order[d] = query index of the particle at dense index d.
        self.order.resize(n, 0);
        let to = SyncPtr(self.order.as_mut_ptr());
        self.fill
            .par_chunks_mut(cells.max(1))
            .zip(self.dense.par_chunks(part.max(1)))
            .enumerate()
            .for_each(|(r, (slots, dense))| {
                for (k, &c) in dense.iter().enumerate() {
                    let d = &mut slots[c as usize];
                    // SAFETY: `d < n`; the slots of all runs and cells tile `0..n`, each run
                    // writes only its own slots, so no two writes meet.
                    unsafe { to.at(*d as usize).write((r * part + k) as u32) };
                    *d += 1;
                }
            });
        // By id within a cell, so that the order (and every pair sum) does not depend on the
        // order in which the particles happen to be stored, e.g. after a restart. In pieces
        // of whole cells of about `CHUNK` particles.
        let cell_start = &self.cell_start;
        let mut pieces = Vec::with_capacity(n / CHUNK + 1);
        let (mut rest, mut c0) = (&mut self.order[..], 0);
        while c0 < cells {
            let base = cell_start[c0] as usize;
            let c1 = c0
                + cell_start[c0 + 1..=cells].partition_point(|&s| (s as usize) < base + CHUNK)
                + 1;
            let c1 = c1.min(cells);
            let (piece, tail) = rest.split_at_mut(cell_start[c1] as usize - base);
            pieces.push((c0..c1, piece));
            (rest, c0) = (tail, c1);
        }
        pieces.into_par_iter().for_each(|(cs, piece)| {
            let base = cell_start[cs.start] as usize;
            for c in cs {
                let (s, e) = (
                    cell_start[c] as usize - base,
                    cell_start[c + 1] as usize - base,
                );
                if e - s > 1 {
                    piece[s..e].sort_unstable_by_key(|&k| ids[k as usize]);
                }
            }
        });
        // Gathers into cell order, and the inverse permutation.
        let order = &self.order;
        self.positions.resize(n, D::Vector::ZERO);
        gather(&mut self.positions, order, points);
        self.ids.resize(n, 0);
        gather(&mut self.ids, order, ids);
        let to = SyncPtr(self.dense.as_mut_ptr());
        order.par_chunks(CHUNK).enumerate().for_each(|(b, order)| {
            for (d, &k) in order.iter().enumerate() {
                // SAFETY: `order` is a permutation of `0..n`: each `k < n` is written once.
                unsafe { to.at(k as usize).write((b * CHUNK + d) as u32) };
            }
        });
        self.interior.resize(n, false);
        self.interior
            .par_chunks_mut(CHUNK)
            .zip(self.positions.par_chunks(CHUNK))
            .for_each(|(interior, positions)| {
                for (inside, p) in interior.iter_mut().zip(positions) {
                    *inside = (0..D::N).all(|k| {
                        !domain.is_periodic(k) || {
                            let (lo, hi) = (domain.lower.get(k), domain.upper.get(k));
                            p.get(k) >= lo + radius && p.get(k) < hi - radius
                        }
                    });
                }
            });
        self.wall.clear();
        self.walls = wall.par_iter().filter(|&&w| w).count();
        if self.walls > 0 {
            self.wall.resize(n, false);
            gather(&mut self.wall, order, wall);
        }
        self.ghost.clear();
        if ghost.iter().any(|&g| g) {
            self.ghost.resize(n, false);
            gather(&mut self.ghost, order, ghost);
        }

        // Neighbours per block of dense indices, in parallel; blocks are fixed-size so the
        // concatenation is the same for any number of threads.
        let nblocks = n.div_ceil(BLOCK);
        self.blocks.resize_with(nblocks, Default::default);
        let r2 = radius * radius;
        let exact = grid.shifts_exact(D::N);
        let lengths = [0, 1, 2].map(|k| {
            if k < D::N && domain.is_periodic(k) {
                domain.length(k)
            } else {
                0.0
            }
        });
        for (k, c) in self.coords.iter_mut().enumerate().take(D::N) {
            c.resize(n, 0.0);
            c.par_chunks_mut(CHUNK)
                .zip(self.positions.par_chunks(CHUNK))
                .for_each(|(c, positions)| {
                    for (x, p) in c.iter_mut().zip(positions) {
                        *x = p.get(k);
                    }
                });
        }
        let ctx = BuildCtx::<D> {
            positions: &self.positions,
            coords: &self.coords,
            cell_start: &self.cell_start,
            domain: &self.domain,
            grid,
            exact,
            lengths,
            r2,
            n,
            half,
            ghost: &self.ghost,
        };
        let wide = crate::simd::avx2();
        self.blocks
            .par_iter_mut()
            .enumerate()
            .for_each(|(b, block)| {
                #[cfg(target_arch = "x86_64")]
                if wide {
                    // SAFETY: `avx2()` detected AVX2 on this CPU.
                    unsafe { build_block_avx2(&ctx, b, block) };
                    return;
                }
                let _ = wide;
                build_block::<D, crate::simd::Portable>(&ctx, b, block);
            });
        self.coincident = self.blocks[..nblocks]
            .iter()
            .find_map(|b| b.same)
            .map(|(i, j)| (i as usize, j as usize));
        self.candidates = self.blocks[..nblocks].iter().map(|b| b.tested).sum();
        self.reach = self.blocks[..nblocks]
            .iter()
            .map(|b| b.reach)
            .max()
            .unwrap_or(0);
        // CSR offsets: each block's first offset from the blocks before it, then the blocks
        // in parallel.
        let mut acc = 0u32;
        let firsts: Vec<u32> = self.blocks[..nblocks]
            .iter()
            .map(|b| {
                debug_assert_eq!(b.used, b.counts.iter().map(|&c| c as usize).sum::<usize>());
                let first = acc;
                acc += b.used as u32;
                first
            })
            .collect();
        self.offsets.resize(n + 1, 0);
        self.offsets[1..]
            .par_chunks_mut(BLOCK)
            .zip(self.blocks[..nblocks].par_iter().zip(firsts))
            .for_each(|(offsets, (b, mut acc))| {
                for (o, &c) in offsets.iter_mut().zip(&b.counts) {
                    acc += c;
                    *o = acc;
                }
            });
    }
}
