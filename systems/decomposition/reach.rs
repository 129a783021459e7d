//! The halo trimmed to reach: of the particles within the halo width of the box around
//! another rank's own, only those within that width of one of them.
//!
//! The box around a rank's particles reaches past them wherever they do not fill it to its
//! faces: along a cut, the box's face is the outermost particle, and the particles around it
//! lie up to half a spacing further in. A halo measured from the box takes a layer of
//! particles the rank's own never come within one support of; measured from the particles,
//! a halo one support `R` deep holds every neighbour a rank's particle can have (the lists of
//! a distributed run hold the pairs closer than `R`, with no skin), and nothing more. ecsph's
//! own: on the 3D Taylor-Green vortex at 64^3 on 8 ranks (32^3 cubes, `R = 3 dx`) the box
//! halo holds 65% of the owned particles, this one 57%.
//!
//! Each rank sends every other the positions of its candidates for it (its particles within
//! the width of the other's box: all of its particles that can be within the width of one of
//! the other's), one all-to-all, 8 bytes per coordinate; each then keeps of its own candidates
//! those within the width of one of those positions, found in a grid of cells one width wide.

use crate::dim::Dim;
use crate::distributed::{Ranks, from_bytes};
use crate::domain::Domain;
use crate::error::SphResult;
use bevy_ecs::entity::Entity;

/// The relative margin on the width: positions compared here and in the neighbour search
/// round differently through a periodic face, so a pair a hair inside `R` there is kept here.
const MARGIN: f64 = 1e-9;

/// A rank's candidates for one other rank: the fluid particles (`fluid[q]`, indices into
/// `fluid_at`) and the wall particles (`walls[q]`, into `walls_at`) within `width` of the
/// box around that rank's own.
pub(super) struct Candidates<'a> {
    pub fluid_at: &'a [(Entity, [f64; 3])],
    pub fluid: &'a mut [Vec<u32>],
    pub walls_at: &'a [(Entity, [f64; 3])],
    pub walls: &'a mut [Vec<u32>],
}

/// Keeps, of the candidates for each rank `q`, the fluid particles within `width` (m) of
/// one of `q`'s fluid or wall candidates for this rank, and the wall particles within `width`
/// of one of its fluid candidates (the walls are extrapolated from the fluid, the fluid reads
/// walls and fluid). `lower..upper` bounds this rank's candidates. One all-to-all: a
/// collective, every rank calls it. Returns the bytes sent.
pub(super) fn trim<D: Dim>(
    ranks: &Ranks,
    domain: &Domain<D>,
    width: f64,
    (lower, upper): ([f64; 3], [f64; 3]),
    c: Candidates<'_>,
) -> SphResult<usize> {
    let (me, size) = (ranks.rank(), ranks.size());
    let send: Vec<Vec<u8>> = (0..size)
        .map(|q| {
            if q == me || (c.fluid[q].is_empty() && c.walls[q].is_empty()) {
                return Vec::new();
            }
            let mut out =
                Vec::with_capacity(8 * (1 + D::N * (c.fluid[q].len() + c.walls[q].len())));
            out.extend((c.fluid[q].len() as u64).to_le_bytes());
            let points = c.fluid[q]
                .iter()
                .map(|&i| c.fluid_at[i as usize].1)
                .chain(c.walls[q].iter().map(|&i| c.walls_at[i as usize].1));
            for x in points {
                for v in &x[..D::N] {
                    out.extend(v.to_le_bytes());
                }
            }
            out
        })
        .collect();
    let bytes = send.iter().map(Vec::len).sum();
    let got = ranks.all_to_all(send)?;
    let reach = width * (1.0 + MARGIN);
    let periods: [Option<f64>; 3] =
        std::array::from_fn(|k| (k < D::N && domain.is_periodic(k)).then(|| domain.length(k)));
    for (q, message) in got.iter().enumerate() {
        if q == me || message.len() < 8 {
            // Nothing of `q` is within reach of this rank's box: no candidate for it stays.
            c.fluid[q].clear();
            c.walls[q].clear();
            continue;
        }
        let fluid = u64::from_le_bytes(message[..8].try_into().expect("8 bytes")) as usize;
        let values: Vec<f64> = from_bytes(&message[8..]).collect();
        let grid = Grid::new(
            values.chunks_exact(D::N).enumerate().map(|(k, v)| {
                let mut x = [0.0; 3];
                x[..D::N].copy_from_slice(v);
                (x, k < fluid)
            }),
            reach,
            D::N,
            &periods,
            (lower, upper),
        );
        let mut last = None;
        c.fluid[q].retain(|&i| grid.within(c.fluid_at[i as usize].1, false, &mut last));
        let mut last = None;
        c.walls[q].retain(|&i| grid.within(c.walls_at[i as usize].1, true, &mut last));
    }
    Ok(bytes)
}

