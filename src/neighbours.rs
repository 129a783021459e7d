//! The cell list and the CSR neighbour list the pair systems iterate.
//!
//! Each step the neighbour system bins the fluid particles into cells at least one support
//! radius wide, sorts them by cell with a stable counting sort (dense index = rank in cell
//! order) and lists, for every particle `i`, the `j != i` with `|r_ij| < R` in CSR form.
//! Pair loops then read positions and gathered fields as contiguous arrays in cell order,
//! which keeps neighbours close in memory. The order of every list is fixed by the cell
//! order and the stencil order, never by thread scheduling, so results do not depend on the
//! number of threads.
//!
//! A half list ([`NeighbourList::rebuild_half`]) stores each unordered pair once, for pair
//! passes that add each pair's terms to both particles ([`NeighbourList::par_scatter_lanes`]).

use crate::dim::{Dim, Vector};
use crate::resources::Domain;
use crate::simd::Lanes;
use bevy_ecs::prelude::Resource;
use rayon::prelude::*;

/// Particles per parallel block of the neighbour build; fixed, so that the output does not
/// depend on the thread count.
const BLOCK: usize = 512;

/// The shortest chunk of [`NeighbourList::par_scatter_lanes`] (particles).
const SCATTER_CHUNK: usize = 256;

/// The shortest run of the query order that the build's counting sort gives its own
/// histogram (particles): below it a second run costs more than it saves.
const SORT_RUN: usize = 16384;

/// An output shared by parallel tasks that write disjoint elements of it: a scatter pass's
/// chunks (disjoint windows) or the build's permutations (each element once).
#[derive(Clone, Copy)]
struct SyncPtr<T>(*mut T);
// SAFETY: it is dereferenced only where the writers' elements are disjoint: inside the window
// of a chunk (`Scatter::update`, `par_scatter_lanes`), or at the distinct slots of a
// permutation (`rebuild_with_walls`).
unsafe impl<T: Send> Send for SyncPtr<T> {}
unsafe impl<T: Send> Sync for SyncPtr<T> {}

impl<T> SyncPtr<T> {
    /// The pointer to element `i` (taking `self` whole, so that closures capture the
    /// `Sync` wrapper and not the raw pointer).
    #[inline(always)]
    fn at(self, i: usize) -> *mut T {
        self.0.wrapping_add(i)
    }
}

/// Write access of one chunk of a scatter pass: the chunk's particles and those of the next
/// chunk (mod `K`), where its half-list pairs land.
pub struct Scatter<'a, T> {
    ptr: SyncPtr<T>,
    n: usize,
    start: usize,
    span: usize,
    _out: std::marker::PhantomData<&'a mut [T]>,
}

impl<T> Scatter<'_, T> {
    /// `f(&mut out[j])`.
    ///
    /// # Panics
    /// If `j` lies outside this chunk's window (see [`NeighbourList::par_scatter_lanes`]).
    #[inline(always)]
    pub fn update(&mut self, j: usize, f: impl FnOnce(&mut T)) {
        let off = if j >= self.start {
            j - self.start
        } else {
            j + self.n - self.start
        };
        assert!(
            j < self.n && off < self.span,
            "scatter to {j} outside the chunk window"
        );
        // SAFETY: `j < n` is in bounds of the output, and inside this chunk's window, which no
        // chunk running at the same time shares; `&mut self` keeps the reference unique.
        f(unsafe { &mut *self.ptr.0.add(j) })
    }
}

/// A closure as a scalar [`ScatterLoop`](crate::simd::ScatterLoop) ([`NeighbourList::par_scatter`]).
struct ScalarScatter<F, T>(F, std::marker::PhantomData<fn() -> T>);

impl<T: Send + Copy + Default, F: Fn(usize, &mut Scatter<'_, T>) + Sync> crate::simd::ScatterLoop
    for ScalarScatter<F, T>
{
    type Out = T;
    const WIDE: bool = false;
    #[inline(always)]
    fn particle<L: crate::simd::Lanes>(&self, i: usize, out: &mut Scatter<'_, T>) {
        (self.0)(i, out)
    }
}

/// Particles per chunk of the per-particle parallel passes over the neighbour search's arrays
/// (the refresh's check and copy, the neighbour system's position check and dense indices).
pub(crate) const CHUNK: usize = 4096;

/// The cell-ordered particle arrays and the neighbour list of the current step.
#[derive(Resource, Debug, Clone)]
pub struct NeighbourList<D: Dim> {
    /// Positions in cell order (m).
    pub positions: Vec<D::Vector>,
    /// Particle ids in cell order.
    pub ids: Vec<u64>,
    /// `dense[k]`: the dense (cell-order) index of the `k`-th particle in query order.
    pub dense: Vec<u32>,
    /// `wall[d]`: whether the particle at dense index `d` is a wall particle (empty when the
    /// scene has none).
    pub wall: Vec<bool>,
    /// Number of wall particles in the list.
    pub walls: usize,
    /// `interior[d]`: whether the particle at dense index `d` is at least `R` from every
    /// periodic face, so that its separations need no minimum image.
    pub interior: Vec<bool>,
    /// CSR offsets over the whole list: particle `i` has `offsets[i+1] - offsets[i]`
    /// neighbours, stored in the block of `i` ([`of`](Self::of) reads them).
    pub offsets: Vec<u32>,
    /// Support radius the list was built for (m).
    pub radius: f64,
    /// The domain, for minimum-image separations.
    pub domain: Domain<D>,
    /// A pair of distinct particles at the same position (dense indices), if the last build
    /// found one: their pair direction `e_ij` is undefined.
    pub coincident: Option<(usize, usize)>,
    /// The bounds and point count of the whole system when this list holds only part of it
    /// (a rank of a distributed run): the cells are then those the whole system would get, so
    /// that every particle's neighbours come in the same order as on one rank, and the list
    /// stores only the window of them that holds its points ([`cells`](Self::cells)).
    /// `None`: the grid is fitted to the points given.
    pub frame: Option<GridFrame>,
    /// `ghost[d]`: whether the particle at dense index `d` is a [`Ghost`](crate::components::Ghost)
    /// (another rank's particle; empty when there are none), which has no list of its own
    /// ([`rebuild_with_ghosts`](Self::rebuild_with_ghosts)).
    pub ghost: Vec<bool>,
    /// Candidate pairs the last build tested (distance computations; the self pairs not
    /// counted): the build's work, against [`pair_count`](Self::pair_count) found.
    pub candidates: usize,
    /// Whether the last build stored each unordered pair once ([`rebuild_half`](Self::rebuild_half))
    /// instead of from both sides.
    half: bool,
    /// Of a half list: the largest `(j - i) mod N` over its pairs, which fixes the chunks of
    /// [`par_scatter_lanes`](Self::par_scatter_lanes).
    reach: usize,
    /// Builds since the list was created (each [`rebuild`](Self::rebuild)); with a skin
    /// ([`refresh`](Self::refresh)) fewer than the steps.
    pub builds: u64,
    /// Whether [`keep_anchor`](Self::keep_anchor) kept the last build's positions for
    /// [`refresh`](Self::refresh): they are `coords`, which only a build writes.
    anchored: bool,
    /// Per block of [`BLOCK`] particles: the CSR storage and the build's scratch.
    blocks: Vec<Block>,
    /// The positions by axis in cell order at the last build, for the candidate scan's lanes
    /// (and the anchors of [`refresh`](Self::refresh)).
    coords: [Vec<f64>; 3],
    cell_start: Vec<u32>,
    fill: Vec<u32>,
    order: Vec<u32>,
}

impl<D: Dim> Default for NeighbourList<D> {
    fn default() -> Self {
        Self {
            positions: Vec::new(),
            ids: Vec::new(),
            dense: Vec::new(),
            wall: Vec::new(),
            walls: 0,
            interior: Vec::new(),
            offsets: vec![0],
            radius: 0.0,
            domain: Domain::unbounded(),
            coincident: None,
            frame: None,
            ghost: Vec::new(),
            candidates: 0,
            half: false,
            reach: 0,
            builds: 0,
            anchored: false,
            blocks: Vec::new(),
            coords: Default::default(),
            cell_start: Vec::new(),
            fill: Vec::new(),
            order: Vec::new(),
        }
    }
}

/// The axis-aligned bounds (m) and the number of points of a whole system, of which a
/// [`NeighbourList`] may hold a part (see [`NeighbourList::frame`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GridFrame {
    /// Smallest coordinate per axis (m).
    pub lower: [f64; 3],
    /// Largest coordinate per axis (m).
    pub upper: [f64; 3],
    /// Number of points (fluid and wall).
    pub points: usize,
}

