//! The 2D dam break: a water column at rest against the left wall of a closed tank,
//! collapsing under gravity `g`. Two geometries, both in a length unit `a`:
//!
//! - [`DamBreak::default`], Martin & Moyce (1952): a column `a` wide and `2a` high in a tank
//!   `4a` long and `8a` high; time `T = t sqrt(2 g / a)`. The lid is there for long runs: the
//!   thin film that runs up the far wall after the first impact reaches `8a` at 40 particles
//!   across `a` (`T = 7`), and an open tank of that height loses it over the wall.
//! - [`DamBreak::wall_impact`], the geometry of Buchner (2002) as used by Colagrossi &
//!   Landrini (2003) and of Lobovsky et al. (2014): a column `2H` wide and `H` high (`a = H`)
//!   in a tank `5.366 H` long, pressure probes on the far wall; time `T = t sqrt(g / H)`.
//!
//! Free surface by the continuity form of density with delta-SPH diffusion (Antuono et al.
//! 2010's renormalised gradient by default, Molteni & Colagrossi 2009 one field away); walls by the
//! Adami et al. (2012) condition, free-slip, with MCG carrying an artificial viscosity
//! `nu = alpha h c0 / (2 (n + 2))` (the continuum equivalent of Monaghan's `alpha` term), as
//! an inviscid scene needs some dissipation of its acoustic and splash noise.
//!
//! Reported in the dimensionless time `T`: the surge front (the largest `x` of the fluid, plus
//! half a spacing) over `a`; and the pressure at probes on the right wall, kernel-averaged over
//! the fluid around each, over `rho0 g a`.
//!
//! Experiments for comparison: Martin & Moyce, Phil. Trans. R. Soc. A 244 (1952) 312, Fig. 3,
//! `n^2 = 2`, `a = 2.25 in` ([`MARTIN_MOYCE_1952`]); the far-wall pressure of Buchner (2002,
//! PhD thesis, TU Delft; probe at `0.2 H`, [`BUCHNER_2002`]) and of Lobovsky et al. (2014, J.
//! Fluids Struct. 48, 407; `H = 0.3 m`, sensors at 3, 30 and 80 mm, [`LOBOVSKY_2014`]), as
//! digitised in PySPH's `examples/db_exp_data.py`.

use super::SceneBuild;
use crate::builder::SimulationBuilder;
use crate::components::{Density, Fluid, Ghost, Position, Pressure};
use crate::dim::D2;
use crate::domain::Domain;
use crate::error::SphResult;
use crate::kernel::{KernelEval, KernelKind, SmoothingKernel, WendlandC2};
use crate::output::OutputConfig;
use crate::scene::{Tank, spawn_tank, wall_layers_for};
use crate::simulation::Simulation;
use crate::systems::eos::WeaklyCompressible;
use crate::systems::walls::penetration::{WallPenetration, WallPenetrationCount};
use crate::systems::walls::{WallBoundary, WallSlip};
pub use crate::validation::hydrostatic::Diffusion;
use bevy_ecs::prelude::{With, Without};
use glam::DVec2;

/// `(T, front / a)` of Martin & Moyce (1952), Fig. 3, `n^2 = 2`, `a = 2.25 in` (digitised).
pub const MARTIN_MOYCE_1952: [(f64, f64); 5] = [
    (0.832, 1.217),
    (1.219, 1.474),
    (1.997, 2.292),
    (2.547, 2.995),
    (3.345, 4.134),
];