/// Another rank's candidate positions, and their periodic images, that lie within `reach`
/// of this rank's box, sorted by cell of side `reach` in a dense block of cells around them
/// (unwrapped coordinates: an image lies outside the domain).
struct Grid {
    reach: f64,
    n: usize,
    /// The lower corner of the block and its cells per axis (1 past `n`).
    lower: [f64; 3],
    dims: [usize; 3],
    /// `start[c]..start[c + 1]`: the points of cell `c` (x fastest), their coordinates by
    /// axis (zeros past `n`) and whether each is a fluid particle.
    start: Vec<u32>,
    axes: [Vec<f64>; 3],
    fluid: Vec<bool>,
}

impl Grid {
    fn new(
        points: impl Iterator<Item = ([f64; 3], bool)>,
        reach: f64,
        n: usize,
        periods: &[Option<f64>; 3],
        (lower, upper): ([f64; 3], [f64; 3]),
    ) -> Self {
        let gap = |k: usize, y: f64| (lower[k] - y).max(y - upper[k]).max(0.0);
        let mut images: Vec<([f64; 3], bool)> = Vec::new();
        for (x, fluid) in points {
            // The shifts along each axis that bring `x` within reach of the box: an image
            // through each periodic face it is near (a box spanning most of a period is near
            // both), the point itself along an open axis.
            let mut shifts = [[0.0; 3]; 3];
            let mut counts = [1; 3];
            for k in 0..n {
                counts[k] = 0;
                let candidates: &[f64] = match periods[k] {
                    Some(l) => &[0.0, -l, l],
                    None => &[0.0],
                };
                for &s in candidates {
                    if gap(k, x[k] + s) < reach {
                        shifts[k][counts[k]] = s;
                        counts[k] += 1;
                    }
                }
            }
            for a in 0..counts[0] {
                for b in 0..counts[1] {
                    for c in 0..counts[2] {
                        let y = [
                            x[0] + shifts[0][a],
                            x[1] + shifts[1][b],
                            x[2] + shifts[2][c],
                        ];
                        images.push((y, fluid));
                    }
                }
            }
        }
        let mut low = [0.0; 3];
        let mut dims = [1; 3];
        if !images.is_empty() {
            for k in 0..n {
                let (lo, hi) = images
                    .iter()
                    .fold((f64::INFINITY, f64::NEG_INFINITY), |m, p| {
                        (m.0.min(p.0[k]), m.1.max(p.0[k]))
                    });
                low[k] = lo;
                dims[k] = ((hi - lo) / reach) as usize + 1;
            }
        }
        let mut grid = Grid {
            reach,
            n,
            lower: low,
            dims,
            start: Vec::new(),
            axes: Default::default(),
            fluid: Vec::with_capacity(images.len()),
        };
        // Counting sort by cell.
        let cells: Vec<usize> = images
            .iter()
            .map(|p| grid.index(grid.cell(p.0).expect("a point of the block")))
            .collect();
        let mut start = vec![0u32; dims.iter().product::<usize>() + 1];
        for &c in &cells {
            start[c + 1] += 1;
        }
        for c in 1..start.len() {
            start[c] += start[c - 1];
        }
        let mut next = start.clone();
        let mut order = vec![0usize; images.len()];
        for (i, &c) in cells.iter().enumerate() {
            order[next[c] as usize] = i;
            next[c] += 1;
        }
        for (k, axis) in grid.axes.iter_mut().enumerate() {
            axis.extend(order.iter().map(|&i| images[i].0[k]));
        }
        grid.fluid.extend(order.iter().map(|&i| images[i].1));
        grid.start = start;
        grid
    }

    /// The cell of `x` in the block, per axis (`None` past its cells and their neighbours).
    fn cell(&self, x: [f64; 3]) -> Option<[isize; 3]> {
        let mut c = [0isize; 3];
        for k in 0..self.n {
            let v = ((x[k] - self.lower[k]) / self.reach).floor();
            if !(v >= -1.0 && v <= self.dims[k] as f64) {
                return None;
            }
            c[k] = (v as isize).min(self.dims[k] as isize - 1);
        }
        Some(c)
    }

    fn index(&self, c: [isize; 3]) -> usize {
        (c[0] as usize) + self.dims[0] * (c[1] as usize + self.dims[1] * c[2] as usize)
    }

