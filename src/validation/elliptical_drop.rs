//! The elliptical drop of Monaghan (J. Comput. Phys. 110, 1994, 399): an inviscid disc of
//! radius `R` with free surface, started with `u = -A0 x`, `v = A0 y`, stretches into an
//! ellipse whose semi-axes follow (Monaghan 1994)
//!
//! `dA/dt = A^2 (a^4 - 1) / (a^4 + 1)`, `da/dt = -a A`, `a(0) = 1`, `A(0) = A0`,
//!
//! with semi-axes `a R` along x and `R / a` along y. The start is the exact incompressible
//! pressure `p = rho0 A0^2 (R^2 - r^2) / 2`, so no acoustic transient is excited.
//!
//! Semi-axes are measured from second moments (`<x^2> = (a R)^2 / 4` for a uniform ellipse),
//! normalised by the initial disc's own moments so that the lattice's discreteness cancels.

use super::SceneBuild;
use crate::builder::SimulationBuilder;
use crate::components::{Density, Fluid, Mass, Position};
use crate::dim::D2;
use crate::error::SphResult;
use crate::kernel::KernelKind;
use crate::output::OutputConfig;
use crate::simulation::Simulation;
use crate::systems::density::DensityForm;
use crate::systems::eos::WeaklyCompressible;
use bevy_ecs::prelude::With;
use glam::DVec2;

/// How the drop's density is obtained.
#[derive(Copy, Clone, Debug, PartialEq)]
pub enum DropDensity {
    /// Summation (II.13) with equal masses `rho0 dx^2`: the surface layer's density deficit
    /// is a spurious tension.
    Summation,
    /// Summation with masses calibrated so that the initial summation density is the
    /// initial pressure's density exactly (heavier surface particles).
    CalibratedSummation,
    /// The continuity form with density diffusion `delta`.
    Continuity(f64),
}

impl DropDensity {
    /// Name, for output.
    pub fn name(self) -> String {
        match self {
            DropDensity::Summation => "summation".into(),
            DropDensity::CalibratedSummation => "calibrated_summation".into(),
            DropDensity::Continuity(d) => format!("continuity_delta{d}"),
        }
    }
}

/// An elliptical-drop scene.
#[derive(Clone, Debug, PartialEq)]
pub struct EllipticalDrop {
    /// Particles per radius.
    pub n_radius: usize,
    /// `h / dx`.
    pub h_over_dx: f64,
    /// Kernel.
    pub kernel: KernelKind,
    /// Sound speed (m/s).
    pub c0: f64,
    /// Initial strain rate `A0` (1/s).
    pub a0: f64,
    /// Radius `R` (m).
    pub radius: f64,
    /// Density (kg/m^2).
    pub rho0: f64,
    /// Density treatment.
    pub density: DropDensity,
}

impl Default for EllipticalDrop {
    fn default() -> Self {
        Self {
            n_radius: 20,
            h_over_dx: 1.3,
            kernel: KernelKind::WendlandC2,
            c0: 1400.0,
            a0: 100.0,
            radius: 1.0,
            rho0: 1000.0,
            density: DropDensity::Continuity(0.1),
        }
    }
}

/// `(a, A)` of the analytic solution at `t` (RK4 with 1e4 steps per unit of `A0 t`).
pub fn exact_axes(a0: f64, t: f64) -> (f64, f64) {
    let rhs = |a: f64, big: f64| {
        let a4 = a.powi(4);
        (-a * big, big * big * (a4 - 1.0) / (a4 + 1.0))
    };
    let n = ((a0 * t).abs() * 1e4).ceil().max(100.0) as usize;
    let dt = t / n as f64;
    let (mut a, mut big) = (1.0, a0);
    for _ in 0..n {
        let k1 = rhs(a, big);
        let k2 = rhs(a + 0.5 * dt * k1.0, big + 0.5 * dt * k1.1);
        let k3 = rhs(a + 0.5 * dt * k2.0, big + 0.5 * dt * k2.1);
        let k4 = rhs(a + dt * k3.0, big + dt * k3.1);
        a += dt / 6.0 * (k1.0 + 2.0 * k2.0 + 2.0 * k3.0 + k4.0);
        big += dt / 6.0 * (k1.1 + 2.0 * k2.1 + 2.0 * k3.1 + k4.1);
    }
    (a, big)
}