/// `(T = t sqrt(g / H), p / (rho g H))` at the far-wall probe `0.2 H` above the floor, Buchner
/// (2002), as used by Colagrossi & Landrini (2003) (digitised; a subset of the points, the
/// rise of the first impact complete).
pub const BUCHNER_2002: [(f64, f64); 40] = [
    (0.055, 0.000),
    (0.994, 0.0786),
    (1.594, 0.0280),
    (2.084, 0.0112),
    (2.494, 0.0168),
    (2.514, 0.0786),
    (2.512, 0.258),
    (2.611, 0.359),
    (2.590, 0.455),
    (2.599, 0.550),
    (2.628, 0.601),
    (2.678, 0.662),
    (2.728, 0.617),
    (2.738, 0.691),
    (2.828, 0.662),
    (2.868, 0.601),
    (2.968, 0.651),
    (2.988, 0.606),
    (3.109, 0.573),
    (3.249, 0.544),
    (3.519, 0.539),
    (3.649, 0.539),
    (3.909, 0.550),
    (4.189, 0.550),
    (4.509, 0.550),
    (4.869, 0.522),
    (5.149, 0.511),
    (5.399, 0.561),
    (5.648, 0.617),
    (5.767, 0.747),
    (5.806, 0.853),
    (5.836, 0.887),
    (5.917, 0.735),
    (5.989, 0.589),
    (6.199, 0.561),
    (6.308, 0.640),
    (6.460, 0.477),
    (6.749, 0.561),
    (6.970, 0.432),
    (7.360, 0.449),
];

/// Lobovsky et al. (2014), `H = 0.3 m`: `(sensor height / H, [(T = t sqrt(g / H), p / (rho g
/// H))])` for sensors 1, 3 and 4 on the far wall (3, 30, 80 mm; digitised, a subset).
pub const LOBOVSKY_2014: [(f64, &[(f64, f64)]); 3] = [
    (
        0.01,
        &[
            (0.081, 0.023),
            (1.405, 0.000),
            (2.232, 0.015),
            (2.382, 0.004),
            (2.427, 0.173),
            (2.435, 0.908),
            (2.435, 1.973),
            (2.450, 2.843),
            (2.498, 2.040),
            (2.564, 1.953),
            (2.630, 1.725),
            (2.758, 1.335),
            (2.924, 1.062),
            (3.089, 0.883),
            (3.255, 0.775),
            (3.420, 0.718),
            (3.751, 0.707),
            (4.082, 0.599),
            (4.413, 0.559),
            (4.743, 0.578),
            (5.074, 0.573),
            (5.405, 0.544),
            (5.736, 0.621),
            (5.974, 0.909),
            (6.232, 0.839),
            (6.563, 0.766),
            (6.982, 0.618),
        ],
    ),
    (
        0.1,
        &[
            (0.098, 0.006),
            (2.461, 0.006),
            (2.516, 0.083),
            (2.538, 0.395),
            (2.559, 0.668),
            (2.583, 0.995),
            (2.610, 1.291),
            (2.671, 1.495),
            (2.774, 1.518),
            (2.848, 1.480),
            (2.937, 1.306),
            (3.039, 1.131),
            (3.151, 0.872),
            (3.254, 0.693),
            (3.445, 0.616),
            (3.650, 0.572),
            (4.008, 0.564),
            (4.450, 0.603),
            (4.918, 0.611),
            (5.431, 0.592),
            (5.824, 0.687),
            (5.953, 0.927),
            (6.258, 0.902),
            (6.608, 0.696),
            (6.966, 0.649),
        ],
    ),
    (
        0.2667,
        &[
            (0.086, 0.003),
            (2.574, 0.013),
            (2.726, 0.042),
            (2.845, 0.192),
            (2.949, 0.382),
            (3.049, 0.447),
            (3.216, 0.519),
            (3.549, 0.577),
            (3.880, 0.534),
            (4.379, 0.576),
            (4.709, 0.482),
            (5.206, 0.464),
            (5.704, 0.476),
            (5.921, 0.660),
            (5.989, 0.827),
            (6.231, 0.716),
            (6.491, 0.639),
            (6.941, 0.475),
        ],
    ),
];