    /// Whether a point of the grid (a fluid one only, with `fluid_only`) lies within reach of
    /// `x`, a point of this rank's box. First the point `last` found for the candidate
    /// before (neighbours in memory are mostly neighbours in space), then the cell of `x`,
    /// then the cells around it.
    fn within(&self, x: [f64; 3], fluid_only: bool, last: &mut Option<usize>) -> bool {
        let Some(home) = self.cell(x) else {
            return false;
        };
        let r2 = self.reach * self.reach;
        let n = self.n;
        let [ax, ay, az] = &self.axes;
        if let Some(j) = *last {
            let d2 = (x[0] - ax[j]).powi(2) + (x[1] - ay[j]).powi(2) + (x[2] - az[j]).powi(2);
            if d2 < r2 {
                return true;
            }
        }
        // A cell's points in one pass without an early exit, which the compiler puts on the
        // vector lanes (the coordinates past `n` are zeros on both sides).
        let mut hit = |c: [isize; 3]| -> bool {
            let i = self.index(c);
            let (a, b) = (self.start[i] as usize, self.start[i + 1] as usize);
            let d2 = |j: usize| {
                (x[0] - ax[j]) * (x[0] - ax[j])
                    + (x[1] - ay[j]) * (x[1] - ay[j])
                    + (x[2] - az[j]) * (x[2] - az[j])
            };
            let found = if fluid_only {
                (a..b).find(|&j| self.fluid[j] && d2(j) < r2)
            } else if (a..b).fold(false, |hit, j| hit | (d2(j) < r2)) {
                (a..b).find(|&j| d2(j) < r2)
            } else {
                None
            };
            found.map(|j| *last = Some(j)).is_some()
        };
        let inside = |c: [isize; 3]| (0..n).all(|k| c[k] >= 0 && c[k] < self.dims[k] as isize);
        if inside(home) && hit(home) {
            return true;
        }
        // The distance from `x` to cell `j` along axis `k`: a neighbour cell farther than
        // reach (a corner, mostly) is not read.
        let gap = |k: usize, j: isize| {
            let lo = self.lower[k] + j as f64 * self.reach;
            (lo - x[k]).max(x[k] - (lo + self.reach)).max(0.0)
        };
        let span = |k: usize| if k < n { -1..=1 } else { 0..=0 };
        for a in span(0) {
            for b in span(1) {
                for c in span(2) {
                    let cell = [home[0] + a, home[1] + b, home[2] + c];
                    if (a, b, c) == (0, 0, 0) || !inside(cell) {
                        continue;
                    }
                    let g2: f64 = (0..n).map(|k| gap(k, cell[k]).powi(2)).sum();
                    if g2 < r2 && hit(cell) {
                        return true;
                    }
                }
            }
        }
        false
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_grid_finds_a_point_through_each_periodic_face_it_is_near() {
        let periods = [Some(1.0), None, None];
        // This rank's box spans most of the period in x: a point at x = 0.02 is near its
        // lower face directly and its upper face through x = 1.
        let bounds = ([0.05, 0.0, 0.0], [0.97, 1.0, 0.0]);
        let grid = Grid::new(
            [([0.02, 0.5, 0.0], true)].into_iter(),
            0.1,
            2,
            &periods,
            bounds,
        );
        assert!(grid.within([0.06, 0.5, 0.0], false, &mut None));
        assert!(
            grid.within([0.96, 0.5, 0.0], false, &mut None),
            "through x = 1"
        );
        assert!(!grid.within([0.5, 0.5, 0.0], false, &mut None));
        // Along the open axis y there is no image.
        assert!(!grid.within([0.06, 0.65, 0.0], false, &mut None));
        // A wall point serves the fluid's test only.
        let walls = Grid::new(
            [([0.02, 0.5, 0.0], false)].into_iter(),
            0.1,
            2,
            &periods,
            bounds,
        );
        assert!(walls.within([0.06, 0.5, 0.0], false, &mut None));
        assert!(!walls.within([0.06, 0.5, 0.0], true, &mut None));
    }

    #[test]
    fn the_test_is_the_strict_distance_with_the_margin() {
        let periods = [None; 3];
        let bounds = ([0.0; 3], [1.0; 3]);
        let grid = Grid::new(
            [([0.5, 0.5, 0.5], true)].into_iter(),
            0.1 * (1.0 + MARGIN),
            3,
            &periods,
            bounds,
        );
        assert!(grid.within([0.5, 0.5, 0.6 - 1e-12], false, &mut None));
        assert!(
            grid.within([0.5, 0.5, 0.6], false, &mut None),
            "inside the margin"
        );
        assert!(!grid.within([0.5, 0.5, 0.6 + 1e-6], false, &mut None));
        assert!(
            !grid.within([0.5, 0.6, 0.6], false, &mut None),
            "a corner of the cells' block"
        );
    }
}
