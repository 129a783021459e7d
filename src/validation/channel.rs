//! Plane Poiseuille and Couette flow between no-slip walls (series solutions from rest), with the parameters
//! of Morris, Fox & Zhu, J. Comput. Phys. 136 (1997) 214: `L = 1e-3 m`, `nu = 1e-6 m^2/s`,
//! `rho0 = 1e3 kg/m^3`, body force `F = 2e-4 m/s^2` (Poiseuille) or top wall speed
//! `v0 = 2.5e-5 m/s` (Couette), both from rest. Periodic along x, walls below `y = 0` and
//! above `y = L`.
//!
//! Series solutions (start from rest):
//! - Poiseuille: `u = F y (L - y) / (2 nu) - sum_{n>=0} 4 F L^2 / (nu pi^3 (2n+1)^3)
//!   sin((2n+1) pi y / L) exp(-(2n+1)^2 pi^2 nu t / L^2)`;
//! - Couette: `u = v0 y / L + sum_{n>=1} 2 v0 / (n pi) (-1)^n sin(n pi y / L)
//!   exp(-nu n^2 pi^2 t / L^2)`.

use super::SceneBuild;
use crate::builder::SimulationBuilder;
use crate::components::{Fluid, Position, Velocity};
use crate::dim::D2;
use crate::domain::Domain;
use crate::error::SphResult;
use crate::kernel::KernelKind;
use crate::output::OutputConfig;
use crate::scene::{Share, fluid_block_range, wall_layers_for, wall_layers_range};
use crate::simulation::Simulation;
use crate::systems::dissipation::PaperDissipation;
use crate::systems::eos::WeaklyCompressible;
use crate::systems::walls::WallBoundary;
use bevy_ecs::prelude::With;
use glam::DVec2;
use std::f64::consts::PI;

/// Which channel flow.
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub enum ChannelFlow {
    /// Driven by a body force along x between fixed walls.
    Poiseuille,
    /// Driven by the top wall moving along x.
    Couette,
}

impl ChannelFlow {
    /// Name, for output.
    pub fn name(self) -> &'static str {
        match self {
            ChannelFlow::Poiseuille => "poiseuille",
            ChannelFlow::Couette => "couette",
        }
    }
}

/// The particle arrangement of a channel scene.
#[derive(Copy, Clone, Debug, PartialEq, Eq, Default)]
pub enum Lattice {
    /// Square lattice, rows `dx = L / ny` apart.
    #[default]
    Square,
    /// Hexagonal lattice: rows `dy = L / ny` apart, `2 dy / sqrt 3` apart within a row, every
    /// other row shifted by half; isotropic in the fourth moments that MCG's shear term
    /// samples, unlike the square lattice.
    Hexagonal,
}

/// A channel scene.
#[derive(Clone, Debug, PartialEq)]
pub struct Channel {
    /// Which flow.
    pub flow: ChannelFlow,
    /// Particles across the channel.
    pub ny: usize,
    /// Particle columns along the periodic x axis (at least enough for 3 cells).
    pub nx: usize,
    /// `h / dx`.
    pub h_over_dx: f64,
    /// Kernel.
    pub kernel: KernelKind,
    /// Dissipation model.
    pub model: PaperDissipation,
    /// Sound speed (m/s); far above the flow speed (Mach ~ 1e-3 by default).
    pub c0: f64,
    /// Channel width `L` (m).
    pub width: f64,
    /// Kinematic viscosity (m^2/s).
    pub nu: f64,
    /// Density (kg/m^3).
    pub rho0: f64,
    /// Poiseuille body force (m/s^2).
    pub force: f64,
    /// Couette top-wall speed (m/s).
    pub wall_speed: f64,
    /// Couette: the top wall stays in place and only its surface moves
    /// ([`SurfaceVelocity`](crate::components::SurfaceVelocity)), instead of the wall
    /// particles being translated.
    pub sliding_lid: bool,
    /// Particle arrangement.
    pub lattice: Lattice,
}

impl Channel {
    /// Morris et al. (1997)'s parameters at `ny` particles across, on a hexagonal lattice at
    /// `h/dx = 2` (the arrangement where the viscous operators' lattice error is below 1%;
    /// see VALIDATION.md).
    pub fn morris1997(flow: ChannelFlow, ny: usize) -> Self {
        Self {
            flow,
            ny,
            nx: 12,
            h_over_dx: 2.0,
            kernel: KernelKind::WendlandC2,
            model: PaperDissipation::MonaghanClearyGingold,
            c0: 0.02,
            width: 1e-3,
            nu: 1e-6,
            rho0: 1e3,
            force: 2e-4,
            wall_speed: 2.5e-5,
            sliding_lid: false,
            lattice: Lattice::Hexagonal,
        }
    }

    /// Particle spacing (m).
    pub fn dx(&self) -> f64 {
        self.width / self.ny as f64
    }

    /// The peak velocity of the steady state (m/s): `F L^2 / (8 nu)` or `v0`.
    pub fn peak(&self) -> f64 {
        match self.flow {
            ChannelFlow::Poiseuille => self.force * self.width * self.width / (8.0 * self.nu),
            ChannelFlow::Couette => self.wall_speed,
        }
    }

