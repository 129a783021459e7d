//! Monaghan-Cleary-Gingold dissipation (II.43), the default:
//! `Q_i^V = -2 (n+2) mu sum_j F(r_ij) (u_ij . e_ij) e_ij V_i V_j` (N), `e_ij = r_ij / |r_ij|`,
//! `Phi_D = (n+2) mu sum_i sum_j F(r_ij) (u_ij . e_ij)^2 V_i V_j` (W).
//!
//! Pair forces are central and vanish for rigid motion, so linear and angular momentum are
//! conserved to round-off. Its continuum limit (II.39-II.42) is the Navier-Stokes viscous
//! term with `lambda = mu`, i.e. bulk viscosity `kappa = mu (1 + 2/n)`.

use super::{DissipationQuery, DissipationScratch, PairDissipation, WallQuery, apply_dissipation};
use crate::dim::{Dim, Vector};
use crate::kernel::SmoothingKernel;
use crate::neighbours::NeighbourList;
use crate::resources::Dissipation;
use crate::resources::WallBoundary;
use bevy_ecs::prelude::*;

/// The MCG pair force, `Q_ij / (F V_i V_j) = -2 (n+2) mu (u_ij . r_ij) r_ij / r_ij^2`.
#[derive(Copy, Clone, Debug)]
pub struct MonaghanClearyGingold {
    /// `2 (n+2) mu` (Pa s).
    pub coefficient: f64,
}

impl MonaghanClearyGingold {
    /// For dimension `D` and shear viscosity `mu` (Pa s).
    pub fn new<D: Dim>(mu: f64) -> Self {
        Self {
            coefficient: 2.0 * (D::N as f64 + 2.0) * mu,
        }
    }
}

impl PairDissipation for MonaghanClearyGingold {
    #[inline(always)]
    fn pair<V: Vector>(&self, uij: V, rij: V, r2: f64) -> V {
        rij * (-self.coefficient * uij.dot(rij) / r2)
    }
}

/// II.43: adds `Q_i^V` to the force; writes `ViscousForce` and `ViscousHeating`.
pub fn mcg_dissipation<D: Dim>(
    list: Res<NeighbourList<D>>,
    kernel: Res<SmoothingKernel>,
    viscosity: Res<Dissipation>,
    mut particles: DissipationQuery<D>,
    walls: WallQuery<D>,
    boundary: Option<Res<WallBoundary>>,
    mut scratch: Local<DissipationScratch<D>>,
) {
    let model = MonaghanClearyGingold::new::<D>(viscosity.mu);
    apply_dissipation(
        model,
        &list,
        &kernel,
        &mut particles,
        &walls,
        boundary.as_deref(),
        &mut scratch,
    );
}
