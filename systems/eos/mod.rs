//! Equations of state: the specific internal energy `e(rho, s)` and what follows from it,
//! `p = rho^2 de/drho |_s` (II.3), `T = de/ds |_rho` (II.4), `c^2 = dp/drho |_s`.
//!
//! Densities are in kg/m^n (n the dimension: a 2D "density" is a mass per area), entropies in
//! J/(kg K), energies in J/kg, pressures in Pa (N/m^(n-1) in 2D), temperatures in K.

mod ideal_gas;
mod liquid;
mod plugin;

pub use ideal_gas::IdealGas;
pub use liquid::{Mechanical, WeaklyCompressible};
pub use plugin::{EosPlugin, EosSummary, equation_of_state};

use bevy_ecs::prelude::Resource;

/// The thermodynamic state of a particle at `(rho, s)`.
#[derive(Copy, Clone, Debug, Default, PartialEq)]
pub struct ThermoState {
    /// Specific internal energy `e` (J/kg).
    pub energy: f64,
    /// Pressure `p` (Pa).
    pub pressure: f64,
    /// Temperature `T` (K).
    pub temperature: f64,
    /// Isentropic sound speed `c` (m/s).
    pub sound_speed: f64,
}

/// An equation of state given by its specific internal energy `e(rho, s)`.
///
/// Implementations must be exact: `pressure == rho^2 de/drho` and `temperature == de/ds`
/// (the crate's tests check both against finite differences of `energy`), otherwise the
/// energy budget of II.7-II.11 does not close.
pub trait EquationOfState: Send + Sync + std::fmt::Debug + 'static {
    /// `e(rho, s)` (J/kg).
    fn energy(&self, rho: f64, s: f64) -> f64;
    /// `out[k] = e(rho[k], s[k])` (J/kg) for every `k`: [`energy`](Self::energy) over
    /// slices, the same values bit for bit. A caller holding the boxed [`Eos`] pays one
    /// dynamic call per slice instead of one per particle, and the loop below is compiled
    /// for the concrete type (the diagnostics' internal energy, II.7, sums it over every
    /// particle each step).
    ///
    /// # Panics
    /// If the three slices differ in length.
    fn energies(&self, rho: &[f64], s: &[f64], out: &mut [f64]) {
        assert!(
            rho.len() == s.len() && s.len() == out.len(),
            "energies: one density and one entropy per output"
        );
        for ((e, &rho), &s) in out.iter_mut().zip(rho).zip(s) {
            *e = self.energy(rho, s);
        }
    }
    /// `p, T, c` and `e` at `(rho, s)`, in one call.
    fn state(&self, rho: f64, s: f64) -> ThermoState;
    /// `pressure[k]` (Pa) and `temperature[k]` (K) of [`state`](Self::state)`(rho[k], s[k])`
    /// for every `k`, the same values bit for bit; returns the largest sound speed (m/s; 0
    /// for empty slices). What the EOS system reads, over slices: one dynamic call per
    /// slice through the boxed [`Eos`], and room for an implementation to evaluate its
    /// transcendental functions in vector code.
    ///
    /// # Panics
    /// If the four slices differ in length.
    fn pressures_and_temperatures(
        &self,
        rho: &[f64],
        s: &[f64],
        pressure: &mut [f64],
        temperature: &mut [f64],
    ) -> f64 {
        check_state_slices(rho, s, pressure, temperature);
        let mut c_max = 0.0f64;
        for (((&rho, &s), p), t) in rho.iter().zip(s).zip(pressure).zip(temperature) {
            let st = self.state(rho, s);
            *p = st.pressure;
            *t = st.temperature;
            c_max = c_max.max(st.sound_speed);
        }
        c_max
    }
    /// A reference density `rho_0` (kg/m^n): the rest density of a liquid.
    fn reference_density(&self) -> f64;
    /// A reference sound speed `c_0` (m/s), for the acoustic time-step limit.
    fn reference_sound_speed(&self) -> f64;
    /// The specific entropy at which a particle of density `rho` has temperature `t`
    /// (J/(kg K)), for initialising scenes.
    fn entropy_for_temperature(&self, rho: f64, t: f64) -> f64;
    /// Name and parameters, for run metadata.
    fn describe(&self) -> String;
    /// The specific internal energy of the reference state `e_ref` (J/kg) that the
    /// diagnostics subtract (`internal = sum m (e - e_ref)`), so that the reported internal
    /// energy is the change a run makes rather than a large constant beside it (for a liquid,
    /// `c_v T0` is ~1.2e6 J/kg against kinetic energies of order 1 J/kg). The run metadata
    /// records it as `ecsph.internal_energy_reference`. Default 0 (an ideal gas's `e = c_v T`
    /// is already meaningful).
    fn reference_energy(&self) -> f64 {
        0.0
    }
}

