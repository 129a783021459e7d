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
//!
//! The parts: the cell grid and the counting sort (`grid.rs`), the four-lane candidate scan
//! (`scan.rs`), the parallel CSR build, half lists and Verlet reuse (`build.rs`), the pair
//! loops over the list (`scatter.rs`), and the neighbour system with its plugins
//! ([`find_neighbours`], [`HalfPairLoops`], [`NeighbourSkin`]; `system.rs`).

mod build;
mod grid;
mod scan;
mod scatter;
mod system;
#[cfg(test)]
mod tests;

pub use crate::simd::Scatter;
use grid::Block;
pub use system::{
    HalfPairLoops, NEIGHBOUR_SKIN_KEY, NeighbourScratch, NeighbourSkin, PAIR_STORAGE_KEY,
    find_neighbours,
};

use crate::dim::{Dim, Vector};
use crate::domain::Domain;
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

    /// Whether the list stores each pair once ([`rebuild_half`](Self::rebuild_half), or
    /// [`set_half`](Self::set_half) before a rebuild).
    pub fn is_half(&self) -> bool {
        self.half
    }

    /// Makes every later [`rebuild`](Self::rebuild) store each pair once (`true`) or from both
    /// sides (`false`, the default); the
    /// [`HalfPairLoops`] plugin sets it.
    pub fn set_half(&mut self, half: bool) {
        self.half = half;
    }

    /// Keeps the positions of the last build (`true`) for [`refresh`](Self::refresh), or
    /// drops them (`false`). Call after a build made with a radius above the kernel's.
    pub fn keep_anchor(&mut self, keep: bool) {
        self.anchored = keep;
    }
}
