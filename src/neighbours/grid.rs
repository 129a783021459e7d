use super::*;
use crate::dim::{Dim, Vector};
use crate::domain::Domain;
use rayon::prelude::*;

/// One block of the parallel neighbour build, kept between steps so no step allocates.
#[derive(Debug, Clone, Default)]
pub(super) struct Block {
    /// Neighbours per particle of the block.
    pub(super) counts: Vec<u32>,
    /// The neighbour dense indices in `list[..used]` (kept per block: the parallel build
    /// needs no concatenating copy). The rest is room the candidate scan writes into, kept
    /// initialised between steps so that no step copies or clears it.
    pub(super) list: Vec<u32>,
    /// Entries of `list` in use.
    pub(super) used: usize,
    /// Candidates tested.
    pub(super) tested: usize,
    /// The first coincident pair found.
    pub(super) same: Option<(u32, u32)>,
    /// Of a half build: the largest `(j - i) mod N` of the block's pairs.
    pub(super) reach: usize,
    /// Stencil of the current cell.
    pub(super) stencil: Vec<(u32, u32, [f64; 3])>,
}

/// Makes `list[used..used + more]` writable, growing `list` by at least a sixteenth and its
/// capacity exactly to its length (no amortised doubling: the lists are most of the memory a
/// step holds).
#[inline]
pub(super) fn room(list: &mut Vec<u32>, used: usize, more: usize) {
    if list.len() < used + more {
        let len = (used + more).max(list.len() + list.len() / 16);
        list.reserve_exact(len - list.len());
        list.resize(len, 0);
    }
}

/// `out[d] = from[order[d]]` for every `d`, in parallel chunks of the output: the copy of a
/// query-order array into cell order.
pub(super) fn gather<T: Copy + Send + Sync>(out: &mut [T], order: &[u32], from: &[T]) {
    out.par_chunks_mut(CHUNK)
        .zip(order.par_chunks(CHUNK))
        .for_each(|(out, order)| {
            for (o, &k) in out.iter_mut().zip(order) {
                *o = from[k as usize];
            }
        });
}

/// Cell grid geometry: the cells of the whole system (`count` per axis), of which the grid
/// stores the window `lo[k] .. lo[k] + span[k]` (cyclic along a periodic axis) that holds the
/// points. One process stores them all; a rank of a distributed run, whose list holds its
/// part of the system and a halo, only the cells around them, in the same global lattice so
/// that every neighbour comes in the one-rank order.
#[derive(Clone, Copy, Debug)]
pub(super) struct Grid {
    pub(super) origin: [f64; 3],
    pub(super) inv_size: [f64; 3],
    pub(super) count: [usize; 3],
    pub(super) periodic: [bool; 3],
    pub(super) lo: [usize; 3],
    pub(super) span: [usize; 3],
}

