//! The viscous standing wave (Colagrossi, Antuono & Le Touzé, Phys. Rev. E 79, 2009, 056701;
//! Colagrossi et al. 2011): one wavelength `lambda` of a linear standing gravity wave on
//! deep water, periodic along x, over a free-slip bottom at depth `H`.
//!
//! Linear theory: `omega^2 = g k tanh(k H)`, `k = 2 pi / lambda`; started with a flat surface
//! and the potential-flow velocity `phi = (a0 omega / k) cosh(k (y + H)) / sinh(k H) cos(k x)`,
//! the wave's energy (kinetic plus potential above the rest state) decays as
//! `exp(-4 nu k^2 t)` for weak viscosity, the amplitude as `exp(-2 nu k^2 t)` (Lamb 1932, §348).
//! The measured rate gives an effective viscosity `nu_eff`; `nu_eff / nu = 1` is exact.

use super::SceneBuild;
use crate::builder::SimulationBuilder;
use crate::components::{Density, Fluid, Mass, Position};
use crate::dim::D2;
use crate::domain::Domain;
use crate::error::SphResult;
use crate::kernel::KernelKind;
use crate::output::OutputConfig;
use crate::scene::{fluid_block, wall_layers, wall_layers_for};
use crate::simulation::Simulation;
use crate::systems::density::DensityForm;
use crate::systems::dissipation::PaperDissipation;
use crate::systems::eos::WeaklyCompressible;
use crate::systems::walls::penetration::WallPenetration;
use crate::systems::walls::{WallBoundary, WallSlip};
use crate::validation::elliptical_drop::DropDensity;
use bevy_ecs::prelude::With;
use glam::DVec2;
use std::f64::consts::PI;

/// A standing-wave scene.
#[derive(Clone, Debug, PartialEq)]
pub struct StandingWave {
    /// Particles per wavelength.
    pub n_wavelength: usize,
    /// `h / dx`.
    pub h_over_dx: f64,
    /// Kernel.
    pub kernel: KernelKind,
    /// Dissipation model.
    pub model: PaperDissipation,
    /// Weight the dissipation's pairs with the fourth-moment correction
    /// ([`FourthMomentCorrected`](crate::systems::dissipation::FourthMomentCorrected)).
    pub fourth_moment: bool,
    /// Density treatment at the free surface.
    pub density: DropDensity,
    /// Wavelength (m).
    pub wavelength: f64,
    /// Depth over wavelength.
    pub depth: f64,
    /// Amplitude over wavelength.
    pub amplitude: f64,
    /// Kinematic viscosity (m^2/s).
    pub nu: f64,
    /// Gravity (m/s^2).
    pub g: f64,
    /// Sound speed over `sqrt(g H)`.
    pub mach_factor: f64,
    /// Density (kg/m^2).
    pub rho0: f64,
    /// Fluid particles found inside the floor: [`WallPenetration::PushOut`] here, counted.
    /// Bottom particles settle onto the free-slip floor over the periods: measured at 20 per
    /// wavelength, the first inside at t = 5.6 s (7 periods), 3e-4 dx deep (VALIDATION.md);
    /// `WallPenetration::Error` stops there.
    pub penetration: WallPenetration,
}

impl Default for StandingWave {
    fn default() -> Self {
        Self {
            n_wavelength: 40,
            h_over_dx: 2.0,
            kernel: KernelKind::WendlandC2,
            model: PaperDissipation::MonaghanClearyGingold,
            fourth_moment: false,
            density: DropDensity::CalibratedSummation,
            wavelength: 1.0,
            depth: 1.0,
            amplitude: 0.01,
            nu: 1e-3,
            g: 9.81,
            mach_factor: 10.0,
            rho0: 1000.0,
            penetration: WallPenetration::PushOut,
        }
    }
}

impl StandingWave {
    /// Wavenumber `k` (1/m).
    pub fn k(&self) -> f64 {
        2.0 * PI / self.wavelength
    }

    /// Angular frequency `omega` (1/s).
    pub fn omega(&self) -> f64 {
        let h = self.depth * self.wavelength;
        (self.g * self.k() * (self.k() * h).tanh()).sqrt()
    }

    /// The linear theory's decay rate of the wave energy, `4 nu k^2` (1/s).
    pub fn energy_decay(&self) -> f64 {
        4.0 * self.nu * self.k() * self.k()
    }

    /// Sound speed (m/s).
    pub fn c0(&self) -> f64 {
        self.mach_factor * (self.g * self.depth * self.wavelength).sqrt()
    }