    /// The series solution `u(y, t)` (m/s), `0 <= y <= L`, `t > 0`.
    pub fn exact(&self, y: f64, t: f64) -> f64 {
        let (l, nu) = (self.width, self.nu);
        let decay = |k: f64| (-k * k * PI * PI * nu * t / (l * l)).exp();
        match self.flow {
            ChannelFlow::Poiseuille => {
                let f = self.force;
                let mut u = f * y * (l - y) / (2.0 * nu);
                for n in 0..10_000 {
                    let k = (2 * n + 1) as f64;
                    let term = 4.0 * f * l * l / (nu * PI.powi(3) * k.powi(3))
                        * (k * PI * y / l).sin()
                        * decay(k);
                    u -= term;
                    if decay(k) < 1e-18 {
                        break;
                    }
                }
                u
            }
            ChannelFlow::Couette => {
                let v0 = self.wall_speed;
                let mut u = v0 * y / l;
                for n in 1..100_000 {
                    let k = n as f64;
                    let sign = if n % 2 == 0 { 1.0 } else { -1.0 };
                    u += 2.0 * v0 / (k * PI) * sign * (k * PI * y / l).sin() * decay(k);
                    if decay(k) < 1e-18 {
                        break;
                    }
                }
                u
            }
        }
    }

    /// The spacing along a row (m): `dy` on the square lattice, `2 dy / sqrt 3` on the
    /// hexagonal one.
    fn row_spacing(&self) -> f64 {
        match self.lattice {
            Lattice::Square => self.dx(),
            Lattice::Hexagonal => 2.0 * self.dx() / 3f64.sqrt(),
        }
    }

    /// The rank's share ([`Share`]) of the fluid and of the wall positions (m) for `layers`
    /// wall rows, each with the index of its first point in the whole scene's (fluid first,
    /// then walls, row by row from the bottom, x fastest). Each share is generated alone.
    #[allow(clippy::type_complexity)]
    fn particles(&self, layers: usize, share: Share) -> ((usize, Vec<DVec2>), (usize, Vec<DVec2>)) {
        let (dy, nx) = (self.dx(), self.nx);
        let fluid = share.range(nx * self.ny);
        let walls = share.range(nx * 2 * layers);
        match self.lattice {
            Lattice::Square => {
                let (lo, hi) = (DVec2::ZERO, DVec2::new(nx as f64 * dy, self.width));
                let faces = [[false; 2], [true, true], [false; 2]];
                (
                    (
                        fluid.start,
                        fluid_block_range::<D2>(lo, hi, dy, fluid.clone()),
                    ),
                    (
                        walls.start,
                        wall_layers_range::<D2>(lo, hi, dy, layers, faces, walls.clone()),
                    ),
                )
            }
            Lattice::Hexagonal => {
                let dx = self.row_spacing();
                let point = |i: usize, j: isize| {
                    let shift = if j.rem_euclid(2) == 1 { 0.5 } else { 0.0 };
                    DVec2::new((i as f64 + 0.25 + shift) * dx, (j as f64 + 0.5) * dy)
                };
                let (layers, rows) = (layers as isize, self.ny as isize);
                // Wall row w: the `layers` rows below the fluid, then those above it.
                let wall_row = |w: isize| {
                    if w < layers {
                        w - layers
                    } else {
                        rows + w - layers
                    }
                };
                (
                    (
                        fluid.start,
                        fluid
                            .clone()
                            .map(|k| point(k % nx, (k / nx) as isize))
                            .collect(),
                    ),
                    (
                        walls.start,
                        walls
                            .clone()
                            .map(|k| point(k % nx, wall_row((k / nx) as isize)))
                            .collect(),
                    ),
                )
            }
        }
    }

    /// The scene's physics without particles (what a restart loads into).
    pub fn empty(&self, output: Option<OutputConfig>) -> SphResult<Simulation<D2>> {
        self.empty_with(output, |b| b)
    }

    /// [`empty`](Self::empty) with `extra` applied to the builder before the output is
    /// added (a distributed run's decomposition plugin).
    pub fn empty_with(
        &self,
        output: Option<OutputConfig>,
        extra: impl FnOnce(
            crate::builder::SimulationBuilder<D2>,
        ) -> crate::builder::SimulationBuilder<D2>,
    ) -> SphResult<Simulation<D2>> {
        let dx = self.dx();
        let h = self.h_over_dx * dx;
        let layers = self.layers();
        let length = self.nx as f64 * self.row_spacing();
        let pad = (layers as f64 + 1.0) * dx;
        let mut domain =
            Domain::<D2>::bounded(DVec2::new(0.0, -pad), DVec2::new(length, self.width + pad));
        domain.periodic = [true, false, false];
        let mut b = Simulation::<D2>::builder()
            .name(self.flow.name())
            .domain(domain)
            .kernel(self.kernel, h)
            .eos(WeaklyCompressible::linear(self.rho0, self.c0))
            .paper_dissipation(self.model, self.rho0 * self.nu)
            .walls(WallBoundary::default());
        if self.flow == ChannelFlow::Poiseuille {
            b = b.body_force(DVec2::new(self.force, 0.0));
        }
        super::finish(b, output, extra)
    }

