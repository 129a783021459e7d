use super::{EquationOfState, ThermoState, check_state_slices};
use crate::math;

/// The barotropic (mechanical) part of a weakly-compressible liquid.
#[derive(Copy, Clone, Debug, PartialEq)]
pub enum Mechanical {
    /// `p = c0^2 (rho - rho0) + p_b`.
    Linear,
    /// Tait / Cole: `p = (rho0 c0^2 / gamma) ((rho/rho0)^gamma - 1) + p_b`.
    Tait {
        /// Exponent `gamma` (7 for water).
        gamma: f64,
    },
}

/// A weakly-compressible liquid: a barotropic mechanical energy plus a thermal part that
/// depends on the entropy only,
/// `e(rho, s) = e_mech(rho) + c_v T0 exp((s - s0) / c_v)`,
/// where `e_mech = int_rho0^rho p(rho') / rho'^2 drho'` exactly, so `p = rho^2 de/drho` is the
/// mechanical pressure, independent of `s`, and `T = T0 exp((s - s0) / c_v)` depends on `s`
/// only. Viscous heating therefore raises `T` without feeding back into the flow.
#[derive(bevy_ecs::prelude::Resource, Copy, Clone, Debug, PartialEq)]
pub struct WeaklyCompressible {
    /// Rest density `rho0` (kg/m^n).
    pub rho0: f64,
    /// Reference sound speed `c0` (m/s).
    pub c0: f64,
    /// Background pressure `p_b` (Pa).
    pub background_pressure: f64,
    /// The mechanical part.
    pub mechanical: Mechanical,
    /// Specific heat at constant volume `c_v` (J/(kg K)); water: 4182.
    pub cv: f64,
    /// Temperature at the reference entropy (K).
    pub t0: f64,
    /// Reference entropy `s0` (J/(kg K)).
    pub s0: f64,
}

impl WeaklyCompressible {
    /// Linear liquid, `p = c0^2 (rho - rho0)`, water's thermal constants (`c_v = 4182`,
    /// `T0 = 293.15 K` at `s0 = 0`).
    pub fn linear(rho0: f64, c0: f64) -> Self {
        Self {
            rho0,
            c0,
            background_pressure: 0.0,
            mechanical: Mechanical::Linear,
            cv: 4182.0,
            t0: 293.15,
            s0: 0.0,
        }
    }

    /// Tait liquid with exponent `gamma`, water's thermal constants.
    pub fn tait(rho0: f64, c0: f64, gamma: f64) -> Self {
        Self {
            mechanical: Mechanical::Tait { gamma },
            ..Self::linear(rho0, c0)
        }
    }

    /// Sets the background pressure `p_b` (Pa).
    pub fn with_background_pressure(mut self, pb: f64) -> Self {
        self.background_pressure = pb;
        self
    }

    /// Sets the thermal part: `c_v` (J/(kg K)) and `T0` (K) at `s0` (J/(kg K)).
    pub fn with_thermal(mut self, cv: f64, t0: f64, s0: f64) -> Self {
        self.cv = cv;
        self.t0 = t0;
        self.s0 = s0;
        self
    }

    /// `e_mech(rho)` (J/kg), `p(rho)` (Pa) and `c^2(rho)` (m^2/s^2).
    // Always inlined, as is `state`: a caller with static dispatch that reads `p`, `T` and
    // `c` only (`equation_of_state::<WeaklyCompressible>`) then drops the energy's logarithm.
    #[inline(always)]
    fn mechanical(&self, rho: f64) -> (f64, f64, f64) {
        let ln_ratio = match self.mechanical {
            Mechanical::Linear => math::ln(rho / self.rho0),
            Mechanical::Tait { .. } => 0.0,
        };
        self.mechanical_given_ln(rho, ln_ratio)
    }

    /// [`mechanical`](Self::mechanical) given `ln(rho/rho0)` (read by the linear liquid
    /// only): one expression for the scalar and the slice forms, so both give the same bits.
    #[inline(always)]
    fn mechanical_given_ln(&self, rho: f64, ln_ratio: f64) -> (f64, f64, f64) {
        let (rho0, c2, pb) = (self.rho0, self.c0 * self.c0, self.background_pressure);
        match self.mechanical {
            Mechanical::Linear => {
                // e_mech = c0^2 (ln(rho/rho0) + rho0/rho - 1) + p_b (1/rho0 - 1/rho).
                let e = c2 * (ln_ratio + rho0 / rho - 1.0) + pb * (1.0 / rho0 - 1.0 / rho);
                (e, c2 * (rho - rho0) + pb, c2)
            }
            Mechanical::Tait { gamma } => {
                let b = rho0 * c2 / gamma;
                let x = (rho / rho0).powf(gamma - 1.0);
                let e =
                    b / ((gamma - 1.0) * rho0) * (x - 1.0) + (pb - b) * (1.0 / rho0 - 1.0 / rho);
                (e, b * (x * rho / rho0 - 1.0) + pb, c2 * x)
            }
        }
    }
}

