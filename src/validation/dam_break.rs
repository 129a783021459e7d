//! The 2D dam break: a water column `a` wide and `2a` high at rest against the left wall of
//! a closed tank `4a` long and `8a` high, collapsing under gravity `g`. The lid is there for
//! long runs: the thin film that runs up the far wall after the first impact reaches `8a`
//! at 40 particles across `a` (`T = 7`), and an open tank of that height loses it over the
//! wall.
//!
//! Free surface by the continuity form of density with delta-SPH diffusion; walls by the
//! Adami et al. (2012) condition, free-slip, with MCG carrying an artificial viscosity
//! `nu = alpha h c0 / (2 (n + 2))` (the continuum equivalent of Monaghan's `alpha` term), as
//! an inviscid scene needs some dissipation of its acoustic and splash noise.
//!
//! Reported in the dimensionless time `T = t sqrt(2 g / a)`: the surge front (the largest `x`
//! of the fluid, plus half a spacing) over `a`, 1 at `T = 0`; and the pressure at a probe on
//! the right wall, kernel-averaged over the fluid around it, over `rho0 g a`.
//!
//! Experiment for comparison: Martin & Moyce, Phil. Trans. R. Soc. A 244 (1952) 312, Fig. 3,
//! `n^2 = 2`, `a = 2.25 in` ([`MARTIN_MOYCE_1952`]).

use crate::components::{Density, Fluid, Position, Pressure};
use crate::dim::D2;
use crate::eos::WeaklyCompressible;
use crate::error::SphResult;
use crate::kernel::{KernelEval, KernelKind, SmoothingKernel, WendlandC2};
use crate::output::OutputConfig;
use crate::resources::{DensityForm, Domain, WallBoundary, WallSlip};
use crate::scene::{fluid_block, wall_layers, wall_layers_for};
use crate::simulation::Simulation;
use crate::systems::dissipation::MonaghanClearyGingold;
use crate::systems::walls::penetration::{WallPenetration, WallPenetrationCount};
use bevy_ecs::prelude::With;
use glam::DVec2;

/// `(T, front / a)` of Martin & Moyce (1952), Fig. 3, `n^2 = 2`, `a = 2.25 in` (digitised).
pub const MARTIN_MOYCE_1952: [(f64, f64); 5] = [
    (0.832, 1.217),
    (1.219, 1.474),
    (1.997, 2.292),
    (2.547, 2.995),
    (3.345, 4.134),
];

/// A dam-break scene.
#[derive(Clone, Debug, PartialEq)]
pub struct DamBreak {
    /// Column width `a` (m).
    pub a: f64,
    /// Particles across the column width.
    pub n: usize,
    /// `h / dx`.
    pub h_over_dx: f64,
    /// Gravity (m/s^2).
    pub g: f64,
    /// Density (kg/m^2).
    pub rho0: f64,
    /// Sound speed over `sqrt(2 g 2a)`, the largest free-fall speed.
    pub mach_factor: f64,
    /// Artificial-viscosity coefficient `alpha`.
    pub alpha: f64,
    /// Density-diffusion coefficient `delta`.
    pub delta: f64,
    /// The wall probe's height over `a` (on the right wall).
    pub probe_height: f64,
    /// Fluid particles found inside a wall: [`WallPenetration::PushOut`] here, counted. The
    /// impact on the far wall brings particles to its surface: measured at `n = 40`, the first
    /// at `T = 3.2`, 6e-4 dx deep (VALIDATION.md); `WallPenetration::Error` stops there.
    pub penetration: WallPenetration,
}

impl Default for DamBreak {
    fn default() -> Self {
        Self {
            a: 1.0,
            n: 40,
            h_over_dx: 1.3,
            g: 9.81,
            rho0: 1000.0,
            mach_factor: 10.0,
            alpha: 0.02,
            delta: 0.1,
            probe_height: 0.2,
            penetration: WallPenetration::PushOut,
        }
    }
}

impl DamBreak {
    /// Particle spacing (m).
    pub fn dx(&self) -> f64 {
        self.a / self.n as f64
    }

    /// Sound speed (m/s).
    pub fn c0(&self) -> f64 {
        self.mach_factor * (2.0 * self.g * 2.0 * self.a).sqrt()
    }