    fn layers(&self) -> usize {
        let kernel = crate::kernel::SmoothingKernel::new(self.kernel, self.h_over_dx * self.dx());
        wall_layers_for(&kernel, self.dx())
    }

    /// `max_i |u_x,i - u(y_i, t)| / peak` over the fluid at the simulation's time.
    pub fn linf_rel(&self, sim: &mut Simulation<D2>) -> f64 {
        let t = sim.clock().time;
        let world = sim.world_mut();
        world
            .query_filtered::<(&Position<D2>, &Velocity<D2>), With<Fluid>>()
            .iter(world)
            .map(|(r, u)| (u.0.x - self.exact(r.0.y, t)).abs())
            .fold(0.0, f64::max)
            / self.peak()
    }
}

impl SceneBuild<D2> for Channel {
    fn build_with(
        &self,
        output: Option<OutputConfig>,
        extra: impl FnOnce(SimulationBuilder<D2>) -> SimulationBuilder<D2>,
    ) -> SphResult<Simulation<D2>> {
        let mut sim = self.empty_with(output, extra)?;
        // Each rank of a distributed run spawns only its share of the fluid and of the walls
        // (ids as on one rank); the first exchange sends each particle to its owner.
        let ((first, fluid), (first_wall, walls)) = self.particles(self.layers(), sim.share());
        let volume = self.dx() * self.row_spacing();
        sim.spawn_fluid_from(first as u64, &fluid, volume.sqrt(), |_| DVec2::ZERO);
        let first_wall = (self.nx * self.ny + first_wall) as u64;
        let (top, speed) = (self.width, self.wall_speed);
        let couette = self.flow == ChannelFlow::Couette;
        let lid = |r: DVec2| couette && r.y > top;
        let moving = !self.sliding_lid;
        let entities = sim.spawn_walls_from(first_wall, &walls, volume.sqrt(), |r| {
            if moving && lid(r) {
                DVec2::new(speed, 0.0)
            } else {
                DVec2::ZERO
            }
        });
        if self.sliding_lid {
            for (e, r) in entities.into_iter().zip(&walls) {
                if lid(*r) {
                    sim.world_mut()
                        .entity_mut(e)
                        .insert(crate::components::SurfaceVelocity::<D2>(DVec2::new(
                            speed, 0.0,
                        )));
                }
            }
        }
        // The lattice's own summation density is rho0 up to its quadrature error: start at
        // rest density exactly.
        sim.calibrate_masses(self.rho0)?;
        sim.initialize()?;
        Ok(sim)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn series_solutions_meet_their_limits() {
        let p = Channel::morris1997(ChannelFlow::Poiseuille, 40);
        assert!((p.exact(5e-4, 1e3) - p.peak()).abs() < 1e-12 * p.peak());
        assert!(p.exact(5e-4, 1e-6).abs() < 1e-3 * p.peak());
        // Early on the profile is flat in the middle: u = F t.
        assert!((p.exact(5e-4, 1e-3) - 2e-4 * 1e-3).abs() < 1e-6 * p.peak());
        let c = Channel::morris1997(ChannelFlow::Couette, 40);
        assert!((c.exact(2.5e-4, 1e3) - 0.25 * c.peak()).abs() < 1e-12);
        assert!(c.exact(5e-4, 1e-5).abs() < 1e-3 * c.peak());
        assert!((c.exact(1e-3 - 1e-9, 0.01) - c.peak()).abs() < 1e-3 * c.peak());
    }

    /// The shares of 3 ranks, generated each alone, are the whole scene's points in order, on
    /// both lattices; the walls are `layers` full rows below and above the fluid.
    #[test]
    fn shares_of_the_particles_join_into_the_whole_scene() {
        for lattice in [Lattice::Square, Lattice::Hexagonal] {
            let c = Channel {
                lattice,
                ..Channel::morris1997(ChannelFlow::Couette, 10)
            };
            let layers = c.layers();
            let ((_, fluid), (_, walls)) = c.particles(layers, Share::WHOLE);
            assert_eq!(fluid.len(), c.nx * c.ny);
            assert_eq!(walls.len(), c.nx * 2 * layers);
            let (dy, top) = (c.dx(), c.width);
            assert!(fluid.iter().all(|r| r.y > 0.0 && r.y < top));
            let below = walls
                .iter()
                .filter(|r| r.y < 0.0 && r.y > -(layers as f64) * dy);
            assert_eq!(below.count(), c.nx * layers, "{lattice:?}");
            let (mut f, mut w) = (Vec::new(), Vec::new());
            for rank in 0..3 {
                let ((a, part), (b, part_w)) = c.particles(layers, Share::new(rank, 3));
                assert_eq!((a, b), (f.len(), w.len()), "{lattice:?}: first indices");
                f.extend(part);
                w.extend(part_w);
            }
            assert_eq!((f, w), (fluid, walls), "{lattice:?}");
        }
    }
}