/// A dam-break scene.
#[derive(Clone, Debug, PartialEq)]
pub struct DamBreak {
    /// The length unit `a` (m): the column width ([`DamBreak::default`]) or height
    /// ([`DamBreak::wall_impact`]).
    pub a: f64,
    /// The water column's width and height over `a`.
    pub column: DVec2,
    /// The tank's length and height over `a` (closed, the column against its left wall).
    pub tank: DVec2,
    /// Particles per `a`.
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
    /// Which density diffusion: Antuono et al. (2010) keeps the hydrostatic state of the
    /// column at rest and near the free surface, Molteni & Colagrossi's (2009) term does not.
    pub diffusion: Diffusion,
    /// `k` of the time unit `T = t sqrt(k g / a)`: 2 for Martin & Moyce, 1 for Buchner and
    /// Lobovsky.
    pub time_factor: f64,
    /// The heights of the pressure probes on the right wall, over `a`.
    pub probes: Vec<f64>,
    /// Fluid particles found inside a wall: [`WallPenetration::PushOut`] here, counted. The
    /// impact on the far wall brings particles to its surface: measured at `n = 40`, the first
    /// at `T = 3.2`, 6e-4 dx deep (VALIDATION.md); `WallPenetration::Error` stops there.
    pub penetration: WallPenetration,
}

impl Default for DamBreak {
    fn default() -> Self {
        Self {
            a: 1.0,
            column: DVec2::new(1.0, 2.0),
            tank: DVec2::new(4.0, 8.0),
            n: 40,
            h_over_dx: 1.3,
            g: 9.81,
            rho0: 1000.0,
            mach_factor: 10.0,
            alpha: 0.02,
            delta: 0.1,
            diffusion: Diffusion::Antuono2010,
            time_factor: 2.0,
            probes: vec![0.2],
            penetration: WallPenetration::PushOut,
        }
    }
}

impl DamBreak {
    /// The wall-impact geometry of Buchner (2002) / Colagrossi & Landrini (2003) and Lobovsky
    /// et al. (2014): a column `2H` wide and `H = a` high in a tank `5.366 H` long, closed at
    /// `3 H`; `n` particles per `H`; probes at the sensor heights of Lobovsky et al. (0.01,
    /// 0.1, 0.2667 H) and Buchner's 0.2 H; `T = t sqrt(g / H)`.
    pub fn wall_impact(h: f64, n: usize) -> Self {
        Self {
            a: h,
            column: DVec2::new(2.0, 1.0),
            tank: DVec2::new(5.366, 3.0),
            n,
            time_factor: 1.0,
            probes: vec![0.01, 0.1, 0.2, 0.2667],
            ..Self::default()
        }
    }

    /// Particle spacing (m).
    pub fn dx(&self) -> f64 {
        self.a / self.n as f64
    }

    /// Sound speed (m/s): `mach_factor` times the free-fall speed from the column's top.
    pub fn c0(&self) -> f64 {
        self.mach_factor * (2.0 * self.g * self.column.y * self.a).sqrt()
    }

