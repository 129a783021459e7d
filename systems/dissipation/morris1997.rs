//! Morris, Fox & Zhu (1997) dissipation (II.46 with `C = 2 mu`):
//! `Q_i^V = -2 mu sum_j F(r_ij) u_ij V_i V_j` (N).
//!
//! Pair forces lie along `u_ij`, not `r_ij`: linear momentum is conserved, angular momentum is
//! not. Its continuum limit is `mu lap(u)` (II.50), i.e. `lambda = -mu`: bulk viscosity
//! `kappa = 0` in 2D and `-mu/3` in 3D.

use super::{DissipationQuery, DissipationScratch, PairDissipation, WallQuery, apply_dissipation};
use crate::dim::{Dim, Vector};
use crate::kernel::SmoothingKernel;
use crate::neighbours::NeighbourList;
use crate::resources::Dissipation;
use crate::resources::WallBoundary;
use bevy_ecs::prelude::*;

/// The Morris pair force, `Q_ij / (F V_i V_j) = -2 mu u_ij`.
#[derive(Copy, Clone, Debug)]
pub struct Morris {
    /// `2 mu` (Pa s).
    pub coefficient: f64,
}

impl Morris {
    /// For shear viscosity `mu` (Pa s).
    pub fn new(mu: f64) -> Self {
        Self {
            coefficient: 2.0 * mu,
        }
    }
}

impl PairDissipation for Morris {
    #[inline(always)]
    fn pair<V: Vector>(&self, uij: V, _rij: V, _r2: f64) -> V {
        uij * (-self.coefficient)
    }
}

/// II.46: adds `Q_i^V` to the force; writes `ViscousForce` and `ViscousHeating`.
pub fn morris_dissipation<D: Dim>(
    list: Res<NeighbourList<D>>,
    kernel: Res<SmoothingKernel>,
    viscosity: Res<Dissipation>,
    mut particles: DissipationQuery<D>,
    walls: WallQuery<D>,
    boundary: Option<Res<WallBoundary>>,
    mut scratch: Local<DissipationScratch<D>>,
) {
    apply_dissipation(
        Morris::new(viscosity.mu),
        &list,
        &kernel,
        &mut particles,
        &walls,
        boundary.as_deref(),
        &mut scratch,
    );
}
