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

use crate::components::{DenseIndex, Fluid, Force, Velocity, ViscousForce, ViscousHeating, Volume};
use crate::dim::{Dim, Vector};
use crate::kernel::{Kernel, KernelEval, SmoothingKernel};
use crate::neighbours::NeighbourList;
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
    out: Vec<(D::Vector, f64)>,
}

/// `Q_i^V` (N) and the heating share (W) of every particle in cell order.
pub fn dissipation_sums<D: Dim, K: Kernel, M: PairDissipation>(
    list: &NeighbourList<D>,
    h: f64,
    model: M,
    vel: &[(D::Vector, f64)],
    out: &mut Vec<(D::Vector, f64)>,
) {
    let kern = KernelEval::<D, K>::new(h);
    list.par_compute(out, |i| {
        let (ui, vi) = vel[i];
        let mut q = D::Vector::ZERO;
        let mut heat = 0.0;
        for &j in list.of(i) {
            let j = j as usize;
            let (uj, vj) = vel[j];
            let rij = list.separation(i, j);
            let r2 = rij.length_squared();
            let uij = ui - uj;
            let qij = model.pair(uij, rij, r2) * (kern.f(r2.sqrt()) * vj);
            q += qij;
            heat -= uij.dot(qij);
        }
        (q * vi, 0.5 * heat * vi)
    });
}

/// Shared body of the dissipation systems: gather `u, V`, sum the pairs, scatter.
pub fn apply_dissipation<D: Dim, M: PairDissipation>(
    model: M,
    list: &NeighbourList<D>,
    kernel: &SmoothingKernel,
    particles: &mut DissipationQuery<D>,
    scratch: &mut DissipationScratch<D>,
) {
    let DissipationScratch { vel, out } = scratch;
    gather(
        vel,
        list.len(),
        particles.iter().map(|(d, u, v, ..)| (d.0, (u.0, v.0))),
    );
    with_kernel!(kernel.kind, K => dissipation_sums::<D, K, M>(list, kernel.h, model, vel, out));
    for (d, _, _, mut f, mut q, mut heat) in particles.iter_mut() {
        let (qi, hi) = out[d.0 as usize];
        f.0 += qi;
        q.0 = qi;
        heat.0 = hi;
    }
}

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