impl Grid {
    pub(super) fn new<D: Dim>(
        points: &[D::Vector],
        domain: &Domain<D>,
        radius: f64,
        frame: Option<&GridFrame>,
    ) -> Self {
        let local;
        let frame = match frame {
            Some(f) => f,
            None => {
                local = GridFrame::of::<D>(points);
                &local
            }
        };
        let mut g = Grid {
            origin: [0.0; 3],
            inv_size: [0.0; 3],
            count: [1; 3],
            periodic: [false; 3],
            lo: [0; 3],
            span: [1; 3],
        };
        // Cells of R and the 3^n stencil. Cells of R / 2 with the 5^n stencil test fewer
        // candidates (3D: 230 instead of 390 for 59 neighbours) but in shorter, more numerous
        // ranges, and measured slower (`examples/bench --neighbours`: 3D 706 against
        // 621 ns per particle; in 2D an earlier measurement found no gain either).
        let mut size = [radius; 3];
        let mut extent = [0.0f64; 3];
        #[allow(clippy::needless_range_loop)] // k indexes four arrays and the vectors
        for k in 0..D::N {
            if domain.is_periodic(k) {
                g.periodic[k] = true;
                g.origin[k] = domain.lower.get(k);
                extent[k] = domain.length(k);
            } else {
                let (lo, hi) = (frame.lower[k], frame.upper[k]);
                g.origin[k] = if lo.is_finite() { lo } else { 0.0 };
                extent[k] = if hi >= lo { hi - lo } else { 0.0 };
            }
        }
        // Keep the grid at most a few cells per particle: a sparse cloud gets wider cells
        // (any width >= R is correct with the 3^n stencil).
        let cap = (4 * frame.points + 64) as f64;
        let cells = |size: &[f64; 3]| -> f64 {
            (0..D::N)
                .map(|k| (extent[k] / size[k]).floor().max(1.0))
                .product()
        };
        let total = cells(&size);
        if total > cap {
            let scale = (total / cap).powf(1.0 / D::N as f64);
            for s in size.iter_mut().take(D::N) {
                *s *= scale;
            }
        }
        for k in 0..D::N {
            let n = if g.periodic[k] {
                (extent[k] / size[k]).floor().max(1.0) as usize
            } else {
                (extent[k] / size[k]).floor() as usize + 1
            };
            g.count[k] = n.max(1);
            g.inv_size[k] = if g.periodic[k] {
                g.count[k] as f64 / extent[k]
            } else {
                1.0 / size[k]
            };
        }
        g.span = g.count;
        if frame.points > points.len() {
            g.fit_window::<D>(points);
        }
        g
    }

    /// Shrinks the stored window to the cells that hold `points`: along an open axis from
    /// the first occupied cell to the last, along a periodic one the complement of the
    /// longest cyclic run of empty cells.
    pub(super) fn fit_window<D: Dim>(&mut self, points: &[D::Vector]) {
        let n = D::N;
        let count = self.count;
        let grid = *self;
        let empty = || -> [Vec<bool>; 3] { std::array::from_fn(|k| vec![false; count[k]]) };
        let occupied = points
            .par_chunks(CHUNK)
            .fold(empty, |mut occ, points| {
                for p in points {
                    let c = grid.coords(*p, n);
                    for k in 0..n {
                        occ[k][c[k]] = true;
                    }
                }
                occ
            })
            .reduce(empty, |mut a, b| {
                for (a, b) in a.iter_mut().zip(b) {
                    for (a, b) in a.iter_mut().zip(b) {
                        *a |= b;
                    }
                }
                a
            });
        for k in 0..n {
            let occ = &occupied[k];
            let m = count[k];
            let (lo, span) = if !self.periodic[k] {
                match (occ.iter().position(|&o| o), occ.iter().rposition(|&o| o)) {
                    (Some(a), Some(b)) => (a, b - a + 1),
                    _ => (0, m),
                }
            } else {
                // The longest cyclic run of empty cells: its end starts the window.
                let (mut best, mut best_end, mut run) = (0, 0, 0);
                for i in 0..2 * m {
                    if occ[i % m] {
                        run = 0;
                    } else {
                        run += 1;
                        if run > best {
                            (best, best_end) = (run.min(m), i % m);
                        }
                    }
                }
                if best == 0 || best >= m {
                    (0, m)
                } else {
                    ((best_end + 1) % m, m - best)
                }
            };
            self.lo[k] = lo;
            self.span[k] = span;
        }
    }

    /// The window coordinate along axis `k` of the global cell coordinate `x`, when the
    /// window holds it.
    #[inline]
    pub(super) fn local_on(&self, k: usize, x: usize) -> Option<usize> {
        let mut d = x.wrapping_sub(self.lo[k]);
        if self.periodic[k] && x < self.lo[k] {
            d = x + self.count[k] - self.lo[k];
        }
        (d < self.span[k]).then_some(d)
    }