    /// The time unit: `t = T sqrt(a / (k g))` (s), `k` = [`DamBreak::time_factor`].
    pub fn time_of(&self, big_t: f64) -> f64 {
        big_t * (self.a / (self.time_factor * self.g)).sqrt()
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

    /// The surge front over `a`: the largest fluid `x` plus half a spacing. In a distributed
    /// run, over every rank's particles (collective: every rank calls it); the same value on
    /// every rank count.
    pub fn front(&self, sim: &mut Simulation<D2>) -> SphResult<f64> {
        let ranks = sim.ranks().cloned();
        let world = sim.world_mut();
        let mut x = [world
            .query_filtered::<&Position<D2>, (With<Fluid>, Without<Ghost>)>()
            .iter(world)
            .map(|r| r.0.x)
            .fold(f64::NEG_INFINITY, f64::max)];
        if let Some(ranks) = ranks {
            ranks.max(&mut x)?;
        }
        Ok((x[0] + 0.5 * self.dx()) / self.a)
    }

    /// The pressure at the first right-wall probe over `rho0 g a` (see [`DamBreak::probes`]).
    pub fn probe(&self, sim: &mut Simulation<D2>) -> SphResult<f64> {
        Ok(self.pressures(sim)?.first().copied().unwrap_or(0.0))
    }

    /// The pressure at each right-wall probe over `rho0 g a`: the Shepard (kernel-weighted)
    /// average of the fluid pressure within the support around the probe; 0 when dry. In a
    /// distributed run, each rank's owned particles' sums added over the ranks (collective);
    /// equal to one rank's to round-off (the order of the additions differs).
    pub fn pressures(&self, sim: &mut Simulation<D2>) -> SphResult<Vec<f64>> {
        let ranks = sim.ranks().cloned();
        let h = self.h_over_dx * self.dx();
        let kern = KernelEval::<D2, WendlandC2>::new(h);
        let at: Vec<DVec2> = self
            .probes
            .iter()
            .map(|y| DVec2::new(self.tank.x * self.a, y * self.a))
            .collect();
        // Per probe: the kernel weights' sum, then the weighted pressures'.
        let mut sums = vec![0.0; 2 * at.len()];
        let world = sim.world_mut();
        for (r, p) in world
            .query_filtered::<(&Position<D2>, &Pressure), (With<Fluid>, Without<Ghost>)>()
            .iter(world)
        {
            for (s, q) in sums.chunks_exact_mut(2).zip(&at) {
                let w = kern.w((r.0 - *q).length());
                s[0] += w;
                s[1] += w * p.0;
            }
        }
        if let Some(ranks) = ranks {
            ranks.sum(&mut sums)?;
        }
        let scale = self.rho0 * self.g * self.a;
        Ok(sums
            .chunks_exact(2)
            .map(|s| if s[0] > 0.0 { s[1] / s[0] / scale } else { 0.0 })
            .collect())
    }
}

impl SceneBuild<D2> for DamBreak {
    fn build_with(
        &self,
        output: Option<OutputConfig>,
        extra: impl FnOnce(SimulationBuilder<D2>) -> SimulationBuilder<D2>,
    ) -> SphResult<Simulation<D2>> {
        let (a, dx) = (self.a, self.dx());
        let h = self.h_over_dx * dx;
        let layers = wall_layers_for(&SmoothingKernel::new(KernelKind::WendlandC2, h), dx);
        let pad = (layers as f64 + 1.0) * dx;
        let tank = self.tank * a;
        let column = self.column * a;
        let nu = self.alpha * h * self.c0() / 8.0;
        let mut b = super::water_tank(
            "dam_break",
            // The box around the closed tank, with room to spare.
            Domain::bounded(
                DVec2::new(-pad - 2.0 * a, -pad),
                DVec2::new(tank.x + pad + 2.0 * a, tank.y + 12.0 * a),
            ),
            h,
            WeaklyCompressible::linear(self.rho0, self.c0()),
            self.rho0 * nu,
            self.g,
            WallBoundary {
                slip: WallSlip::FreeSlip,
                penetration: self.penetration,
            },
        );
        b = self.diffusion.add_to(b, self.delta);
        let mut sim = super::finish(b, output, extra)?;
        // Each rank of a distributed run spawns only its share of the fluid and of the
        // walls; the first exchange sends each particle to its owner.
        spawn_tank(
            &mut sim,
            &Tank {
                fluid: (DVec2::ZERO, column),
                walls: (DVec2::ZERO, tank, [[true, true], [true, true], [false; 2]]),
                dx,
                layers,
                body: None,
            },
        );
        // Hydrostatic start, p = rho0 g (column height - y).
        let (rho0, c2, g) = (self.rho0, self.c0() * self.c0(), self.g);
        let world = sim.world_mut();
        for (r, mut rho) in world
            .query_filtered::<(&Position<D2>, &mut Density), With<Fluid>>()
            .iter_mut(world)
        {
            rho.0 = rho0 + rho0 * g * (column.y - r.0.y) / c2;
        }
        sim.initialize()?;
        Ok(sim)
    }
}