impl WeaklyCompressible {
    /// [`EquationOfState::energies`]'s loops (slices of one length).
    #[inline(always)]
    fn energies_in(&self, rho: &[f64], s: &[f64], out: &mut [f64]) {
        // Blocks of 64: the arguments of the exponential and (linear liquid) the logarithm
        // into stack arrays, both evaluated there in vector code, then the sums.
        const BLOCK: usize = 64;
        let (mut ln_ratio, mut thermal) = ([0.0; BLOCK], [0.0; BLOCK]);
        let linear = self.mechanical == Mechanical::Linear;
        let heat = self.cv * self.t0;
        for ((rho, s), out) in rho
            .chunks(BLOCK)
            .zip(s.chunks(BLOCK))
            .zip(out.chunks_mut(BLOCK))
        {
            let (l, t) = (&mut ln_ratio[..rho.len()], &mut thermal[..rho.len()]);
            for (t, &s) in t.iter_mut().zip(s) {
                *t = (s - self.s0) / self.cv;
            }
            math::exp_in_place(t);
            if linear {
                for (l, &r) in l.iter_mut().zip(rho) {
                    *l = r / self.rho0;
                }
                math::ln_in_place(l);
            }
            for (((o, &r), &l), &t) in out.iter_mut().zip(rho).zip(l.iter()).zip(t.iter()) {
                *o = self.mechanical_given_ln(r, l).0 + heat * t;
            }
        }
    }

    /// [`energies_in`](Self::energies_in) compiled for AVX2.
    ///
    /// # Safety
    /// The CPU must support AVX2.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn energies_avx2(&self, rho: &[f64], s: &[f64], out: &mut [f64]) {
        self.energies_in(rho, s, out)
    }
}

impl EquationOfState for WeaklyCompressible {
    fn energy(&self, rho: f64, s: f64) -> f64 {
        self.mechanical(rho).0 + self.cv * self.t0 * math::exp((s - self.s0) / self.cv)
    }
    /// [`energy`](Self::energy) over slices, bit for bit, with the logarithm and the
    /// exponential evaluated a block at a time in vector code, and the rest (the quotients
    /// of the exponent, the ratio and the mechanical energy) compiled for AVX2 where the
    /// CPU has it (the same IEEE operations, so the same bits).
    fn energies(&self, rho: &[f64], s: &[f64], out: &mut [f64]) {
        assert!(
            rho.len() == s.len() && s.len() == out.len(),
            "energies: one density and one entropy per output"
        );
        #[cfg(target_arch = "x86_64")]
        if crate::simd::avx2() {
            // SAFETY: the CPU supports AVX2 (`avx2()` detected it).
            return unsafe { self.energies_avx2(rho, s, out) };
        }
        self.energies_in(rho, s, out)
    }
    /// `e(rho0, s0) = c_v T0` (the mechanical part vanishes at `rho0`).
    fn reference_energy(&self) -> f64 {
        self.energy(self.rho0, self.s0)
    }

    #[inline(always)]
    fn state(&self, rho: f64, s: f64) -> ThermoState {
        let (e_mech, p, c2) = self.mechanical(rho);
        let t = self.t0 * math::exp((s - self.s0) / self.cv);
        ThermoState {
            energy: e_mech + self.cv * t,
            pressure: p,
            temperature: t,
            sound_speed: c2.max(0.0).sqrt(),
        }
    }

    /// [`state`](Self::state)'s pressure and temperature over slices, bit for bit, with the
    /// exponential of the temperature evaluated in vector code.
    fn pressures_and_temperatures(
        &self,
        rho: &[f64],
        s: &[f64],
        pressure: &mut [f64],
        temperature: &mut [f64],
    ) -> f64 {
        check_state_slices(rho, s, pressure, temperature);
        // T = T0 exp((s - s0) / c_v): the argument into `temperature`, the exponential in
        // place, then the factor (the operations of `state`, in its order).
        for (t, &s) in temperature.iter_mut().zip(s) {
            *t = (s - self.s0) / self.cv;
        }
        math::exp_in_place(temperature);
        for t in temperature.iter_mut() {
            *t *= self.t0;
        }
        let mut c2_max = f64::NEG_INFINITY;
        for (p, &rho) in pressure.iter_mut().zip(rho) {
            // The linear liquid's `ln(rho/rho0)` feeds only the energy: not computed.
            let (_, pk, c2) = self.mechanical_given_ln(rho, 0.0);
            *p = pk;
            c2_max = c2_max.max(c2);
        }
        // sqrt and max(0) are monotone: the largest `sqrt(max(c^2, 0))` is that of the
        // largest `c^2` (0 for no particles).
        c2_max.max(0.0).sqrt()
    }

    fn reference_density(&self) -> f64 {
        self.rho0
    }

    fn reference_sound_speed(&self) -> f64 {
        self.c0
    }

    fn entropy_for_temperature(&self, _rho: f64, t: f64) -> f64 {
        self.s0 + self.cv * math::ln(t / self.t0)
    }

    fn describe(&self) -> String {
        let mech = match self.mechanical {
            Mechanical::Linear => "linear".to_string(),
            Mechanical::Tait { gamma } => format!("tait(gamma={gamma})"),
        };
        format!(
            "weakly_compressible({mech}, rho0={}, c0={}, p_b={}, c_v={}, T0={}, s0={})",
            self.rho0, self.c0, self.background_pressure, self.cv, self.t0, self.s0
        )
    }
}
