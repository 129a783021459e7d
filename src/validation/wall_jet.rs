//! A jet hitting the top of a wall, for the wall-penetration check
//! ([`crate::systems::walls::penetration`]).
//!
//! A 2D block of water (`0.2 m` wide, `0.2 m` tall, two spacings above the wall) moving down
//! at `U` onto the top face of a free-standing plate as thick as the kernel support (`0.3 m`
//! tall, top face at `y = 0`): the side wall of a tank seen from above. With gravity, free-slip
//! walls, delta-SPH density (Molteni & Colagrossi 2009, `delta = 0.1`) and artificial-viscosity
//! level MCG (`alpha = 0.02`), as the dam break. The water splits over the plate and turns
//! down around its two convex corners, where the wall's pressure is weakest.

use crate::components::*;
use crate::dim::D2;
use crate::domain::Domain;
use crate::error::SphResult;
use crate::kernel::{KernelKind, SmoothingKernel};
use crate::scene::{fluid_block_len, fluid_block_range, wall_layers_for};
use crate::simulation::Simulation;
use crate::systems::density::DensityForm;
use crate::systems::dissipation::MonaghanClearyGingold;
use crate::systems::eos::WeaklyCompressible;
use crate::systems::walls::penetration::WallPenetration;
use crate::systems::walls::{WallBoundary, WallSlip};
use glam::DVec2;

/// The scene's parameters.
#[derive(Copy, Clone, Debug, PartialEq)]
pub struct WallJet {
    /// Jet speed `U` (m/s), downwards.
    pub speed: f64,
    /// `c0 / (U + sqrt(2 g h_j))`: the sound speed over the largest speed expected.
    pub c0_factor: f64,
    /// Particle spacing (m).
    pub dx: f64,
    /// What a particle inside the wall does to the run.
    pub penetration: WallPenetration,
}

impl Default for WallJet {
    fn default() -> Self {
        Self {
            speed: 2.0,
            c0_factor: 10.0,
            dx: 0.01,
            penetration: WallPenetration::Error,
        }
    }
}

impl WallJet {
    /// Gravity (m/s^2), density (kg/m^2), jet width and height (m).
    const G: f64 = 9.81;
    const RHO0: f64 = 1000.0;
    const WIDTH: f64 = 0.2;
    const HEIGHT: f64 = 0.2;

    /// Sound speed (m/s).
    pub fn c0(&self) -> f64 {
        self.c0_factor * (self.speed + (2.0 * Self::G * Self::HEIGHT).sqrt())
    }

    /// Half the plate's thickness (m): `wall_layers_for` layers of cells.
    pub fn plate_half_width(&self) -> f64 {
        let kernel = SmoothingKernel::new(KernelKind::WendlandC2, 1.3 * self.dx);
        0.5 * wall_layers_for(&kernel, self.dx) as f64 * self.dx
    }

    /// Builds the scene (unbounded domain; the water falls on past the plate).
    pub fn build(&self) -> SphResult<Simulation<D2>> {
        let (dx, u) = (self.dx, self.speed);
        let h = 1.3 * dx;
        let nu = 0.02 * h * self.c0() / 8.0;
        let mut sim = Simulation::<D2>::builder()
            .name("wall_jet")
            .domain(Domain::unbounded())
            .kernel(KernelKind::WendlandC2, h)
            .eos(WeaklyCompressible::linear(Self::RHO0, self.c0()))
            .dissipation(MonaghanClearyGingold::new(Self::RHO0 * nu))
            .body_force(DVec2::new(0.0, -Self::G))
            .density(DensityForm::Continuity { delta: 0.1 })
            .walls(WallBoundary {
                slip: WallSlip::FreeSlip,
                penetration: self.penetration,
            })
            .build()?;
        let gap = 2.0 * dx;
        // A rank's share of the jet and of the plate, as in the dam break.
        let share = sim.share();
        let jet = (
            DVec2::new(-0.5 * Self::WIDTH, gap),
            DVec2::new(0.5 * Self::WIDTH, gap + Self::HEIGHT),
        );
        let count = fluid_block_len::<D2>(jet.0, jet.1, dx);
        let range = share.range(count);
        let points = fluid_block_range::<D2>(jet.0, jet.1, dx, range.clone());
        sim.spawn_fluid_from(range.start as u64, &points, dx, |_| DVec2::new(0.0, -u));
        let half = self.plate_half_width();
        let plate = (DVec2::new(-half, -0.3), DVec2::new(half, 0.0));
        let range = share.range(fluid_block_len::<D2>(plate.0, plate.1, dx));
        let walls = fluid_block_range::<D2>(plate.0, plate.1, dx, range.clone());
        sim.spawn_walls_from((count + range.start) as u64, &walls, dx, |_| DVec2::ZERO);
        sim.initialize()?;
        Ok(sim)
    }

    /// Fluid particles inside the plate now, by a brute-force test against the plate's box
    /// (independent of the neighbour list).
    pub fn inside_plate(&self, sim: &mut Simulation<D2>) -> usize {
        let half = self.plate_half_width();
        let world = sim.world_mut();
        world
            .query_filtered::<&Position<D2>, bevy_ecs::prelude::With<Fluid>>()
            .iter(world)
            .filter(|r| r.0.x.abs() < half && r.0.y < 0.0 && r.0.y > -0.3)
            .count()
    }
}