/// The length check of [`EquationOfState::pressures_and_temperatures`], shared by its
/// default and the overrides.
///
/// # Panics
/// If the four slices differ in length.
pub(crate) fn check_state_slices(rho: &[f64], s: &[f64], pressure: &[f64], temperature: &[f64]) {
    assert!(
        rho.len() == s.len() && s.len() == pressure.len() && s.len() == temperature.len(),
        "pressures_and_temperatures: one density and one entropy per output"
    );
}

/// The scene's equation of state, as a resource.
#[derive(Resource, Debug)]
pub struct Eos(pub Box<dyn EquationOfState>);

impl Eos {
    /// Wraps an equation of state.
    pub fn new(eos: impl EquationOfState) -> Self {
        Self(Box::new(eos))
    }
}

/// The boxed form is an equation of state itself (each call forwards dynamically), so
/// [`equation_of_state::<Eos>`](crate::systems::eos::equation_of_state) serves a World built by
/// hand with only an [`Eos`] in it.
impl EquationOfState for Eos {
    #[inline]
    fn energy(&self, rho: f64, s: f64) -> f64 {
        self.0.energy(rho, s)
    }
    #[inline]
    fn energies(&self, rho: &[f64], s: &[f64], out: &mut [f64]) {
        self.0.energies(rho, s, out)
    }
    #[inline]
    fn state(&self, rho: f64, s: f64) -> ThermoState {
        self.0.state(rho, s)
    }
    #[inline]
    fn pressures_and_temperatures(
        &self,
        rho: &[f64],
        s: &[f64],
        pressure: &mut [f64],
        temperature: &mut [f64],
    ) -> f64 {
        self.0
            .pressures_and_temperatures(rho, s, pressure, temperature)
    }
    fn reference_density(&self) -> f64 {
        self.0.reference_density()
    }
    fn reference_sound_speed(&self) -> f64 {
        self.0.reference_sound_speed()
    }
    fn entropy_for_temperature(&self, rho: f64, t: f64) -> f64 {
        self.0.entropy_for_temperature(rho, t)
    }
    fn describe(&self) -> String {
        self.0.describe()
    }
    fn reference_energy(&self) -> f64 {
        self.0.reference_energy()
    }
}

impl std::ops::Deref for Eos {
    type Target = dyn EquationOfState;
    fn deref(&self) -> &Self::Target {
        &*self.0
    }
}

/// The equation-of-state family (a scene holds at most one plugin of it): the marker of
/// [`Family::of`](crate::plugin::Family::of).
pub enum EosFamily {}

#[cfg(test)]
mod tests {
    use super::*;

    /// `p = rho^2 de/drho` and `T = de/ds` against central differences of `e`. With step
    /// `eps` relative, the truncation error is `O(eps^2)` and round-off `O(1e-16/eps)`:
    /// eps = 1e-5 gives ~1e-10 relative; the check allows 1e-7 of the scale `|p| + rho c^2`.
    fn check_derivatives(eos: &dyn EquationOfState, rho: f64, s: f64) {
        let st = eos.state(rho, s);
        let drho = 1e-5 * rho;
        let dedrho = (eos.energy(rho + drho, s) - eos.energy(rho - drho, s)) / (2.0 * drho);
        let p_fd = rho * rho * dedrho;
        let scale = st.pressure.abs() + rho * st.sound_speed * st.sound_speed;
        assert!(
            (p_fd - st.pressure).abs() <= 1e-7 * scale,
            "{eos:?}: p = {} but rho^2 de/drho = {p_fd} at rho = {rho}, s = {s}",
            st.pressure
        );
        let ds = 1e-4;
        let deds = (eos.energy(rho, s + ds) - eos.energy(rho, s - ds)) / (2.0 * ds);
        assert!(
            (deds - st.temperature).abs() <= 1e-7 * st.temperature.abs().max(1.0),
            "{eos:?}: T = {} but de/ds = {deds}",
            st.temperature
        );
        // c^2 = dp/drho at constant s.
        let dp =
            (eos.state(rho + drho, s).pressure - eos.state(rho - drho, s).pressure) / (2.0 * drho);
        assert!(
            (dp - st.sound_speed * st.sound_speed).abs() <= 1e-6 * st.sound_speed.powi(2),
            "{eos:?}: c^2 = {} but dp/drho = {dp}",
            st.sound_speed.powi(2)
        );
        assert!((st.energy - eos.energy(rho, s)).abs() <= 1e-15 * st.energy.abs());
    }

    fn all() -> Vec<Box<dyn EquationOfState>> {
        vec![
            Box::new(WeaklyCompressible::linear(1000.0, 20.0)),
            Box::new(WeaklyCompressible::linear(1000.0, 20.0).with_background_pressure(400.0)),
            Box::new(WeaklyCompressible::tait(1000.0, 20.0, 7.0)),
            Box::new(WeaklyCompressible::tait(1000.0, 20.0, 7.0).with_background_pressure(1e3)),
            Box::new(IdealGas::new(1.4, 717.5, 1.2, 2.15e5, 0.0)),
        ]
    }