impl GridFrame {
    /// The bounds and count of `points`.
    pub fn of<D: Dim>(points: &[D::Vector]) -> Self {
        let none = || GridFrame {
            lower: [f64::INFINITY; 3],
            upper: [f64::NEG_INFINITY; 3],
            points: 0,
        };
        // `min` and `max` are exact, so the chunks' bounds merge to the same for any split.
        let merge = |mut f: GridFrame, g: GridFrame| {
            for k in 0..D::N {
                f.lower[k] = f.lower[k].min(g.lower[k]);
                f.upper[k] = f.upper[k].max(g.upper[k]);
            }
            f
        };
        let f = points
            .par_chunks(CHUNK)
            .map(|points| {
                let mut f = none();
                for p in points {
                    for k in 0..D::N {
                        f.lower[k] = f.lower[k].min(p.get(k));
                        f.upper[k] = f.upper[k].max(p.get(k));
                    }
                }
                f
            })
            .reduce(none, merge);
        GridFrame {
            points: points.len(),
            ..f
        }
    }
}

/// The heap memory of a [`NeighbourList`] by part ([`NeighbourList::memory`]), in bytes of
/// allocated capacity.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ListMemory {
    /// The stored pairs (one `u32` neighbour index each), their CSR offsets and per-block
    /// counts.
    pub pairs: usize,
    /// The room after the stored pairs that the branch-free candidate scan writes into (kept
    /// within a sixteenth of the pairs plus 1024 entries per block of 512 particles).
    pub room: usize,
    /// The cell-ordered particle arrays: positions (current), positions by axis (at the last
    /// build), ids and flags.
    pub particles: usize,
    /// The permutations and the grid: dense indices, the cell order, cell starts.
    pub ordering: usize,
}

impl ListMemory {
    /// All parts (bytes).
    pub fn total(&self) -> usize {
        self.pairs + self.room + self.particles + self.ordering
    }
}

/// One block of the parallel neighbour build, kept between steps so no step allocates.
#[derive(Debug, Clone, Default)]
struct Block {
    /// Neighbours per particle of the block.
    counts: Vec<u32>,
    /// The neighbour dense indices in `list[..used]` (kept per block: the parallel build
    /// needs no concatenating copy). The rest is room the candidate scan writes into, kept
    /// initialised between steps so that no step copies or clears it.
    list: Vec<u32>,
    /// Entries of `list` in use.
    used: usize,
    /// Candidates tested.
    tested: usize,
    /// The first coincident pair found.
    same: Option<(u32, u32)>,
    /// Of a half build: the largest `(j - i) mod N` of the block's pairs.
    reach: usize,
    /// Stencil of the current cell.
    stencil: Vec<(u32, u32, [f64; 3])>,
}

/// Makes `list[used..used + more]` writable, growing `list` by at least a sixteenth and its
/// capacity exactly to its length (no amortised doubling: the lists are most of the memory a
/// step holds).
#[inline]
fn room(list: &mut Vec<u32>, used: usize, more: usize) {
    if list.len() < used + more {
        let len = (used + more).max(list.len() + list.len() / 16);
        list.reserve_exact(len - list.len());
        list.resize(len, 0);
    }
}

