//! Dissipative forces `Q_i^V` and their heating, one file per model:
//!
//! - [`monaghan_cleary_gingold`]: II.43, the default (central forces, `kappa = mu (1 + 2/n)`);
//! - [`morris1997`]: II.46 with `C = 2 mu` (forces along `u_ij`; `lambda = -mu`);
//! - [`espanol_revenga2003`]: III.55, the general Newtonian form with a free `lambda`.
//!
//! Every model is a pair force `Q_ij = -Q_ji` (N). Each system writes the total
//! [`ViscousForce`] `Q_i^V = sum_j Q_ij`, adds it to [`Force`], and writes the particle's
//! [`ViscousHeating`], half of `-u_ij . Q_ij` summed over its pairs (W), so that
//! `sum_i ViscousHeating_i = -sum_i u_i . Q_i^V = Phi_D` (A.7) exactly.

pub mod espanol_revenga2003;
pub mod monaghan_cleary_gingold;
pub mod morris1997;

use crate::components::{
    DenseIndex, Fluid, Force, Velocity, ViscousForce, ViscousHeating, Volume, Wall,
    WallSlipVelocity,
};
use crate::dim::{Dim, Vector};
use crate::kernel::{Kernel, KernelEval, SmoothingKernel};
use crate::neighbours::NeighbourList;
use crate::resources::{WallBoundary, WallSlip};
use crate::systems::gather;
use crate::with_kernel;
use bevy_ecs::prelude::*;

/// A dissipative pair force: given `u_ij` (m/s), `r_ij` (m), `r_ij^2` and `F(r_ij) V_i V_j`
/// (m^(n-2)), returns `Q_ij / (F V_i V_j)`, the force on `i` from `j` per unit of that factor.
pub trait PairDissipation: Copy + Send + Sync {
    /// `Q_ij / (F(r_ij) V_i V_j)` (N m^(2-n)).
    fn pair<V: Vector>(&self, uij: V, rij: V, r2: f64) -> V;
}

/// Scratch of the dissipation systems.
#[derive(Default)]
pub struct DissipationScratch<D: Dim> {
    vel: Vec<(D::Vector, f64)>,
    wall_u: Vec<D::Vector>,
    out: Vec<(D::Vector, f64)>,
}

/// How the pair sums treat wall neighbours.
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub enum WallPairs {
    /// The scene has no walls.
    None,
    /// Walls show `vel[j]` (their no-slip velocity); `wall_u[j]` is their own velocity.
    NoSlip,
    /// Wall neighbours are skipped.
    FreeSlip,
}

/// `Q_i^V` (N) and the heating share (W) of every particle in cell order. `vel[j] = (u_j,
/// V_j)`; with walls, `vel` holds a wall's no-slip velocity and `wall_u` its own velocity.
pub fn dissipation_sums<D: Dim, K: Kernel, M: PairDissipation>(
    list: &NeighbourList<D>,
    h: f64,
    model: M,
    vel: &[(D::Vector, f64)],
    walls: WallPairs,
    wall_u: &[D::Vector],
    out: &mut Vec<(D::Vector, f64)>,
) {
    // One monomorphised loop per case, so a scene without walls pays nothing for them.
    match walls {
        WallPairs::None => sums::<D, K, M, 0>(list, h, model, vel, wall_u, out),
        WallPairs::NoSlip => sums::<D, K, M, 1>(list, h, model, vel, wall_u, out),
        WallPairs::FreeSlip => sums::<D, K, M, 2>(list, h, model, vel, wall_u, out),
    }
}

fn sums<D: Dim, K: Kernel, M: PairDissipation, const WALLS: u8>(
    list: &NeighbourList<D>,
    h: f64,
    model: M,
    vel: &[(D::Vector, f64)],
    wall_u: &[D::Vector],
    out: &mut Vec<(D::Vector, f64)>,
) {
    let kern = KernelEval::<D, K>::new(h);
    list.par_compute(out, |i| {
        if WALLS != 0 && list.wall[i] {
            return (D::Vector::ZERO, 0.0);
        }
        let (ui, vi) = vel[i];
        let mut q = D::Vector::ZERO;
        let mut heat = 0.0;
        let mut wall_heat = 0.0;
        list.for_each_neighbour(i, |j, rij| {
            let wall = WALLS != 0 && list.wall[j];
            if WALLS == 2 && wall {
                return;
            }
            let (uj, vj) = vel[j];
            let r2 = rij.length_squared();
            let uij = ui - uj;
            let qij = model.pair(uij, rij, r2) * (kern.f(r2.sqrt()) * vj);
            q += qij;
            if wall {
                // The whole pair's dissipation, in the wall's frame, heats the fluid.
                wall_heat -= (ui - wall_u[j]).dot(qij);
            } else {
                heat -= uij.dot(qij);
            }
        });
        (q * vi, (0.5 * heat + wall_heat) * vi)
    });
}

/// Shared body of the dissipation systems: gather `u, V` (and the walls'), sum the pairs,
/// scatter.
pub fn apply_dissipation<D: Dim, M: PairDissipation>(
    model: M,
    list: &NeighbourList<D>,
    kernel: &SmoothingKernel,
    particles: &mut DissipationQuery<D>,
    walls: &WallQuery<D>,
    boundary: Option<&WallBoundary>,
    scratch: &mut DissipationScratch<D>,
) {
    let DissipationScratch { vel, wall_u, out } = scratch;
    let pairs = match (list.walls, boundary.map(|b| b.slip)) {
        (0, _) => WallPairs::None,
        (_, Some(WallSlip::FreeSlip)) => WallPairs::FreeSlip,
        _ => WallPairs::NoSlip,
    };
    gather(
        vel,
        list.len(),
        particles
            .iter()
            .map(|(d, u, v, ..)| (d.0, (u.0, v.0)))
            .chain(walls.iter().map(|(d, _, slip, v)| (d.0, (slip.0, v.0)))),
    );
    if pairs == WallPairs::NoSlip {
        gather(
            wall_u,
            list.len(),
            walls.iter().map(|(d, u, ..)| (d.0, u.0)),
        );
    }
    with_kernel!(kernel.kind, K => dissipation_sums::<D, K, M>(list, kernel.h, model, vel, pairs, wall_u, out));
    for (d, _, _, mut f, mut q, mut heat) in particles.iter_mut() {
        let (qi, hi) = out[d.0 as usize];
        f.0 += qi;
        q.0 = qi;
        heat.0 = hi;
    }
}

/// The wall particles as the dissipation systems read them.
pub type WallQuery<'w, 's, D> = Query<
    'w,
    's,
    (
        &'static DenseIndex,
        &'static Velocity<D>,
        &'static WallSlipVelocity<D>,
        &'static Volume,
    ),
    (With<Wall>, Without<Fluid>),
>;

/// The query every dissipation system takes.
pub type DissipationQuery<'w, 's, D> = Query<
    'w,
    's,
    (
        &'static DenseIndex,
        &'static Velocity<D>,
        &'static Volume,
        &'static mut Force<D>,
        &'static mut ViscousForce<D>,
        &'static mut ViscousHeating,
    ),
    With<Fluid>,
>;

#[cfg(test)]
mod tests;
