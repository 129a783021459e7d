//! The 2D hydrostatic tank: water `H` deep at rest in a tank `L` wide under gravity `g`,
//! which must stay at rest.
//!
//! Exact state of the weakly-compressible model (linear EOS `p = c0^2 (rho - rho0)` and
//! `dp/dy = -rho g`): `u = 0`, `rho = rho0 exp(g (H - y) / c0^2)`,
//! `p = rho0 c0^2 (exp(g (H - y) / c0^2) - 1)`, which is `rho0 g (H - y)` to first order in
//! `g H / c0^2` (1% at the default Mach factor 10; the second-order term is +0.5% at the
//! bottom). The scene starts in it.
//!
//! Walls by the Adami et al. (2012) condition (no-slip); density by the continuity form with
//! density diffusion, either Antuono et al. (2010; renormalised gradient, the default) or
//! Molteni & Colagrossi (2009); an artificial viscosity `nu = alpha h c0 / 8` through MCG (as
//! in the dam break) damps the acoustic noise of the start.
//!
//! Reported: the largest spurious speed over `sqrt(g H)`, the pressure error of the fluid
//! particles next to the bottom against `rho0 g H`, and the number of fluid particles found
//! inside the wall region (left of `x = 0`, right of `x = L`, below `y = 0`).

use super::SceneBuild;
use crate::builder::SimulationBuilder;
use crate::components::{Density, Fluid, Mass, Position, Pressure, Velocity};
use crate::dim::D2;
use crate::domain::Domain;
use crate::error::SphResult;
use crate::kernel::{KernelKind, SmoothingKernel};
use crate::output::OutputConfig;
use crate::scene::{Tank, spawn_tank, wall_layers_for};
use crate::simulation::Simulation;
use crate::systems::density::antuono2010::Antuono2010;
use crate::systems::density::molteni_colagrossi2009::ContinuityDensity;
use crate::systems::eos::WeaklyCompressible;
use crate::systems::walls::{WallBoundary, WallSlip};
use bevy_ecs::prelude::With;
use glam::DVec2;

/// Which density diffusion the tank uses.
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub enum Diffusion {
    /// Antuono et al. (2010): Molteni & Colagrossi's term less its linear part.
    Antuono2010,
    /// Molteni & Colagrossi (2009).
    MolteniColagrossi2009,
}

impl Diffusion {
    /// Adds the term with coefficient `delta` to `b`.
    pub fn add_to(self, b: SimulationBuilder<D2>, delta: f64) -> SimulationBuilder<D2> {
        match self {
            Diffusion::Antuono2010 => b.add_plugin(Antuono2010 { delta }),
            Diffusion::MolteniColagrossi2009 => b.add_plugin(ContinuityDensity { delta }),
        }
    }
}

/// A hydrostatic-tank scene.
#[derive(Clone, Debug, PartialEq)]
pub struct HydrostaticTank {
    /// Water depth `H` (m).
    pub depth: f64,
    /// Tank width `L` (m).
    pub width: f64,
    /// Particles over the depth.
    pub n: usize,
    /// `h / dx`.
    pub h_over_dx: f64,
    /// Gravity (m/s^2).
    pub g: f64,
    /// Density (kg/m^2).
    pub rho0: f64,
    /// Sound speed over `sqrt(g H)`.
    pub mach_factor: f64,
    /// Artificial-viscosity coefficient `alpha`.
    pub alpha: f64,
    /// Density-diffusion coefficient `delta`.
    pub delta: f64,
    /// The diffusion term.
    pub diffusion: Diffusion,
}

impl Default for HydrostaticTank {
    fn default() -> Self {
        Self {
            depth: 1.0,
            width: 1.0,
            n: 20,
            h_over_dx: 2.0,
            g: 9.81,
            rho0: 1000.0,
            mach_factor: 10.0,
            alpha: 0.02,
            delta: 0.1,
            diffusion: Diffusion::Antuono2010,
        }
    }
}

/// Puts every fluid particle of `sim` in the hydrostatic state of the linear EOS under water
/// `depth` deep (m) with the free surface at `y = depth`: `rho = rho0 exp(g (depth - y) /
/// c0^2)`, and `m = rho dx^2`, so that each particle keeps the lattice's volume. With
/// `m = rho0 dx^2` the volumes would sum to less than the tank's water, and the pressure
/// gradient's lattice sums (`sum_j V_j r_ji (x) grad W_ij = I`, II.49) would be short by
/// `g (H - y) / c0^2`, which the pressure makes up by a bias of that order.
pub fn hydrostatic_start(
    sim: &mut Simulation<D2>,
    rho0: f64,
    c0: f64,
    g: f64,
    depth: f64,
    dx: f64,
) {
    let c2 = c0 * c0;
    let world = sim.world_mut();
    for (r, mut rho, mut m) in world
        .query_filtered::<(&Position<D2>, &mut Density, &mut Mass), With<Fluid>>()
        .iter_mut(world)
    {
        rho.0 = rho0 * (g * (depth - r.0.y) / c2).exp();
        m.0 = rho.0 * dx * dx;
    }
}

