//! The general Newtonian viscous force discretised by integral interpolation (III.55;
//! Español & Revenga 2003), with a free second viscosity `lambda`:
//! `Q_i^V = -(mu + lambda)(n+2) sum_j F (u_ij . e_ij) e_ij V_i V_j
//!          + (lambda - mu) sum_j F u_ij V_i V_j` (N).
//!
//! `lambda = mu` is MCG (II.43), `lambda = -mu` is Morris (II.46). For `lambda != mu` the
//! second term breaks angular-momentum conservation; for `lambda > mu` a pair's dissipation
//! `-u_ij . Q_ij` can be negative.
//!
//! The bulk viscosity of the continuum limit is `kappa = lambda + 2 mu / n` (Pa s). A negative
//! `kappa` (`lambda < -2 mu / n`) makes the dissipation function negative for a pure
//! compression, against the second law (Landau & Lifshitz, Fluid Mechanics, §16): the model
//! refuses it unless a study asks for it with
//! [`allowing_negative_bulk_viscosity`](EspanolRevenga2003::allowing_negative_bulk_viscosity).

use super::{DissipationModel, validate_viscosities};
use crate::dim::Vector;
use crate::error::{SphError, SphResult};
use crate::systems::dissipation::Viscosity;
use bevy_ecs::prelude::*;

/// The III.55 model with shear viscosity `mu` and second viscosity `lambda` (Pa s).
#[derive(Resource, Copy, Clone, Debug, PartialEq)]
pub struct EspanolRevenga2003 {
    /// Shear viscosity `mu` (Pa s).
    pub mu: f64,
    /// Second (Lamé) viscosity `lambda` (Pa s).
    pub lambda: f64,
    /// Accept `kappa = lambda + 2 mu / n < 0` (default `false`: refused by `validate`).
    pub allow_negative_bulk: bool,
}

impl EspanolRevenga2003 {
    /// With shear viscosity `mu` and second viscosity `lambda` (Pa s); a negative bulk
    /// viscosity `lambda + 2 mu / n` is refused when the scene is built.
    pub fn new(mu: f64, lambda: f64) -> Self {
        Self {
            mu,
            lambda,
            allow_negative_bulk: false,
        }
    }

    /// Accepts a negative bulk viscosity `lambda + 2 mu / n < 0`: for studies of the operator
    /// (the paper's comparison of `lambda = -mu` in 3D), not for flows, whose dissipation it can
    /// make negative.
    pub fn allowing_negative_bulk_viscosity(mut self) -> Self {
        self.allow_negative_bulk = true;
        self
    }

    /// The bulk viscosity `kappa = lambda + 2 mu / n` (Pa s) in dimension `n`.
    pub fn bulk(&self, n: usize) -> f64 {
        self.lambda + 2.0 * self.mu / n as f64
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
    fn validate(&self, n: usize) -> SphResult<()> {
        validate_viscosities(self.viscosity())?;
        let kappa = self.bulk(n);
        // Round-off allowance: `lambda = -2 mu / n` (kappa = 0) is a valid choice.
        if !self.allow_negative_bulk && kappa < -1e-12 * self.mu {
            return Err(SphError::InvalidParameter {
                name: "lambda",
                value: self.lambda,
                reason: "gives a negative bulk viscosity kappa = lambda + 2 mu / n, against the \
                         second law; lambda >= -2 mu / n, or \
                         EspanolRevenga2003::allowing_negative_bulk_viscosity() for an operator study",
            });
        }
        Ok(())
    }
    #[inline(always)]
    fn pair<V: Vector>(&self, uij: V, rij: V, r2: f64) -> V {
        let central = (self.mu + self.lambda) * (V::DIM as f64 + 2.0);
        let along_u = self.lambda - self.mu;
        rij * (-central * uij.dot(rij) / r2) + uij * along_u
    }
}