impl EllipticalDrop {
    /// Particle spacing (m).
    pub fn dx(&self) -> f64 {
        self.radius / self.n_radius as f64
    }

    /// The incompressible pressure of the start (Pa).
    pub fn pressure(&self, r: DVec2) -> f64 {
        0.5 * self.rho0 * self.a0 * self.a0 * (self.radius * self.radius - r.length_squared())
    }

    /// `(sqrt <x^2>, sqrt <y^2>)` of the fluid (m), mass-weighted.
    pub fn moments(sim: &mut Simulation<D2>) -> (f64, f64) {
        let world = sim.world_mut();
        let (mut m, mut x2, mut y2, mut cx, mut cy) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for (r, mass) in world
            .query_filtered::<(&Position<D2>, &Mass), With<Fluid>>()
            .iter(world)
        {
            m += mass.0;
            cx += mass.0 * r.0.x;
            cy += mass.0 * r.0.y;
            x2 += mass.0 * r.0.x * r.0.x;
            y2 += mass.0 * r.0.y * r.0.y;
        }
        let (cx, cy) = (cx / m, cy / m);
        ((x2 / m - cx * cx).sqrt(), (y2 / m - cy * cy).sqrt())
    }
}

impl SceneBuild<D2> for EllipticalDrop {
    fn build_with(
        &self,
        output: Option<OutputConfig>,
        extra: impl FnOnce(SimulationBuilder<D2>) -> SimulationBuilder<D2>,
    ) -> SphResult<Simulation<D2>> {
        let dx = self.dx();
        let mut b = Simulation::<D2>::builder()
            .name("elliptical_drop")
            .kernel(self.kernel, self.h_over_dx * dx)
            .eos(WeaklyCompressible::linear(self.rho0, self.c0));
        if let DropDensity::Continuity(delta) = self.density {
            b = b.density(DensityForm::Continuity { delta });
        }
        let mut sim = super::finish(b, output, extra)?;
        let n = self.n_radius as isize;
        let r2 = self.radius * self.radius;
        let points: Vec<DVec2> = (-n..n)
            .flat_map(|j| {
                (-n..n).map(move |i| DVec2::new((i as f64 + 0.5) * dx, (j as f64 + 0.5) * dx))
            })
            .filter(|p| p.length_squared() < r2)
            .collect();
        let (a0, c2) = (self.a0, self.c0 * self.c0);
        sim.spawn_fluid(&points, dx, |r| DVec2::new(-a0 * r.x, a0 * r.y));
        match self.density {
            DropDensity::Summation => {}
            DropDensity::CalibratedSummation => {
                sim.calibrate_masses(self.rho0)?;
                let world = sim.world_mut();
                for (r, mut m) in world.query::<(&Position<D2>, &mut Mass)>().iter_mut(world) {
                    m.0 *= 1.0 + self.pressure(r.0) / (self.rho0 * c2);
                }
            }
            DropDensity::Continuity(_) => {
                let world = sim.world_mut();
                for (r, mut rho) in world
                    .query::<(&Position<D2>, &mut Density)>()
                    .iter_mut(world)
                {
                    rho.0 = self.rho0 * (1.0 + self.pressure(r.0) / (self.rho0 * c2));
                }
            }
        }
        sim.initialize()?;
        Ok(sim)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The integrated ODE keeps its invariant, the kinetic energy of the incompressible flow,
    /// `A^2 (a^4 + 1) / a^2` (free surface, no work done).
    #[test]
    fn analytic_semi_axes_keep_the_invariant() {
        let (a, big) = exact_axes(100.0, 0.0076);
        let inv0 = 100.0f64.powi(2) * 2.0;
        let inv = big * big * (a.powi(4) + 1.0) / (a * a);
        assert!((inv / inv0 - 1.0).abs() < 1e-10, "{inv} vs {inv0}");
        eprintln!("t = 0.0076: a = {a}, semi-major axis {} R", 1.0 / a);
        assert!(
            1.0 / a > 1.5 && 1.0 / a < 2.5,
            "semi-major axis {}",
            1.0 / a
        );
    }
}