    /// The initial potential-flow velocity at `r` (m/s); the surface is `y = 0`.
    pub fn velocity(&self, r: DVec2) -> DVec2 {
        let (k, h) = (self.k(), self.depth * self.wavelength);
        let a = self.amplitude * self.wavelength * self.omega() / (k * h).sinh();
        DVec2::new(
            -a * (k * (r.y + h)).cosh() * (k * r.x).sin(),
            a * (k * (r.y + h)).sinh() * (k * r.x).cos(),
        )
    }

    /// The wave's amplitude as the projection of the fluid's velocity on the initial mode
    /// shape, `c = sum m u . u_0(r) / sum m |u_0(r)|^2` (1 at the start): oscillates as
    /// `cos(omega t) exp(-2 nu k^2 t)`. Unlike the kinetic energy it ignores the acoustic and
    /// settling motion of other shapes that a weakly-compressible start carries.
    pub fn mode_amplitude(&self, sim: &mut Simulation<D2>) -> f64 {
        let world = sim.world_mut();
        let (mut num, mut den) = (0.0, 0.0);
        for (r, u, m) in world
            .query_filtered::<(&Position<D2>, &crate::components::Velocity<D2>, &Mass), With<Fluid>>()
            .iter(world)
        {
            let mode = self.velocity(r.0);
            num += m.0 * u.0.dot(mode);
            den += m.0 * mode.length_squared();
        }
        num / den
    }
}

impl SceneBuild<D2> for StandingWave {
    fn build_with(
        &self,
        output: Option<OutputConfig>,
        extra: impl FnOnce(SimulationBuilder<D2>) -> SimulationBuilder<D2>,
    ) -> SphResult<Simulation<D2>> {
        let dx = self.wavelength / self.n_wavelength as f64;
        let h = self.h_over_dx * dx;
        let depth = self.depth * self.wavelength;
        let layers = wall_layers_for(&crate::kernel::SmoothingKernel::new(self.kernel, h), dx);
        let mut domain = Domain::<D2>::bounded(
            DVec2::new(0.0, -depth - (layers as f64 + 1.0) * dx),
            DVec2::new(self.wavelength, 0.5 * depth),
        );
        domain.periodic = [true, false, false];
        let mut b = Simulation::<D2>::builder()
            .name("standing_wave")
            .domain(domain)
            .kernel(self.kernel, h)
            .eos(WeaklyCompressible::linear(self.rho0, self.c0()))
            .add_boxed_plugin(if self.fourth_moment {
                self.model.corrected_plugin(self.rho0 * self.nu)
            } else {
                self.model.plugin(self.rho0 * self.nu)
            })
            .body_force(DVec2::new(0.0, -self.g))
            .walls(WallBoundary {
                slip: WallSlip::FreeSlip,
                penetration: self.penetration,
            });
        if let DropDensity::Continuity(delta) = self.density {
            b = b.density(DensityForm::Continuity { delta });
        }
        let mut sim = super::finish(b, output, extra)?;
        let (lo, hi) = (DVec2::new(0.0, -depth), DVec2::new(self.wavelength, 0.0));
        sim.spawn_fluid(&fluid_block::<D2>(lo, hi, dx), dx, |r| self.velocity(r));
        let walls = wall_layers::<D2>(lo, hi, dx, layers, [[false; 2], [true, false], [false; 2]]);
        sim.spawn_walls(&walls, dx, |_| DVec2::ZERO);
        // Hydrostatic start: p = rho0 g (-y), through the linear EOS.
        let (rho0, c2, g) = (self.rho0, self.c0() * self.c0(), self.g);
        let hydrostatic = move |r: DVec2| 1.0 + rho0 * g * (-r.y) / (rho0 * c2);
        match self.density {
            DropDensity::Summation => {
                let world = sim.world_mut();
                for (r, mut m) in world
                    .query_filtered::<(&Position<D2>, &mut Mass), With<Fluid>>()
                    .iter_mut(world)
                {
                    m.0 *= hydrostatic(r.0);
                }
            }
            DropDensity::CalibratedSummation => {
                sim.calibrate_masses(rho0)?;
                let world = sim.world_mut();
                for (r, mut m) in world
                    .query_filtered::<(&Position<D2>, &mut Mass), With<Fluid>>()
                    .iter_mut(world)
                {
                    m.0 *= hydrostatic(r.0);
                }
            }
            DropDensity::Continuity(_) => {
                let world = sim.world_mut();
                for (r, mut rho) in world
                    .query_filtered::<(&Position<D2>, &mut Density), With<Fluid>>()
                    .iter_mut(world)
                {
                    rho.0 = rho0 * hydrostatic(r.0);
                }
            }
        }
        sim.initialize()?;
        Ok(sim)
    }
}

/// Least-squares fit of `ln y = c + s t`; returns `s` (1/s).
pub fn fit_rate(samples: &[(f64, f64)]) -> f64 {
    crate::validation::taylor_green::log_slope(samples)
}
