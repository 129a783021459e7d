//! The general Newtonian viscous force discretised by integral interpolation (III.55;
//! Español & Revenga 2003), with a free second viscosity `lambda`:
//! `Q_i^V = -(mu + lambda)(n+2) sum_j F (u_ij . e_ij) e_ij V_i V_j
//!          + (lambda - mu) sum_j F u_ij V_i V_j` (N).
//!
//! `lambda = mu` is MCG (II.43), `lambda = -mu` is Morris (II.46). For `lambda != mu` the
//! second term breaks angular-momentum conservation; for `lambda > mu` a pair's dissipation
//! `-u_ij . Q_ij` can be negative.

use super::DissipationModel;
use crate::dim::Vector;
use crate::resources::Viscosity;
use bevy_ecs::prelude::*;

/// The III.55 model with shear viscosity `mu` and second viscosity `lambda` (Pa s).
#[derive(Resource, Copy, Clone, Debug, PartialEq)]
pub struct EspanolRevenga2003 {
    /// Shear viscosity `mu` (Pa s).
    pub mu: f64,
    /// Second (Lamé) viscosity `lambda` (Pa s).
    pub lambda: f64,
}

impl EspanolRevenga2003 {
    /// With shear viscosity `mu` and second viscosity `lambda` (Pa s).
    pub fn new(mu: f64, lambda: f64) -> Self {
        Self { mu, lambda }
    }
}

impl DissipationModel for EspanolRevenga2003 {
    fn name(&self) -> &'static str {
        "newtonian"
    }
    fn viscosity(&self) -> Viscosity {
        Viscosity {
            mu: self.mu,
            lambda: self.lambda,
        }
    }
    #[inline(always)]
    fn pair<V: Vector>(&self, uij: V, rij: V, r2: f64) -> V {
        let central = (self.mu + self.lambda) * (V::DIM as f64 + 2.0);
        let along_u = self.lambda - self.mu;
        rij * (-central * uij.dot(rij) / r2) + uij * along_u
    }
}