    /// The time unit: `t = T sqrt(a / (2 g))` (s).
    pub fn time_of(&self, big_t: f64) -> f64 {
        big_t * (self.a / (2.0 * self.g)).sqrt()
    }

    /// Builds the scene, optionally with Parquet output.
    pub fn build(&self, output: Option<OutputConfig>) -> SphResult<Simulation<D2>> {
        let (a, dx) = (self.a, self.dx());
        let h = self.h_over_dx * dx;
        let layers = wall_layers_for(&SmoothingKernel::new(KernelKind::WendlandC2, h), dx);
        let pad = (layers as f64 + 1.0) * dx;
        let tank = DVec2::new(4.0 * a, 8.0 * a);
        let nu = self.alpha * h * self.c0() / 8.0;
        let mut b = Simulation::<D2>::builder()
            .name("dam_break")
            // The box around the closed tank, with room to spare.
            .domain(Domain::bounded(
                DVec2::new(-pad - 2.0 * a, -pad),
                DVec2::new(tank.x + pad + 2.0 * a, 20.0 * a),
            ))
            .kernel(KernelKind::WendlandC2, h)
            .eos(WeaklyCompressible::linear(self.rho0, self.c0()))
            .dissipation(MonaghanClearyGingold::new(self.rho0 * nu))
            .body_force(DVec2::new(0.0, -self.g))
            .density(DensityForm::Continuity { delta: self.delta })
            .walls(WallBoundary {
                slip: WallSlip::FreeSlip,
                penetration: self.penetration,
            });
        if let Some(o) = output {
            b = b.output(o);
        }
        let mut sim = b.build()?;
        sim.spawn_fluid(
            &fluid_block::<D2>(DVec2::ZERO, DVec2::new(a, 2.0 * a), dx),
            dx,
            |_| DVec2::ZERO,
        );
        let walls = wall_layers::<D2>(
            DVec2::ZERO,
            tank,
            dx,
            layers,
            [[true, true], [true, true], [false; 2]],
        );
        sim.spawn_walls(&walls, dx, |_| DVec2::ZERO);
        // Hydrostatic start, p = rho0 g (2a - y).
        let (rho0, c2, g) = (self.rho0, self.c0() * self.c0(), self.g);
        let world = sim.world_mut();
        for (r, mut rho) in world
            .query_filtered::<(&Position<D2>, &mut Density), With<Fluid>>()
            .iter_mut(world)
        {
            rho.0 = rho0 + rho0 * g * (2.0 * a - r.0.y) / c2;
        }
        sim.initialize()?;
        Ok(sim)
    }

    /// Fluid particles found inside the walls and pushed back out over the steps run, and the
    /// deepest (m).
    pub fn wall_corrections(&self, sim: &Simulation<D2>) -> (u64, u64, f64) {
        sim.world()
            .get_resource::<WallPenetrationCount>()
            .map_or((0, 0, 0.0), |c| {
                (c.total_inside, c.total_corrected, c.deepest_ever)
            })
    }

    /// The surge front over `a`: the largest fluid `x` plus half a spacing.
    pub fn front(&self, sim: &mut Simulation<D2>) -> f64 {
        let world = sim.world_mut();
        let x = world
            .query_filtered::<&Position<D2>, With<Fluid>>()
            .iter(world)
            .map(|r| r.0.x)
            .fold(f64::NEG_INFINITY, f64::max);
        (x + 0.5 * self.dx()) / self.a
    }

    /// The pressure at the right-wall probe over `rho0 g a`: the Shepard (kernel-weighted)
    /// average of the fluid pressure within the support around the probe; 0 when dry.
    pub fn probe(&self, sim: &mut Simulation<D2>) -> f64 {
        let h = self.h_over_dx * self.dx();
        let kern = KernelEval::<D2, WendlandC2>::new(h);
        let at = DVec2::new(4.0 * self.a, self.probe_height * self.a);
        let world = sim.world_mut();
        let (mut sw, mut sp) = (0.0, 0.0);
        for (r, p) in world
            .query_filtered::<(&Position<D2>, &Pressure), With<Fluid>>()
            .iter(world)
        {
            let w = kern.w((r.0 - at).length());
            sw += w;
            sp += w * p.0;
        }
        if sw > 0.0 {
            sp / sw / (self.rho0 * self.g * self.a)
        } else {
            0.0
        }
    }
}
