use super::{EquationOfState, ThermoState};

/// Ideal gas: `e(rho, s) = e_ref (rho / rho_ref)^(gamma - 1) exp((s - s_ref) / c_v)`,
/// `p = (gamma - 1) rho e`, `T = e / c_v`, `c^2 = gamma p / rho`.
#[derive(bevy_ecs::prelude::Resource, Copy, Clone, Debug, PartialEq)]
pub struct IdealGas {
    /// Ratio of specific heats `gamma`.
    pub gamma: f64,
    /// `c_v` (J/(kg K)).
    pub cv: f64,
    /// Reference density (kg/m^n).
    pub rho_ref: f64,
    /// Specific energy at the reference state (J/kg).
    pub e_ref: f64,
    /// Entropy of the reference state (J/(kg K)).
    pub s_ref: f64,
}

impl IdealGas {
    /// An ideal gas with the given constants.
    pub fn new(gamma: f64, cv: f64, rho_ref: f64, e_ref: f64, s_ref: f64) -> Self {
        Self {
            gamma,
            cv,
            rho_ref,
            e_ref,
            s_ref,
        }
    }
}

impl EquationOfState for IdealGas {
    fn energy(&self, rho: f64, s: f64) -> f64 {
        self.e_ref
            * (rho / self.rho_ref).powf(self.gamma - 1.0)
            * ((s - self.s_ref) / self.cv).exp()
    }

    #[inline]
    fn state(&self, rho: f64, s: f64) -> ThermoState {
        let e = self.energy(rho, s);
        let p = (self.gamma - 1.0) * rho * e;
        ThermoState {
            energy: e,
            pressure: p,
            temperature: e / self.cv,
            sound_speed: (self.gamma * p / rho).max(0.0).sqrt(),
        }
    }

    fn reference_density(&self) -> f64 {
        self.rho_ref
    }

    fn reference_sound_speed(&self) -> f64 {
        (self.gamma * (self.gamma - 1.0) * self.e_ref).sqrt()
    }

    fn entropy_for_temperature(&self, rho: f64, t: f64) -> f64 {
        let e0 = self.e_ref * (rho / self.rho_ref).powf(self.gamma - 1.0);
        self.s_ref + self.cv * (self.cv * t / e0).ln()
    }

    fn describe(&self) -> String {
        format!(
            "ideal_gas(gamma={}, c_v={}, rho_ref={}, e_ref={}, s_ref={})",
            self.gamma, self.cv, self.rho_ref, self.e_ref, self.s_ref
        )
    }
}