    #[test]
    fn pressure_temperature_and_sound_speed_are_derivatives_of_e() {
        for eos in all() {
            let rho0 = eos.reference_density();
            for f in [0.9, 0.99, 1.0, 1.01, 1.2] {
                for s in [-300.0, 0.0, 10.0, 500.0] {
                    check_derivatives(&*eos, f * rho0, s);
                }
            }
        }
    }

    /// The slice form is `energy` element by element, bit for bit, for every EOS, on either
    /// vector path and through the boxed `Eos` (one dynamic call for the slice); mismatched
    /// lengths panic.
    #[test]
    fn energies_are_energy_over_slices_bit_for_bit() {
        for eos in all() {
            let rho0 = eos.reference_density();
            let rho: Vec<f64> = (0..37).map(|k| rho0 * (0.95 + 0.003 * k as f64)).collect();
            let s: Vec<f64> = (0..37).map(|k| -200.0 + 17.0 * k as f64).collect();
            let want: Vec<u64> = rho
                .iter()
                .zip(&s)
                .map(|(&r, &s)| eos.energy(r, s).to_bits())
                .collect();
            // On the AVX2 and the portable paths.
            for portable in [false, true] {
                let out = crate::testing::on_threads(1, portable, || {
                    let mut out = vec![f64::NAN; rho.len()];
                    eos.energies(&rho, &s, &mut out);
                    out
                });
                assert_eq!(
                    out.iter().map(|e| e.to_bits()).collect::<Vec<_>>(),
                    want,
                    "{eos:?}, portable: {portable}"
                );
            }
            let boxed = Eos(eos);
            let mut out = vec![f64::NAN; rho.len()];
            boxed.energies(&rho, &s, &mut out);
            assert_eq!(out.iter().map(|e| e.to_bits()).collect::<Vec<_>>(), want);
            boxed.energies(&[], &[], &mut []);
            let mismatched = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                boxed.energies(&rho, &s[1..], &mut vec![0.0; rho.len()])
            }));
            assert!(mismatched.is_err(), "mismatched lengths are refused");
        }
    }

    #[test]
    fn pressures_and_temperatures_are_state_over_slices_bit_for_bit() {
        for eos in all() {
            let rho0 = eos.reference_density();
            // 37: the vector code's remainder lanes too; the last entropies overflow the
            // liquid's exponential to +inf (as `state` does).
            let mut rho: Vec<f64> = (0..37).map(|k| rho0 * (0.95 + 0.003 * k as f64)).collect();
            let mut s: Vec<f64> = (0..37).map(|k| -200.0 + 17.0 * k as f64).collect();
            s[35] = 1e9;
            rho[36] = f64::NAN;
            let states: Vec<ThermoState> =
                rho.iter().zip(&s).map(|(&r, &s)| eos.state(r, s)).collect();
            let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            let want_p: Vec<f64> = states.iter().map(|st| st.pressure).collect();
            let want_t: Vec<f64> = states.iter().map(|st| st.temperature).collect();
            let want_c = states.iter().fold(0.0f64, |c, st| c.max(st.sound_speed));
            let boxed = Eos(eos);
            for e in [&*boxed.0 as &dyn EquationOfState, &boxed] {
                let (mut p, mut t) = (vec![0.0; rho.len()], vec![0.0; rho.len()]);
                let c = e.pressures_and_temperatures(&rho, &s, &mut p, &mut t);
                assert_eq!(bits(&p), bits(&want_p), "{e:?}");
                assert_eq!(bits(&t), bits(&want_t), "{e:?}");
                assert_eq!(c.to_bits(), want_c.to_bits(), "{e:?}");
                assert_eq!(
                    e.pressures_and_temperatures(&[], &[], &mut [], &mut []),
                    0.0
                );
                let mismatched = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                    e.pressures_and_temperatures(&rho, &s[1..], &mut p, &mut t)
                }));
                assert!(mismatched.is_err(), "mismatched lengths are refused");
            }
        }
    }

    #[test]
    fn entropy_for_temperature_inverts_temperature() {
        for eos in all() {
            let rho = 1.01 * eos.reference_density();
            let s = eos.entropy_for_temperature(rho, 350.0);
            approx::assert_relative_eq!(eos.state(rho, s).temperature, 350.0, max_relative = 1e-12);
        }
    }

    #[test]
    fn liquid_pressure_vanishes_at_rest_density_without_background() {
        let eos = WeaklyCompressible::linear(1000.0, 20.0);
        assert_eq!(eos.state(1000.0, 0.0).pressure, 0.0);
        assert_eq!(eos.energy(1000.0, 0.0), eos.cv * eos.t0);
        let tait = WeaklyCompressible::tait(1000.0, 20.0, 7.0).with_background_pressure(5.0);
        approx::assert_relative_eq!(tait.state(1000.0, 0.0).pressure, 5.0, max_relative = 1e-12);
    }
}