    /// The window coordinates of the global cell `c`, when the window holds it.
    #[inline]
    pub(super) fn local(&self, c: [usize; 3], n: usize) -> Option<[usize; 3]> {
        let mut l = [0usize; 3];
        for k in 0..n {
            l[k] = self.local_on(k, c[k])?;
        }
        Some(l)
    }

    #[inline]
    pub(super) fn coords<V: Vector>(&self, p: V, n: usize) -> [usize; 3] {
        let mut c = [0usize; 3];
        for (k, ck) in c.iter_mut().enumerate().take(n) {
            // `as usize` truncates (and saturates below 0): floor for the non-negative values
            // that matter, without a libm call on baseline x86-64.
            let x = (p.get(k) - self.origin[k]) * self.inv_size[k];
            *ck = (x as usize).min(self.count[k] - 1);
        }
        c
    }

    /// The index in the stored window of the global cell `c`, which the window holds (every
    /// point's cell does).
    #[inline]
    pub(super) fn linear(&self, c: [usize; 3]) -> usize {
        let l = self.local(c, 3).unwrap_or_default();
        l[0] + self.span[0] * (l[1] + self.span[1] * l[2])
    }

    /// Cells stored.
    pub(super) fn total(&self) -> usize {
        self.span[0] * self.span[1] * self.span[2]
    }

    /// Whether every periodic axis has at least 3 cells: then the stencil cells are distinct
    /// and each carries the one periodic shift that turns its particles into the minimum
    /// images of the centre cell's neighbours.
    pub(super) fn shifts_exact(&self, n: usize) -> bool {
        (0..n).all(|k| !self.periodic[k] || self.count[k] >= 3)
    }

    /// The distinct cells around `c` as ranges of cells adjacent in cell order, in a fixed
    /// order: `(first, last, shift)`, the cells `first..=last` of one row along x whose
    /// particles' positions take the shift (m) to become images of the centre cell's
    /// neighbours (zero unless the cells lie across a periodic face).
    pub(super) fn stencil(
        &self,
        c: [usize; 3],
        n: usize,
        lengths: [f64; 3],
        out: &mut Vec<(u32, u32, [f64; 3])>,
    ) {
        out.clear();
        // Per axis up to three distinct (index, shift) entries.
        let mut axes = [[(0usize, 0.0f64); 3]; 3];
        let mut len = [1usize; 3];
        for k in 0..n {
            let m = self.count[k] as isize;
            let mut used = 0;
            for d in -1isize..=1 {
                let x = c[k] as isize + d;
                let entry = if self.periodic[k] {
                    let shift = if x < 0 {
                        -lengths[k]
                    } else if x >= m {
                        lengths[k]
                    } else {
                        0.0
                    };
                    (x.rem_euclid(m) as usize, shift)
                } else if x < 0 || x >= m {
                    continue;
                } else {
                    (x as usize, 0.0)
                };
                // A cell outside the stored window holds none of the points.
                if self.local_on(k, entry.0).is_none() {
                    continue;
                }
                if !axes[k][..used].iter().any(|e| e.0 == entry.0) {
                    axes[k][used] = entry;
                    used += 1;
                }
            }
            len[k] = used;
        }
        // Runs along x of cells adjacent in cell order with one shift: one range each.
        let mut runs = [(0usize, 0usize, 0.0f64); 3];
        let mut nruns = 0;
        for &(x, sx) in &axes[0][..len[0]] {
            match runs[..nruns].last_mut() {
                Some(run) if run.1 + 1 == x && run.2 == sx => run.1 = x,
                _ => {
                    runs[nruns] = (x, x, sx);
                    nruns += 1;
                }
            }
        }
        for &(z, sz) in &axes[2][..len[2]] {
            for &(y, sy) in &axes[1][..len[1]] {
                for &(lo, hi, sx) in &runs[..nruns] {
                    out.push((
                        self.linear([lo, y, z]) as u32,
                        self.linear([hi, y, z]) as u32,
                        [sx, sy, sz],
                    ));
                }
            }
        }
    }
}
