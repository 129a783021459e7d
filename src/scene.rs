//! Scene geometry helpers: fluid blocks and the wall layers around them, on one Cartesian
//! lattice of spacing `dx` (m) with particles at cell centres, so that fluid and wall
//! particles continue the same lattice across the wall surface.
//!
//! A wall surface lies on a face of the fluid box; its particles fill `layers` cells
//! behind it, enough to cover the kernel support: [`wall_layers_for`] gives
//! `ceil(R / dx)`.

use crate::dim::{Dim, Vector};
use crate::kernel::SmoothingKernel;

/// The cell centres of the box `[lower, upper]` (m) on a lattice of spacing `dx`, in x-fastest
/// order. Each extent is rounded to a whole number of cells.
pub fn fluid_block<D: Dim>(lower: D::Vector, upper: D::Vector, dx: f64) -> Vec<D::Vector> {
    lattice_cells::<D>(lower, upper, dx, [[0; 2]; 3], |_| true)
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
    let mut extend = [[0usize; 2]; 3];
    for k in 0..D::N {
        for side in 0..2 {
            if walled[k][side] {
                extend[k][side] = layers;
            }
        }
    }
    let n = cell_counts::<D>(lower, upper, dx);
    lattice_cells::<D>(lower, upper, dx, extend, |c| {
        (0..D::N).any(|k| c[k] < 0 || c[k] >= n[k] as isize)
    })
}

fn cell_counts<D: Dim>(lower: D::Vector, upper: D::Vector, dx: f64) -> [usize; 3] {
    let mut n = [1usize; 3];
    for (k, nk) in n.iter_mut().enumerate().take(D::N) {
        *nk = ((upper.get(k) - lower.get(k)) / dx).round().max(0.0) as usize;
    }
    n
}

fn lattice_cells<D: Dim>(
    lower: D::Vector,
    upper: D::Vector,
    dx: f64,
    extend: [[usize; 2]; 3],
    keep: impl Fn([isize; 3]) -> bool,
) -> Vec<D::Vector> {
    let n = cell_counts::<D>(lower, upper, dx);
    let range = |k: usize| -> std::ops::Range<isize> {
        if k < D::N {
            -(extend[k][0] as isize)..(n[k] + extend[k][1]) as isize
        } else {
            0..1
        }
    };
    let mut out = Vec::new();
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
                out.push(p);
            }
        }
    }
    out
}

/// Cell-centred points of a regular lattice: `counts[k]` points along axis `k`, spacing `dx`
/// (m), starting at `dx/2` (so the lattice tiles the periodic box `[0, counts * dx)`).
pub fn lattice<D: Dim>(counts: [usize; 3], dx: f64) -> Vec<D::Vector> {
    let nz = if D::N == 3 { counts[2] } else { 1 };
    let mut out = Vec::with_capacity(counts[0] * counts[1] * nz);
    for k in 0..nz {
        for j in 0..counts[1] {
            for i in 0..counts[0] {
                let c = [
                    (i as f64 + 0.5) * dx,
                    (j as f64 + 0.5) * dx,
                    (k as f64 + 0.5) * dx,
                ];
                out.push(D::Vector::from_slice(&c[..D::N]));
            }
        }
    }
    out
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dim::{D2, D3};
    use crate::kernel::KernelKind;
    use glam::{DVec2, DVec3};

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