/// What the tank looks like at one time.
#[derive(Copy, Clone, Debug, Default, PartialEq)]
pub struct TankState {
    /// Time (s).
    pub time: f64,
    /// `max |u| / sqrt(g H)`.
    pub max_speed: f64,
    /// `max |p_i - p(y_i)| / (rho0 g H)` over the fluid particles within `2 dx` of the bottom,
    /// with `p(y)` the exact [`HydrostaticTank::pressure`].
    pub bottom_pressure_error: f64,
    /// Mean of `p_i / p(y_i) - 1` over the same particles (a bias of the level).
    pub bottom_pressure_bias: f64,
    /// Fluid particles inside the wall region.
    pub in_walls: usize,
}

impl HydrostaticTank {
    /// Particle spacing (m).
    pub fn dx(&self) -> f64 {
        self.depth / self.n as f64
    }

    /// Sound speed (m/s).
    pub fn c0(&self) -> f64 {
        self.mach_factor * (self.g * self.depth).sqrt()
    }

    /// The exact pressure at height `y` (Pa).
    pub fn pressure(&self, y: f64) -> f64 {
        let c2 = self.c0() * self.c0();
        self.rho0 * c2 * (self.g * (self.depth - y) / c2).exp_m1()
    }

    /// The measured state now.
    pub fn state(&self, sim: &mut Simulation<D2>) -> TankState {
        let time = sim.clock().time;
        let (dx, depth, scale) = (self.dx(), self.depth, self.rho0 * self.g * self.depth);
        let width = self.width;
        let world = sim.world_mut();
        let mut s = TankState {
            time,
            ..Default::default()
        };
        let (mut bias, mut count) = (0.0, 0usize);
        for (r, u, p) in world
            .query_filtered::<(&Position<D2>, &Velocity<D2>, &Pressure), With<Fluid>>()
            .iter(world)
        {
            s.max_speed = s.max_speed.max(u.0.length());
            let r = r.0;
            if r.x < 0.0 || r.x > width || r.y < 0.0 {
                s.in_walls += 1;
            }
            if r.y < 2.0 * dx {
                let exact = self.pressure(r.y);
                s.bottom_pressure_error = s.bottom_pressure_error.max((p.0 - exact).abs() / scale);
                bias += p.0 / exact - 1.0;
                count += 1;
            }
        }
        s.max_speed /= (self.g * depth).sqrt();
        s.bottom_pressure_bias = if count > 0 { bias / count as f64 } else { 0.0 };
        s
    }
}

impl SceneBuild<D2> for HydrostaticTank {
    fn build_with(
        &self,
        output: Option<OutputConfig>,
        extra: impl FnOnce(SimulationBuilder<D2>) -> SimulationBuilder<D2>,
    ) -> SphResult<Simulation<D2>> {
        let (depth, dx) = (self.depth, self.dx());
        let h = self.h_over_dx * dx;
        let layers = wall_layers_for(&SmoothingKernel::new(KernelKind::WendlandC2, h), dx);
        let pad = (layers as f64 + 1.0) * dx;
        let tank = DVec2::new(self.width, 1.5 * depth);
        let nu = self.alpha * h * self.c0() / 8.0;
        let mut b = super::water_tank(
            "hydrostatic_tank",
            Domain::bounded(
                DVec2::new(-pad, -pad),
                DVec2::new(tank.x + pad, 3.0 * depth),
            ),
            h,
            WeaklyCompressible::linear(self.rho0, self.c0()),
            self.rho0 * nu,
            self.g,
            WallBoundary {
                slip: WallSlip::NoSlip,
                ..Default::default()
            },
        );
        b = self.diffusion.add_to(b, self.delta);
        let mut sim = super::finish(b, output, extra)?;
        // Each rank's share of the fluid and of the walls (the tank open at the top).
        spawn_tank(
            &mut sim,
            &Tank {
                fluid: (DVec2::ZERO, DVec2::new(self.width, depth)),
                walls: (DVec2::ZERO, tank, [[true, true], [true, false], [false; 2]]),
                dx,
                layers,
                body: None,
            },
        );
        hydrostatic_start(&mut sim, self.rho0, self.c0(), self.g, depth, dx);
        sim.initialize()?;
        Ok(sim)
    }
}
