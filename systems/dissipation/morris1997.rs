//! Morris, Fox & Zhu (1997) dissipation (II.46 with `C = 2 mu`):
//! `Q_i^V = -2 mu sum_j F(r_ij) u_ij V_i V_j` (N).
//!
//! Pair forces lie along `u_ij`, not `r_ij`: linear momentum is conserved, angular momentum is
//! not. Its continuum limit is `mu lap(u)` (II.50), i.e. `lambda = -mu`: bulk viscosity
//! `kappa = 0` in 2D and `-mu/3` in 3D. It is accepted in 3D all the same: each pair
//! dissipates `-u_ij . Q_ij = 2 mu F |u_ij|^2 V_i V_j >= 0`, so the discrete entropy production
//! never changes sign; the negative `kappa` shows as a slower decay of compression waves
//! (the paper's §III), not as an instability. The general form
//! [`EspanolRevenga2003`](super::EspanolRevenga2003) at the same `lambda` refuses it unless
//! asked, because below `lambda = -mu` its pairs can produce negative dissipation.

use super::DissipationModel;
use crate::dim::Vector;
use crate::systems::dissipation::Viscosity;
use bevy_ecs::prelude::*;

/// The Morris model with shear viscosity `mu` (Pa s): `Q_ij / (F V_i V_j) = -2 mu u_ij`.
#[derive(Resource, Copy, Clone, Debug, PartialEq)]
pub struct Morris1997 {
    /// Shear viscosity `mu` (Pa s).
    pub mu: f64,
}

impl Morris1997 {
    /// With shear viscosity `mu` (Pa s).
    pub fn new(mu: f64) -> Self {
        Self { mu }
    }
}

impl DissipationModel for Morris1997 {
    fn name(&self) -> &'static str {
        "morris"
    }
    fn viscosity(&self) -> Viscosity {
        Viscosity {
            mu: self.mu,
            lambda: -self.mu,
        }
    }
    #[inline(always)]
    fn pair<V: Vector>(&self, uij: V, _rij: V, _r2: f64) -> V {
        let coefficient = 2.0 * self.mu;
        uij * (-coefficient)
    }
}