/// `out[d] = from[order[d]]` for every `d`, in parallel chunks of the output: the copy of a
/// query-order array into cell order.
fn gather<T: Copy + Send + Sync>(out: &mut [T], order: &[u32], from: &[T]) {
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
struct Grid {
    origin: [f64; 3],
    inv_size: [f64; 3],
    count: [usize; 3],
    periodic: [bool; 3],
    lo: [usize; 3],
    span: [usize; 3],
}

impl Grid {
    fn new<D: Dim>(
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
        // ranges, and measured slower (`examples/bench.rs --neighbours`: 3D 706 against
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
    fn fit_window<D: Dim>(&mut self, points: &[D::Vector]) {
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
    fn local_on(&self, k: usize, x: usize) -> Option<usize> {
        let mut d = x.wrapping_sub(self.lo[k]);
        if self.periodic[k] && x < self.lo[k] {
            d = x + self.count[k] - self.lo[k];
        }
        (d < self.span[k]).then_some(d)
    }

    /// The window coordinates of the global cell `c`, when the window holds it.
    #[inline]
    fn local(&self, c: [usize; 3], n: usize) -> Option<[usize; 3]> {
        let mut l = [0usize; 3];
        for k in 0..n {
            l[k] = self.local_on(k, c[k])?;
        }
        Some(l)
    }

    #[inline]
    fn coords<V: Vector>(&self, p: V, n: usize) -> [usize; 3] {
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
    fn linear(&self, c: [usize; 3]) -> usize {
        let l = self.local(c, 3).unwrap_or_default();
        l[0] + self.span[0] * (l[1] + self.span[1] * l[2])
    }

    /// Cells stored.
    fn total(&self) -> usize {
        self.span[0] * self.span[1] * self.span[2]
    }

    /// Whether every periodic axis has at least 3 cells: then the stencil cells are distinct
    /// and each carries the one periodic shift that turns its particles into the minimum
    /// images of the centre cell's neighbours.
    fn shifts_exact(&self, n: usize) -> bool {
        (0..n).all(|k| !self.periodic[k] || self.count[k] >= 3)
    }

    /// The distinct cells around `c` as ranges of cells adjacent in cell order, in a fixed
    /// order: `(first, last, shift)`, the cells `first..=last` of one row along x whose
    /// particles' positions take the shift (m) to become images of the centre cell's
    /// neighbours (zero unless the cells lie across a periodic face).
    fn stencil(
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

/// For each 4-bit mask, its set bits' positions in increasing order, then the unset ones:
/// the lane order of a left-packing store.
const LEFT_PACK: [[u8; 4]; 16] = {
    let mut t = [[0u8; 4]; 16];
    let mut m = 0;
    while m < 16 {
        let mut at = 0;
        let mut k = 0;
        while k < 4 {
            if m >> k & 1 == 1 {
                t[m][at] = k as u8;
                at += 1;
            }
            k += 1;
        }
        k = 0;
        while k < 4 {
            if m >> k & 1 == 0 {
                t[m][at] = k as u8;
                at += 1;
            }
            k += 1;
        }
        m += 1;
    }
    t
};

/// The candidates `s..e` (dense indices) within `sqrt(r2)` of `qi`, written to the front of
/// `out` in order, four at a time in lanes over the axis arrays `coords`; returns their number
/// and whether one of them may coincide with `qi` (a squared distance below the smallest
/// normal `f64`: the caller looks for an exact zero).
///
/// Branch-free: every candidate is written and the count advances only for those inside
/// (about a third in 2D: a branch on it would be mispredicted often). Each squared distance
/// is `length_squared`'s, the same operations in the same order, so the list is the one the
/// one-at-a-time test gives.
#[inline(always)]
fn scan<L: Lanes>(
    qi: [f64; 3],
    dims: usize,
    coords: &[Vec<f64>; 3],
    (s, e): (usize, usize),
    r2: f64,
    out: &mut [u32],
) -> (usize, bool) {
    let out = &mut out[..e - s];
    let (mut cnt, mut maybe_same) = (0, 0u32);
    let (bound, tiny) = (L::splat(r2), L::splat(f64::MIN_POSITIVE));
    let q = qi.map(L::splat);
    let mut j = s;
    while j + 4 <= e {
        let d = q[0] - L::load(&coords[0][j..]);
        let mut d2 = d * d;
        for k in 1..dims {
            let d = q[k] - L::load(&coords[k][j..]);
            d2 = d2 + d * d;
        }
        let inside = d2.lt_mask(bound) as usize;
        maybe_same |= d2.lt_mask(tiny);
        // Left-packed: the inside lanes' indices first, in order, written as one 4-wide
        // store (`cnt <= j - s`, so the four slots lie within `out`); the count advances
        // by the number inside.
        let lanes = LEFT_PACK[inside];
        let base = j as u32;
        out[cnt..cnt + 4].copy_from_slice(&[0, 1, 2, 3].map(|k| base + lanes[k] as u32));
        cnt += inside.count_ones() as usize;
        j += 4;
    }
    while j < e {
        let d = qi[0] - coords[0][j];
        let mut d2 = d * d;
        for k in 1..dims {
            let d = qi[k] - coords[k][j];
            d2 += d * d;
        }
        out[cnt] = j as u32;
        cnt += (d2 < r2) as usize;
        maybe_same |= (d2 < f64::MIN_POSITIVE) as u32;
        j += 1;
    }
    (cnt, maybe_same != 0)
}

/// What the parallel neighbour build shares between its blocks.
struct BuildCtx<'a, D: Dim> {
    positions: &'a [D::Vector],
    coords: &'a [Vec<f64>; 3],
    cell_start: &'a [u32],
    domain: &'a Domain<D>,
    grid: Grid,
    exact: bool,
    lengths: [f64; 3],
    r2: f64,
    n: usize,
    half: bool,
    /// Per dense index: a ghost, which gets no list of its own (empty: none is).
    ghost: &'a [bool],
}

/// The half list's window of `i` among `n` particles: `j` is stored with `i` when
/// `0 < (j - i) mod n <= lim`, `lim = (n - 1) / 2`, plus `n / 2` for the first half of the
/// indices when `n` is even (the pairs at exactly half the ring, taken once from the lower
/// index). Every unordered pair is then stored exactly once, and with the cell order's
/// locality `j` lies close after `i` (modulo `n` across a periodic face).
#[inline(always)]
fn half_window(i: usize, n: usize) -> usize {
    (n - 1) / 2 + usize::from(n.is_multiple_of(2) && i < n / 2)
}

/// `(s, e)` cut to `i`'s half window `(i, i + lim]` (mod `n`): at most two ranges, the
/// second wrapping to the start of the order.
#[inline(always)]
fn cut_to_window((s, e): (usize, usize), i: usize, n: usize) -> [(usize, usize); 2] {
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
unsafe fn build_block_avx2<D: Dim>(ctx: &BuildCtx<'_, D>, b: usize, block: &mut Block) {
    build_block::<D, crate::simd::x86::Avx>(ctx, b, block)
}

/// The neighbours of block `b` of dense indices, scanning candidates four at a time in `L`.
#[inline(always)]
fn build_block<D: Dim, L: Lanes>(ctx: &BuildCtx<'_, D>, b: usize, block: &mut Block) {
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
    /// Cells the last build stored: the whole system's grid on one process, the window
    /// around a rank's points (its part and halo) when [`frame`](Self::frame) names a
    /// larger system.
    pub fn cells(&self) -> usize {
        self.cell_start.len().saturating_sub(1)
    }

    /// The heap memory the list holds, by part (allocated bytes).
    pub fn memory(&self) -> ListMemory {
        fn bytes<T>(v: &Vec<T>) -> usize {
            v.capacity() * std::mem::size_of::<T>()
        }
        let lists: usize = self.blocks.iter().map(|b| bytes(&b.list)).sum();
        let used: usize = self.blocks.iter().map(|b| b.used * 4).sum();
        ListMemory {
            pairs: used
                + bytes(&self.offsets)
                + self
                    .blocks
                    .iter()
                    .map(|b| bytes(&b.counts) + bytes(&b.stencil))
                    .sum::<usize>()
                + self.blocks.capacity() * std::mem::size_of::<Block>(),
            room: lists - used,
            particles: bytes(&self.positions)
                + self.coords.iter().map(bytes).sum::<usize>()
                + bytes(&self.ids)
                + bytes(&self.wall)
                + bytes(&self.interior)
                + bytes(&self.ghost),
            ordering: bytes(&self.dense)
                + bytes(&self.order)
                + bytes(&self.cell_start)
                + bytes(&self.fill),
        }
    }

    /// Number of particles.
    pub fn len(&self) -> usize {
        self.positions.len()
    }

    /// Whether the list is empty.
    pub fn is_empty(&self) -> bool {
        self.positions.is_empty()
    }

    /// Number of stored pairs (each unordered pair twice in a full list, once in a half list).
    pub fn pair_count(&self) -> usize {
        *self.offsets.last().unwrap_or(&0) as usize
    }

    /// The neighbours of dense index `i`.
    #[inline(always)]
    pub fn of(&self, i: usize) -> &[u32] {
        let b = i / BLOCK;
        let base = self.offsets[b * BLOCK];
        &self.blocks[b].list
            [(self.offsets[i] - base) as usize..(self.offsets[i + 1] - base) as usize]
    }

    /// `out[i] = f(i)` for every particle `i` in cell order, in parallel; the one shape of
    /// every pair loop. Each value depends on `i` alone, so the result is the same for any
    /// number of threads; `out`'s allocation is reused.
    #[inline]
    pub fn par_compute<T: Send + Copy + Default>(
        &self,
        out: &mut Vec<T>,
        f: impl Fn(usize) -> T + Sync,
    ) {
        self.full_list_only();
        out.clear();
        out.resize(self.len(), T::default());
        out.par_iter_mut()
            .enumerate()
            .with_min_len(256)
            .for_each(|(i, o)| *o = f(i));
    }

    /// `out[i] = p.particle(i)` for every particle `i` in cell order, in parallel, on the
    /// widest [`Lanes`] this machine has (AVX2 or the portable arrays,
    /// the same values bit for bit). Fixed blocks of particles, each value depending on `i`
    /// alone: the result is the same for any number of threads.
    pub fn par_compute_lanes<P: crate::simd::ParticleLoop>(&self, out: &mut Vec<P::Out>, p: &P) {
        self.full_list_only();
        out.clear();
        out.resize(self.len(), P::Out::default());
        let wide = P::WIDE && crate::simd::avx2();
        out.par_chunks_mut(256).enumerate().for_each(|(b, chunk)| {
            #[cfg(target_arch = "x86_64")]
            if wide {
                // SAFETY: `avx2()` detected AVX2 on this CPU.
                unsafe { crate::simd::avx2_block(p, b * 256, chunk) };
                return;
            }
            let _ = wide;
            crate::simd::portable_block(p, b * 256, chunk);
        });
    }

    /// A pass that gathers over each particle's neighbours needs them all.
    #[inline]
    fn full_list_only(&self) {
        assert!(
            !self.half,
            "this pair pass reads full neighbour lists, and the list stores each pair once \
             (HalfPairLoops): write it as a ScatterLoop (par_scatter_lanes) or leave HalfPairLoops out"
        );
    }

    /// The fixed chunks of dense indices [`par_scatter_lanes`](Self::par_scatter_lanes) runs:
    /// `K = N / max(reach, 256)` (at least 1) of nearly equal length, each at least the
    /// half list's reach long, so that a pair of a particle of chunk `k` lands in chunk `k`
    /// or `k + 1` (mod `K`); from 4 up, `K` is rounded down to a multiple of 4 (longer
    /// chunks), so that each of the two phases has an even number of chunks (two threads
    /// share them evenly: with 6 chunks, 3 per phase, one thread did two and the other one)
    /// and no chunk is left to run alone after them. They depend on the list alone, never
    /// on the thread count.
    pub fn scatter_chunks(&self) -> usize {
        let k = self.len() / self.reach.max(SCATTER_CHUNK);
        if k >= 4 { k - k % 4 } else { k.max(1) }
    }

    /// Runs `p.particle(i, out)` for every particle `i` of a half list
    /// ([`rebuild_half`](Self::rebuild_half)), where the call adds the terms of `i`'s stored
    /// pairs to both particles through `out`; `out` starts at `T::default()` per particle.
    ///
    /// Each pair stored once, and yet the same result for any number of threads: the
    /// particles are cut into the fixed [`scatter_chunks`](Self::scatter_chunks); chunk `k`
    /// writes only to chunks `k` and `k + 1` (mod `K`), so the even chunks run in parallel,
    /// then the odd ones (then the last, when `K` is odd), and every element receives its
    /// terms in one order fixed by the list: by chunk phase, then by `i`. The sums differ
    /// from a full list's in round-off only (another summation order).
    ///
    /// # Panics
    /// If the list is not a half list, or `p` writes to a particle outside its chunk's
    /// window (a particle that is neither `i` nor one of `i`'s stored neighbours can be).
    pub fn par_scatter_lanes<P: crate::simd::ScatterLoop>(&self, out: &mut Vec<P::Out>, p: &P) {
        assert!(
            self.half || self.pair_count() == 0,
            "par_scatter_lanes needs a half list (NeighbourList::rebuild_half)"
        );
        let n = self.len();
        out.clear();
        out.resize(n, P::Out::default());
        let k = self.scatter_chunks();
        let bound = |c: usize| c * n / k;
        let base = SyncPtr(out.as_mut_ptr());
        let wide = P::WIDE && crate::simd::avx2();
        let run = |c: usize| {
            let (start, end) = (bound(c), bound(c + 1));
            let next = (c + 1) % k;
            let span = if k == 1 {
                n
            } else {
                (end - start) + (bound(next + 1) - bound(next))
            };
            let mut s = Scatter {
                ptr: base,
                n,
                start,
                span,
                _out: std::marker::PhantomData,
            };
            #[cfg(target_arch = "x86_64")]
            if wide {
                // SAFETY: `avx2()` detected AVX2 on this CPU.
                unsafe { crate::simd::avx2_scatter(p, start..end, &mut s) };
                return;
            }
            let _ = wide;
            crate::simd::portable_scatter(p, start..end, &mut s);
        };
        if k == 1 {
            run(0);
            return;
        }
        // Chunks of one phase have disjoint windows (`k` and `k + 1`): the even chunks
        // (without the last when `K` is odd, whose window wraps to chunk 0), the odd ones,
        // then that last one.
        (0..k / 2).into_par_iter().for_each(|m| run(2 * m));
        (0..k / 2).into_par_iter().for_each(|m| run(2 * m + 1));
        if !k.is_multiple_of(2) {
            run(k - 1);
        }
    }

    /// [`par_scatter_lanes`](Self::par_scatter_lanes) for a scalar pair loop written as a
    /// closure: `f(i, out)` adds the terms of `i`'s stored pairs to `i` and to each neighbour
    /// `j` through `out` ([`Scatter::update`]). The same chunks and phases, so the same
    /// result for any number of threads.
    ///
    /// # Panics
    /// As [`par_scatter_lanes`](Self::par_scatter_lanes).
    pub fn par_scatter<T: Send + Copy + Default>(
        &self,
        out: &mut Vec<T>,
        f: impl Fn(usize, &mut Scatter<'_, T>) + Sync,
    ) {
        self.par_scatter_lanes(out, &ScalarScatter(f, std::marker::PhantomData));
    }

    /// Calls `f(acc, j, r_ij, r_ij^2)` for the neighbours of `i` four at a time, in list
    /// order: lane `k` of a call holds neighbour `4c + k`, `r_ij = r_i - r_j` its
    /// minimum-image separation (m) and `r_ij^2` (m^2) in lanes. The last call of a
    /// particle whose count is not a multiple of 4 is padded with `j = i`, `r_ij = 0` and
    /// `r_ij^2 = pad`: a caller passes a `pad` beyond the kernel's support (any `r^2 >= R^2`),
    /// where its kernel lanes are zero and the padded lanes add nothing.
    #[inline(always)]
    pub fn for_each_neighbour_x4<L: crate::simd::Lanes, A>(
        &self,
        i: usize,
        pad: f64,
        acc: &mut A,
        mut f: impl FnMut(&mut A, [usize; 4], [D::Vector; 4], L),
    ) {
        let pi = self.positions[i];
        let neighbours = self.of(i);
        let interior = self.interior[i];
        let sep = |j: usize| {
            if interior {
                pi - self.positions[j]
            } else {
                self.domain.separation(pi, self.positions[j])
            }
        };
        // One call site of `f`, so that it is inlined into the lanes' code.
        for c in neighbours.chunks(4) {
            let mut j = [i; 4];
            let mut rij = [D::Vector::ZERO; 4];
            let mut r2 = [pad; 4];
            if let [a, b, c, d] = *c {
                j = [a as usize, b as usize, c as usize, d as usize];
                rij = [sep(j[0]), sep(j[1]), sep(j[2]), sep(j[3])];
                r2 = [
                    rij[0].length_squared(),
                    rij[1].length_squared(),
                    rij[2].length_squared(),
                    rij[3].length_squared(),
                ];
            } else {
                for (k, &n) in c.iter().enumerate() {
                    j[k] = n as usize;
                    rij[k] = sep(j[k]);
                    r2[k] = rij[k].length_squared();
                }
            }
            f(acc, j, rij, L::from_array(r2));
        }
    }

    /// Minimum-image separation `r_i - r_j` of dense indices `i`, `j` (m).
    #[inline(always)]
    pub fn separation(&self, i: usize, j: usize) -> D::Vector {
        self.domain.separation(self.positions[i], self.positions[j])
    }

    /// Calls `f(j, r_ij)` for every neighbour `j` of `i` in list order, with the
    /// minimum-image separation `r_ij = r_i - r_j` (m): the loop of every pair system. A
    /// particle away from the periodic faces skips the minimum-image test (same values).
    #[inline(always)]
    pub fn for_each_neighbour(&self, i: usize, mut f: impl FnMut(usize, D::Vector)) {
        let pi = self.positions[i];
        let neighbours = self.of(i);
        if self.interior[i] {
            for &j in neighbours {
                let j = j as usize;
                f(j, pi - self.positions[j]);
            }
        } else {
            for &j in neighbours {
                let j = j as usize;
                f(j, self.domain.separation(pi, self.positions[j]));
            }
        }
    }

    /// [`for_each_neighbour`](Self::for_each_neighbour) two neighbours at a time:
    /// `two(acc, j, r_ij, |r_ij|^2)` for consecutive pairs of the list, `one(acc, j, r_ij,
    /// |r_ij|^2)` for the last one of an odd count and for every neighbour of a particle near
    /// a periodic face; both add to the caller's accumulator `acc`. The squared
    /// distances of a pair are computed lane by lane with exactly the operations of
    /// `length_squared`, so the compiler can put the two in one vector register (and the
    /// callers their `sqrt` and kernel), while each value stays the same bit for bit; callers
    /// add the two lanes in list order, so sums are unchanged too.
    #[inline(always)]
    pub fn for_each_neighbour_pair<A>(
        &self,
        i: usize,
        acc: &mut A,
        mut two: impl FnMut(&mut A, [usize; 2], [D::Vector; 2], [f64; 2]),
        mut one: impl FnMut(&mut A, usize, D::Vector, f64),
    ) {
        let pi = self.positions[i];
        let neighbours = self.of(i);
        if !self.interior[i] {
            for &j in neighbours {
                let j = j as usize;
                let rij = self.domain.separation(pi, self.positions[j]);
                one(acc, j, rij, rij.length_squared());
            }
            return;
        }
        let pairs = neighbours.chunks_exact(2);
        let rest = pairs.remainder();
        for c in pairs {
            let j = [c[0] as usize, c[1] as usize];
            let rij = [pi - self.positions[j[0]], pi - self.positions[j[1]]];
            let mut r2 = [0.0f64; 2];
            for k in 0..D::N {
                let d = [rij[0].get(k), rij[1].get(k)];
                r2 = [r2[0] + d[0] * d[0], r2[1] + d[1] * d[1]];
            }
            two(acc, j, rij, r2);
        }
        if let [j] = rest {
            let j = *j as usize;
            let rij = pi - self.positions[j];
            one(acc, j, rij, rij.length_squared());
        }
    }

    /// Whether the particle at dense index `i` is a wall particle.
    #[inline(always)]
    pub fn is_wall(&self, i: usize) -> bool {
        self.walls > 0 && self.wall[i]
    }

    /// Whether the particle at dense index `i` is a ghost (another rank's particle).
    #[inline(always)]
    pub fn is_ghost(&self, i: usize) -> bool {
        !self.ghost.is_empty() && self.ghost[i]
    }

    /// The dense (cell-order) index of the `k`-th point given to the last
    /// [`rebuild`](Self::rebuild).
    pub fn dense_of(&self, k: usize) -> usize {
        self.dense[k] as usize
    }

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

    /// Whether the list stores each pair once ([`rebuild_half`](Self::rebuild_half), or
    /// [`set_half`](Self::set_half) before a rebuild).
    pub fn is_half(&self) -> bool {
        self.half
    }

    /// Makes every later [`rebuild`](Self::rebuild) store each pair once (`true`) or from both
    /// sides (`false`, the default); the
    /// [`HalfPairLoops`](crate::systems::neighbours::HalfPairLoops) plugin sets it.
    pub fn set_half(&mut self, half: bool) {
        self.half = half;
    }

    /// Keeps the positions of the last build (`true`) for [`refresh`](Self::refresh), or
    /// drops them (`false`). Call after a build made with a radius above the kernel's.
    pub fn keep_anchor(&mut self, keep: bool) {
        self.anchored = keep;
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dim::{D2, D3};
    use crate::testing::SplitMix64;
    use glam::{DVec2, DVec3};

    fn brute<D: Dim>(points: &[D::Vector], domain: &Domain<D>, r: f64) -> Vec<Vec<usize>> {
        (0..points.len())
            .map(|i| {
                (0..points.len())
                    .filter(|&j| j != i && domain.separation(points[i], points[j]).length() < r)
                    .collect()
            })
            .collect()
    }

    fn check<D: Dim>(points: &[D::Vector], domain: &Domain<D>, r: f64) -> usize {
        let ids: Vec<u64> = (0..points.len() as u64).collect();
        let mut list = NeighbourList::<D>::default();
        list.rebuild(points, &ids, domain, r);
        let expect = brute(points, domain, r);
        let mut pairs = 0;
        for (k, want) in expect.iter().enumerate() {
            let i = list.dense[k] as usize;
            assert_eq!(list.ids[i], k as u64);
            let mut got: Vec<usize> = list
                .of(i)
                .iter()
                .map(|&j| list.ids[j as usize] as usize)
                .collect();
            // The list is in stencil order; compare as sets.
            got.sort_unstable();
            assert_eq!(&got, want, "neighbours of particle {k}");
            pairs += got.len();
        }
        pairs
    }

    #[test]
    fn matches_brute_force_in_a_periodic_box_2d() {
        let mut rng = SplitMix64::new(7);
        let pts: Vec<DVec2> = (0..600)
            .map(|_| DVec2::new(rng.uniform(), 2.0 * rng.uniform()))
            .collect();
        let domain = Domain::<D2>::periodic(DVec2::ZERO, DVec2::new(1.0, 2.0));
        // Enough pairs that wrap-around is exercised.
        assert!(check(&pts, &domain, 0.11) > 6000);
        // Small boxes: 2 and 3 cells per axis, where stencil cells repeat.
        check(&pts, &domain, 0.45);
        check(&pts, &domain, 0.3);
    }

    #[test]
    fn matches_brute_force_periodic_and_open_3d() {
        let mut rng = SplitMix64::new(11);
        let pts: Vec<DVec3> = (0..500)
            .map(|_| DVec3::new(rng.uniform(), rng.uniform(), rng.uniform()))
            .collect();
        let periodic = Domain::<D3>::periodic(DVec3::ZERO, DVec3::ONE);
        assert!(check(&pts, &periodic, 0.15) > 3000);
        let mut mixed = Domain::<D3>::bounded(DVec3::ZERO, DVec3::ONE);
        mixed.periodic = [true, false, true];
        check(&pts, &mixed, 0.2);
        check(&pts, &Domain::<D3>::unbounded(), 0.2);
    }

    /// A half list is the full list with each pair kept once, from the particle whose partner
    /// lies less than half the cell order ahead: the same neighbours in the same order, for
    /// exact stencils, repeated stencil cells (2 and 3 cells per periodic axis), open and mixed
    /// domains, and even and odd particle counts.
    #[test]
    fn half_lists_are_full_lists_with_each_pair_once() {
        fn check_half<D: Dim>(pts: &[D::Vector], domain: &Domain<D>, r: f64) {
            let ids: Vec<u64> = (0..pts.len() as u64).collect();
            let (mut full, mut half) =
                (NeighbourList::<D>::default(), NeighbourList::<D>::default());
            full.rebuild(pts, &ids, domain, r);
            half.rebuild_half(pts, &ids, domain, r);
            assert!(half.is_half() && !full.is_half());
            assert_eq!(full.ids, half.ids);
            let n = full.len();
            let mut reach = 0;
            for i in 0..n {
                let want: Vec<u32> = full
                    .of(i)
                    .iter()
                    .copied()
                    .filter(|&j| (j as usize + n - i) % n <= half_window(i, n))
                    .collect();
                assert_eq!(half.of(i), &want[..], "particle {i} of {n}");
                for &j in &want {
                    reach = reach.max((j as usize + n - i) % n);
                }
            }
            assert_eq!(2 * half.pair_count(), full.pair_count());
            assert_eq!(half.reach, reach);
            assert!(half.candidates < full.candidates);
        }
        let mut rng = SplitMix64::new(3);
        for count in [600, 601] {
            let pts: Vec<DVec2> = (0..count)
                .map(|_| DVec2::new(rng.uniform(), 2.0 * rng.uniform()))
                .collect();
            let domain = Domain::<D2>::periodic(DVec2::ZERO, DVec2::new(1.0, 2.0));
            for r in [0.11, 0.45, 0.3] {
                check_half::<D2>(&pts, &domain, r);
            }
            check_half::<D2>(&pts, &Domain::<D2>::unbounded(), 0.1);
        }
        let pts: Vec<DVec3> = (0..500)
            .map(|_| DVec3::new(rng.uniform(), rng.uniform(), rng.uniform()))
            .collect();
        check_half::<D3>(&pts, &Domain::<D3>::periodic(DVec3::ZERO, DVec3::ONE), 0.15);
        let mut mixed = Domain::<D3>::bounded(DVec3::ZERO, DVec3::ONE);
        mixed.periodic = [true, false, true];
        check_half::<D3>(&pts, &mixed, 0.2);
    }

    /// Each pair once, scattered to both particles, gives the full list's kernel sums to
    /// round-off, and the same bits on 1 and 3 threads and on either vector unit; a full list
    /// is refused.
    #[test]
    fn half_list_scatter_gives_the_full_sums_for_any_thread_count() {
        use crate::kernel::{Kernel, KernelEval, WendlandC2};
        use crate::systems::density::half_kernel_sums;
        let (nx, dx) = (150, 1.0 / 150.0);
        let mut pts = crate::testing::lattice::<D2>([nx, nx, 1], dx);
        crate::testing::perturb(&mut pts, 0.2 * dx, 9);
        let ids: Vec<u64> = (0..pts.len() as u64).collect();
        let domain = Domain::<D2>::periodic(DVec2::ZERO, DVec2::ONE);
        let h = 1.3 * dx;
        let r = h * WendlandC2::SUPPORT;
        let kern = KernelEval::<D2, WendlandC2>::new(h);
        let mut full = NeighbourList::<D2>::default();
        full.rebuild(&pts, &ids, &domain, r);
        let mut half = NeighbourList::<D2>::default();
        half.rebuild_half(&pts, &ids, &domain, r);
        assert!(half.scatter_chunks() >= 4, "{}", half.scatter_chunks());
        let want: Vec<f64> = (0..full.len())
            .map(|i| {
                let mut s = kern.w0();
                full.for_each_neighbour(i, |_, rij| s += kern.w(rij.length()));
                s
            })
            .collect();
        let run = |threads: usize, portable: bool| {
            crate::testing::on_threads(threads, portable, || {
                let mut out = Vec::new();
                half_kernel_sums::<D2, WendlandC2>(&half, h, &mut out);
                out
            })
        };
        let one = run(1, false);
        for (a, b) in one.iter().zip(&want) {
            assert!((a - b).abs() <= 1e-14 * b, "{a} vs {b}");
        }
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&one), bits(&run(3, false)));
        assert_eq!(bits(&one), bits(&run(2, true)));
        let refused = std::panic::catch_unwind(|| {
            half_kernel_sums::<D2, WendlandC2>(&full, h, &mut Vec::new())
        });
        assert!(refused.is_err());
    }

    /// The candidate scan on the AVX2 lanes and on the portable ones finds the same lists in
    /// the same order (and the coincident pair), in 2D and 3D.
    #[test]
    fn the_scan_is_the_same_on_every_vector_unit() {
        fn lists<D: Dim>(
            pts: &[D::Vector],
            domain: &Domain<D>,
            r: f64,
            portable: bool,
        ) -> (Vec<Vec<u32>>, Option<(usize, usize)>) {
            crate::simd::set_portable(portable);
            let ids: Vec<u64> = (0..pts.len() as u64).collect();
            let mut list = NeighbourList::<D>::default();
            list.rebuild(pts, &ids, domain, r);
            crate::simd::set_portable(false);
            (
                (0..list.len()).map(|i| list.of(i).to_vec()).collect(),
                list.coincident,
            )
        }
        let mut rng = SplitMix64::new(5);
        let mut p2: Vec<DVec2> = (0..3000)
            .map(|_| DVec2::new(rng.uniform(), rng.uniform()))
            .collect();
        p2.push(p2[17]);
        let d2 = Domain::<D2>::periodic(DVec2::ZERO, DVec2::ONE);
        let (a, ca) = lists::<D2>(&p2, &d2, 0.03, true);
        assert_eq!((a, ca), lists::<D2>(&p2, &d2, 0.03, false));
        assert!(ca.is_some());
        let p3: Vec<DVec3> = (0..3000)
            .map(|_| DVec3::new(rng.uniform(), rng.uniform(), rng.uniform()))
            .collect();
        let d3 = Domain::<D3>::periodic(DVec3::ZERO, DVec3::ONE);
        assert_eq!(
            lists::<D3>(&p3, &d3, 0.1, true),
            lists::<D3>(&p3, &d3, 0.1, false)
        );
    }

    /// The pair loops' separations: the interior fast path (no minimum image) gives exactly
    /// the minimum-image separation, for particles near the periodic faces and away from them.
    #[test]
    fn for_each_neighbour_gives_minimum_image_separations() {
        let mut rng = SplitMix64::new(5);
        let pts: Vec<DVec2> = (0..800)
            .map(|_| DVec2::new(rng.uniform(), rng.uniform()))
            .collect();
        let ids: Vec<u64> = (0..800).collect();
        let domain = Domain::<D2>::periodic(DVec2::ZERO, DVec2::ONE);
        let mut list = NeighbourList::<D2>::default();
        list.rebuild(&pts, &ids, &domain, 0.08);
        let (mut interior, mut pairs) = (0, 0);
        for i in 0..list.len() {
            interior += list.interior[i] as usize;
            let mut seen = Vec::new();
            list.for_each_neighbour(i, |j, rij| {
                assert_eq!(rij, domain.separation(list.positions[i], list.positions[j]));
                seen.push(j as u32);
                pairs += 1;
            });
            assert_eq!(seen, list.of(i));
        }
        assert!(
            interior > 400 && interior < 800,
            "{interior} interior particles"
        );
        assert_eq!(pairs, list.pair_count());
    }

    /// The two-at-a-time loop visits the same neighbours in the same order with the same
    /// separations and squared distances, bit for bit, near the periodic faces and away.
    #[test]
    fn neighbour_pairs_match_the_one_at_a_time_loop() {
        let mut rng = SplitMix64::new(9);
        for _ in 0..2 {
            let pts: Vec<DVec3> = (0..700)
                .map(|_| DVec3::new(rng.uniform(), rng.uniform(), rng.uniform()))
                .collect();
            let ids: Vec<u64> = (0..700).collect();
            let domain = Domain::<D3>::periodic(DVec3::ZERO, DVec3::ONE);
            let mut list = NeighbourList::<D3>::default();
            list.rebuild(&pts, &ids, &domain, 0.17);
            let (mut odd, mut even) = (0, 0);
            for i in 0..list.len() {
                let mut one = Vec::new();
                list.for_each_neighbour(i, |j, r| one.push((j, r, r.length_squared())));
                let mut two = Vec::new();
                list.for_each_neighbour_pair(
                    i,
                    &mut two,
                    |v, j, r, r2| {
                        v.push((j[0], r[0], r2[0]));
                        v.push((j[1], r[1], r2[1]));
                    },
                    |v, j, r, r2| v.push((j, r, r2)),
                );
                let bits = |v: &[(usize, DVec3, f64)]| -> Vec<(usize, [u64; 4])> {
                    v.iter()
                        .map(|(j, r, r2)| (*j, [r.x, r.y, r.z, *r2].map(f64::to_bits)))
                        .collect()
                };
                assert_eq!(bits(&one), bits(&two), "neighbours of {i}");
                if one.len() % 2 == 1 {
                    odd += 1
                } else {
                    even += 1
                }
            }
            assert!(odd > 50 && even > 50, "{odd} odd and {even} even counts");
        }
    }

    /// An `nx x nx` lattice in the periodic unit box, perturbed by `amplitude * dx`: points,
    /// ids, domain and spacing.
    fn perturbed_box(
        nx: usize,
        amplitude: f64,
        seed: u64,
    ) -> (Vec<DVec2>, Vec<u64>, Domain<D2>, f64) {
        let dx = 1.0 / nx as f64;
        let mut pts = crate::testing::lattice::<D2>([nx, nx, 1], dx);
        crate::testing::perturb(&mut pts, amplitude * dx, seed);
        let ids = (0..pts.len() as u64).collect();
        (
            pts,
            ids,
            Domain::<D2>::periodic(DVec2::ZERO, DVec2::ONE),
            dx,
        )
    }

    /// Verlet's criterion (Verlet 1967): a list built with `R + s` is kept while every
    /// particle moved less than `s / 2` since the build, and then holds every pair now closer
    /// than `R`; one particle beyond `s / 2`, or no anchor kept, means a rebuild.
    #[test]
    fn refresh_keeps_the_list_while_every_particle_moved_less_than_half_the_skin() {
        let (pts, ids, domain, dx) = perturbed_box(24, 0.2, 11);
        let (support, skin) = (2.6 * dx, 0.3 * dx);
        let mut list = NeighbourList::<D2>::default();
        list.rebuild(&pts, &ids, &domain, support + skin);
        assert!(
            !list.refresh(&pts, &ids, &domain, support + skin, support),
            "no anchor kept: rebuild"
        );
        list.keep_anchor(true);
        let mut rng = SplitMix64::new(12);
        let moved: Vec<DVec2> = pts
            .iter()
            .map(|&p| {
                let a = std::f64::consts::TAU * rng.uniform();
                p + 0.49 * skin * DVec2::new(a.cos(), a.sin())
            })
            .collect();
        assert!(list.refresh(&moved, &ids, &domain, support + skin, support));
        for (k, &p) in moved.iter().enumerate() {
            assert_eq!(list.positions[list.dense[k] as usize], p, "positions now");
        }
        let want = brute(&moved, &domain, support);
        for (k, want) in want.iter().enumerate() {
            let got: std::collections::HashSet<usize> = list
                .of(list.dense[k] as usize)
                .iter()
                .map(|&j| list.ids[j as usize] as usize)
                .collect();
            assert!(
                want.iter().all(|j| got.contains(j)),
                "pairs within R of {k}"
            );
        }
        // Checked against the build's positions, not the refreshed ones: the same moves
        // again add up to more than s / 2 for some particle.
        let twice: Vec<DVec2> = moved.iter().zip(&pts).map(|(&m, &p)| m + (m - p)).collect();
        assert!(!list.refresh(&twice, &ids, &domain, support + skin, support));
        let mut one = pts.clone();
        one[7] += DVec2::new(0.51 * skin, 0.0);
        assert!(!list.refresh(&one, &ids, &domain, support + skin, support));
        let mut swapped = ids.clone();
        swapped.swap(3, 4);
        assert!(!list.refresh(&pts, &swapped, &domain, support + skin, support));
    }

    /// The list's capacity follows its pairs: the scan's room stays within a sixteenth of the
    /// stored pairs plus 1024 entries per block, also after a build with fewer pairs.
    #[test]
    fn list_memory_follows_the_pairs() {
        let (pts, ids, domain, dx) = perturbed_box(64, 0.1, 13);
        let blocks = pts.len().div_ceil(BLOCK);
        let mut list = NeighbourList::<D2>::default();
        let mut last = usize::MAX;
        for r in [4.0 * dx, 2.6 * dx, 1.5 * dx] {
            list.rebuild(&pts, &ids, &domain, r);
            let m = list.memory();
            let pairs = 4 * list.pair_count();
            assert!(m.pairs >= pairs + 4 * pts.len(), "pairs and offsets");
            assert!(
                m.room <= pairs / 16 + 4 * 1024 * blocks,
                "room {} for {pairs} B of pairs",
                m.room
            );
            assert!(m.particles >= (2 * 16 + 8) * pts.len());
            assert!(m.total() < last, "fewer pairs, less memory");
            last = m.total();
        }
    }

    /// A list of part of a system, framed by the whole (a rank's part and halo), stores only
    /// the cells around its points, also when the part lies across a periodic face (the
    /// window wraps), and gives every point the neighbours, in the same order, that the
    /// whole system's list gives it.
    #[test]
    fn a_part_framed_by_the_whole_stores_its_window_and_keeps_the_order() {
        fn case<D: Dim>(domain: Domain<D>, r: f64, part: impl Fn(D::Vector) -> bool) {
            let mut rng = SplitMix64::new(11);
            let points: Vec<D::Vector> = (0..6000)
                .map(|_| {
                    let a: Vec<f64> = (0..D::N)
                        .map(|k| domain.lower.get(k) + rng.uniform() * domain.length(k))
                        .collect();
                    D::Vector::from_slice(&a)
                })
                .collect();
            let ids: Vec<u64> = (0..points.len() as u64).collect();
            let mut whole = NeighbourList::<D>::default();
            whole.rebuild(&points, &ids, &domain, r);
            let (mut mine, mut my_ids) = (Vec::new(), Vec::new());
            for (&p, &id) in points.iter().zip(&ids) {
                if part(p) {
                    mine.push(p);
                    my_ids.push(id);
                }
            }
            let mut list = NeighbourList::<D> {
                frame: Some(GridFrame::of::<D>(&points)),
                ..Default::default()
            };
            list.rebuild(&mine, &my_ids, &domain, r);
            assert!(
                2 * list.cells() < whole.cells(),
                "{} cells of {}",
                list.cells(),
                whole.cells()
            );
            let by_id = |l: &NeighbourList<D>, d: usize| -> Vec<u64> {
                l.of(d).iter().map(|&j| l.ids[j as usize]).collect()
            };
            let mut interior = 0;
            for d in 0..list.len() {
                let id = list.ids[d];
                let w = whole.dense[id as usize] as usize;
                let (got, want) = (by_id(&list, d), by_id(&whole, w));
                // A point within `r` of the part's edge misses the neighbours beyond it.
                if want.iter().all(|j| part(points[*j as usize])) {
                    assert_eq!(got, want, "point {id}");
                    interior += 1;
                }
            }
            assert!(interior > list.len() / 2, "{interior} of {}", list.len());
        }
        let periodic = Domain::<D2>::periodic(DVec2::ZERO, DVec2::ONE);
        // A band across the periodic face x = 0 = 1.
        case::<D2>(periodic.clone(), 0.03, |p| p.x < 0.15 || p.x > 0.85);
        case::<D2>(periodic, 0.03, |p| p.y > 0.3 && p.y < 0.6);
        let open = Domain::<D3>::bounded(DVec3::ZERO, DVec3::ONE);
        case::<D3>(open, 0.1, |p| p.z < 0.3 && p.x > 0.5);
        let mixed = Domain::<D3> {
            periodic: [true, false, true],
            ..Domain::bounded(DVec3::ZERO, DVec3::ONE)
        };
        case::<D3>(mixed, 0.1, |p| p.x > 0.7 || p.x < 0.1);
    }

    #[test]
    fn sparse_cloud_gets_a_bounded_grid() {
        // Two clusters far apart: the cell count must not explode.
        let mut pts: Vec<DVec2> = (0..50).map(|k| DVec2::new(k as f64 * 0.01, 0.0)).collect();
        pts.push(DVec2::new(1e9, 1e9));
        let n = check(&pts, &Domain::<D2>::unbounded(), 0.025);
        assert_eq!(
            n,
            2 * 49 + 2 * 48,
            "ordered pairs at distance 0.01 and 0.02"
        );
    }

    /// Everything a build writes, for comparing two builds.
    fn build_state<D: Dim>(l: &NeighbourList<D>) -> impl PartialEq + std::fmt::Debug + use<D> {
        let pairs: Vec<u32> = (0..l.len()).flat_map(|i| l.of(i).to_vec()).collect();
        (
            (
                l.positions.clone(),
                l.ids.clone(),
                l.dense.clone(),
                l.order.clone(),
            ),
            (
                l.interior.clone(),
                l.wall.clone(),
                l.walls,
                l.cell_start.clone(),
            ),
            (
                l.offsets.clone(),
                pairs,
                l.coincident,
                l.candidates,
                l.reach,
            ),
            l.coords.clone(),
        )
    }

    #[test]
    fn the_build_is_the_same_for_any_thread_count() {
        // Enough points for several runs of the parallel counting sort (`SORT_RUN`), and a
        // list rebuilt from more points than it now gets, against fresh builds.
        fn check<D: Dim>(pts: &[D::Vector], wall: &[bool], domain: &Domain<D>, r: f64) {
            let ids: Vec<u64> = (0..pts.len() as u64).map(|k| k * 7 % 1_000_003).collect();
            let build = |threads: usize, reuse: bool| {
                let pool = rayon::ThreadPoolBuilder::new()
                    .num_threads(threads)
                    .build()
                    .unwrap();
                let mut l = NeighbourList::<D>::default();
                l.set_half(true);
                pool.install(|| {
                    if reuse {
                        let more: Vec<D::Vector> = pts.iter().chain(pts).copied().collect();
                        let more_ids: Vec<u64> = (0..more.len() as u64).collect();
                        l.rebuild(&more, &more_ids, domain, r);
                    }
                    l.rebuild_with_walls(pts, &ids, wall, domain, r)
                });
                build_state(&l)
            };
            let one = build(1, false);
            for threads in [2, 3, 5] {
                assert_eq!(build(threads, false), one, "{threads} threads");
                assert_eq!(build(threads, true), one, "{threads} threads, reused list");
            }
            assert_eq!(build(1, true), one, "1 thread, reused list");
        }
        let mut rng = SplitMix64::new(11);
        let n2 = 4 * SORT_RUN + 123;
        let pts: Vec<DVec2> = (0..n2)
            .map(|_| DVec2::new(rng.uniform(), rng.uniform()))
            .collect();
        let domain = Domain::<D2>::periodic(DVec2::ZERO, DVec2::ONE);
        check::<D2>(&pts, &[], &domain, 0.012);
        let n3 = 3 * SORT_RUN + 45;
        let pts: Vec<DVec3> = (0..n3)
            .map(|_| DVec3::new(rng.uniform(), rng.uniform(), 0.5 * rng.uniform()))
            .collect();
        let wall: Vec<bool> = pts.iter().map(|p| p.z < 0.05).collect();
        let mut domain = Domain::<D3>::periodic(DVec3::ZERO, DVec3::ONE);
        domain.periodic = [true, false, false];
        check::<D3>(&pts, &wall, &domain, 0.04);
    }

    #[test]
    fn order_is_deterministic_and_cell_sorted() {
        let mut rng = SplitMix64::new(3);
        let pts: Vec<DVec2> = (0..2000)
            .map(|_| DVec2::new(rng.uniform(), rng.uniform()))
            .collect();
        let ids: Vec<u64> = (0..2000).collect();
        let domain = Domain::<D2>::periodic(DVec2::ZERO, DVec2::ONE);
        let mut a = NeighbourList::<D2>::default();
        a.rebuild(&pts, &ids, &domain, 0.05);
        let single = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap();
        let mut b = NeighbourList::<D2>::default();
        single.install(|| b.rebuild(&pts, &ids, &domain, 0.05));
        let all = |l: &NeighbourList<D2>| -> Vec<u32> {
            (0..l.len()).flat_map(|i| l.of(i).to_vec()).collect()
        };
        assert_eq!(all(&a), all(&b));
        assert_eq!(a.offsets, b.offsets);
        assert_eq!(a.dense, b.dense);
        // The same particles stored in another order give the same cell-ordered arrays.
        let rev_pts: Vec<DVec2> = pts.iter().rev().cloned().collect();
        let rev_ids: Vec<u64> = ids.iter().rev().cloned().collect();
        let mut c = NeighbourList::<D2>::default();
        c.rebuild(&rev_pts, &rev_ids, &domain, 0.05);
        assert_eq!(a.ids, c.ids);
        assert_eq!(a.positions, c.positions);
        assert_eq!(all(&a), all(&c));
    }
}
