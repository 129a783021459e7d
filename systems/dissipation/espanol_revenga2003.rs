//! The general Newtonian viscous force discretised by integral interpolation (III.55;
//! Español & Revenga 2003), with a free second viscosity `lambda`:
//! `Q_i^V = -(mu + lambda)(n+2) sum_j F (u_ij . e_ij) e_ij V_i V_j
//!          + (lambda - mu) sum_j F u_ij V_i V_j` (N).
//!
//! `lambda = mu` is MCG (II.43), `lambda = -mu` is Morris (II.46). For `lambda != mu` the
//! second term breaks angular-momentum conservation; for `lambda > mu` a pair's dissipation
//! `-u_ij . Q_ij` can be negative.

use super::{DissipationQuery, DissipationScratch, PairDissipation, WallQuery, apply_dissipation};
use crate::dim::{Dim, Vector};
use crate::kernel::SmoothingKernel;
use crate::neighbours::NeighbourList;
use crate::resources::Dissipation;
use crate::resources::WallBoundary;
use bevy_ecs::prelude::*;

/// The III.55 pair force.
#[derive(Copy, Clone, Debug)]
pub struct Newtonian {
    /// `(mu + lambda)(n + 2)` (Pa s).
    pub central: f64,
    /// `lambda - mu` (Pa s).
    pub along_u: f64,
}

impl Newtonian {
    /// For dimension `D`, shear viscosity `mu` and second viscosity `lambda` (Pa s).
    pub fn new<D: Dim>(mu: f64, lambda: f64) -> Self {
        Self {
            central: (mu + lambda) * (D::N as f64 + 2.0),
            along_u: lambda - mu,
        }
    }
}

impl PairDissipation for Newtonian {
    #[inline(always)]
    fn pair<V: Vector>(&self, uij: V, rij: V, r2: f64) -> V {
        rij * (-self.central * uij.dot(rij) / r2) + uij * self.along_u
    }
}

/// III.55: adds `Q_i^V` to the force; writes `ViscousForce` and `ViscousHeating`. Uses
/// [`Dissipation::lambda`].
pub fn newtonian_dissipation<D: Dim>(
    list: Res<NeighbourList<D>>,
    kernel: Res<SmoothingKernel>,
    viscosity: Res<Dissipation>,
    mut particles: DissipationQuery<D>,
    walls: WallQuery<D>,
    boundary: Option<Res<WallBoundary>>,
    mut scratch: Local<DissipationScratch<D>>,
) {
    let model = Newtonian::new::<D>(viscosity.mu, viscosity.lambda());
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
