//! The test kit: lattices, seeded perturbations, hand-built Worlds and tolerance helpers, so
//! that a system test is a few lines.
//!
//! ```
//! use ecsph::prelude::*;
//! use ecsph::testing::*;
//! use bevy_ecs::system::RunSystemOnce;
//!
//! // A periodic 2D lattice at rest density: summation density gives rho0 back.
//! let mut world = LatticeWorld::<D2>::new([16, 16], 0.1, 2.0).rho0(1000.0).build();
//! world.run_system_once(find_neighbours::<D2>).unwrap();
//! world.run_system_once(summation_density::<D2>).unwrap();
//! for rho in world.query::<&Density>().iter(&world) {
//!     assert_rel_close(rho.0, 1000.0, 1e-2);
//! }
//! ```

use crate::clock::Clock;
use crate::components::*;
use crate::dim::{Dim, Vector, pow_n};
use crate::domain::Domain;
use crate::kernel::{KernelKind, SmoothingKernel};
use crate::neighbours::NeighbourList;
use crate::schedule::RunStatus;
use crate::systems::diagnostics::{Diagnostics, DiagnosticsLog};
use crate::systems::eos::{Eos, WeaklyCompressible};
use crate::systems::timestep::TimeStepping;
use bevy_ecs::prelude::*;

pub use crate::math::{SplitMix64, mix64};

pub use crate::scene::{hex_lattice, lattice};

/// `f()` on a rayon pool of `threads` threads, on the portable lanes if `portable` and on
/// the widest otherwise ([`crate::simd::with_path`]: no other caller changes the path
/// meanwhile): how the tests check that a result does not depend on the thread count or the
/// vector unit.
pub fn on_threads<R: Send>(threads: usize, portable: bool, f: impl FnOnce() -> R + Send) -> R {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .expect("a thread pool");
    crate::simd::with_path(portable, || pool.install(f))
}

/// Moves every point by a uniform random offset of at most `amplitude` (m) per axis.
pub fn perturb<V: Vector>(points: &mut [V], amplitude: f64, seed: u64) {
    perturb_from(points, amplitude, seed, 0);
}

/// [`perturb`] for the points `first..` of a sequence (a rank's share of a scene built per
/// rank): each point gets the displacement it gets when the whole sequence is perturbed.
pub fn perturb_from<V: Vector>(points: &mut [V], amplitude: f64, seed: u64, first: usize) {
    let mut rng = SplitMix64::new(seed);
    rng.skip(first as u64 * V::DIM as u64);
    for p in points {
        *p += rng.vector::<V>() * amplitude;
    }
}

/// Relative error `|a - b| / |b|` (absolute when `b == 0`).
pub fn rel_err(a: f64, b: f64) -> f64 {
    if b == 0.0 {
        a.abs()
    } else {
        ((a - b) / b).abs()
    }
}

/// Asserts `|a - b| <= tol |b|`, printing both.
#[track_caller]
pub fn assert_rel_close(a: f64, b: f64, tol: f64) {
    assert!(
        rel_err(a, b) <= tol,
        "{a} differs from {b} by {:.3e} (relative), more than {tol:.1e}",
        rel_err(a, b)
    );
}

/// Asserts `|a - b| <= tol`, printing both.
#[track_caller]
pub fn assert_abs_close(a: f64, b: f64, tol: f64) {
    assert!(
        (a - b).abs() <= tol,
        "{a} differs from {b} by {:.3e}, more than {tol:.1e}",
        (a - b).abs()
    );
}

/// Values per row of [`state_bits`]: `3 + 3 n`.
pub const fn state_bits_width<D: Dim>() -> usize {
    3 + 3 * D::N
}

/// The exact state of every particle this rank owns (ghosts left out), one row of
/// [`state_bits_width`] values per particle, sorted by id: the id, then the bits of `r` and
/// `u`, then of `s`, `rho` and `n` zeros (fluid) or of `p`, a zero and the no-slip velocity
/// (walls). Two runs are bit-identical when their rows are equal; the rows of every rank of
/// a distributed run, merged and sorted, equal one rank's.
pub fn state_bits<D: Dim>(world: &mut World) -> Vec<Vec<u64>> {
    let bits = |v: D::Vector| (0..D::N).map(move |k| v.get(k).to_bits());
    let mut rows: Vec<Vec<u64>> = world
        .query_filtered::<(&ParticleId, &Position<D>, &Velocity<D>, &Entropy, &Density), (With<Fluid>, Without<Ghost>)>()
        .iter(world)
        .map(|(id, r, u, s, rho)| {
            let mut row = vec![id.0];
            row.extend(bits(r.0).chain(bits(u.0)));
            row.extend([s.0.to_bits(), rho.0.to_bits()]);
            row.extend(std::iter::repeat_n(0, D::N));
            row
        })
        .collect();
    let mut walls = world.query_filtered::<(
        &ParticleId,
        &Position<D>,
        &Velocity<D>,
        &Pressure,
        &WallSlipVelocity<D>,
    ), (With<Wall>, Without<Ghost>)>();
    let walls = walls.iter(world).map(|(id, r, u, p, slip)| {
        let mut row = vec![id.0];
        row.extend(bits(r.0).chain(bits(u.0)));
        row.extend([p.0.to_bits(), 0]);
        row.extend(bits(slip.0));
        row
    });
    rows.extend(walls);
    rows.sort_unstable();
    rows
}

/// The resources every built-in system may read, with defaults: a kernel, a domain, the
/// clock, the run status, an empty neighbour list, a linear liquid (`rho0 = 1000`,
/// `c0 = 10`), time stepping and diagnostics.
pub fn insert_default_resources<D: Dim>(
    world: &mut World,
    kernel: SmoothingKernel,
    domain: Domain<D>,
) {
    world.insert_resource(kernel);
    world.insert_resource(domain);
    world.insert_resource(Clock::default());
    world.insert_resource(RunStatus::default());
    world.insert_resource(NeighbourList::<D>::default());
    world.insert_resource(Eos::new(WeaklyCompressible::linear(1000.0, 10.0)));
    world.insert_resource(crate::systems::eos::EosSummary::default());
    world.insert_resource(crate::systems::timestep::StepReport::default());
    world.insert_resource(TimeStepping::default());
    world.insert_resource(Diagnostics::default());
    world.insert_resource(DiagnosticsLog::default());
}

/// Builds a World holding a (periodic, by default) lattice of fluid particles: the
/// smallest scene a system test needs.
#[derive(Clone, Debug)]
pub struct LatticeWorld<D: Dim> {
    counts: [usize; 3],
    dx: f64,
    h_over_dx: f64,
    kernel: KernelKind,
    rho0: f64,
    perturbation: Option<(f64, u64)>,
    periodic: bool,
    velocity: Option<fn(D::Vector) -> D::Vector>,
    points: Option<(Vec<D::Vector>, D::Vector)>,
}

impl<D: Dim> LatticeWorld<D> {
    /// `counts` points per axis (the first `n` used), spacing `dx` (m), `h = h_over_dx * dx`.
    pub fn new(counts: impl Into<Counts>, dx: f64, h_over_dx: f64) -> Self {
        Self {
            counts: counts.into().0,
            dx,
            h_over_dx,
            kernel: KernelKind::WendlandC2,
            rho0: 1000.0,
            perturbation: None,
            periodic: true,
            velocity: None,
            points: None,
        }
    }
    /// Other points than the lattice's (a hexagonal lattice, a packed arrangement) in the
    /// periodic box `[0, lengths]`; each particle's mass is `rho0` times the box volume over
    /// the number of points. `counts` and the perturbation are then unused.
    pub fn at(mut self, points: Vec<D::Vector>, lengths: D::Vector) -> Self {
        self.points = Some((points, lengths));
        self
    }
    /// The kernel (Wendland C2 by default).
    pub fn kernel(mut self, kind: KernelKind) -> Self {
        self.kernel = kind;
        self
    }
    /// Rest density (kg/m^n); masses are `rho0 dx^n`.
    pub fn rho0(mut self, rho0: f64) -> Self {
        self.rho0 = rho0;
        self
    }
    /// Perturbs positions by up to `amplitude * dx` per axis with seed `seed`.
    pub fn perturbed(mut self, amplitude: f64, seed: u64) -> Self {
        self.perturbation = Some((amplitude, seed));
        self
    }
    /// An unbounded domain instead of a periodic box.
    pub fn open(mut self) -> Self {
        self.periodic = false;
        self
    }
    /// Initial velocity field `u(r)` (m/s).
    pub fn velocity(mut self, u: fn(D::Vector) -> D::Vector) -> Self {
        self.velocity = Some(u);
        self
    }
    /// The box length along each axis (m).
    pub fn lengths(&self) -> D::Vector {
        if let Some((_, l)) = &self.points {
            return *l;
        }
        let l = [
            self.counts[0] as f64 * self.dx,
            self.counts[1] as f64 * self.dx,
            self.counts[2] as f64 * self.dx,
        ];
        D::Vector::from_slice(&l[..D::N])
    }
    /// Builds the World.
    pub fn build(&self) -> World {
        let mut world = World::new();
        let domain = if self.periodic {
            Domain::<D>::periodic(D::Vector::ZERO, self.lengths())
        } else {
            Domain::<D>::unbounded()
        };
        let kernel = SmoothingKernel::new(self.kernel, self.h_over_dx * self.dx);
        insert_default_resources::<D>(&mut world, kernel, domain);
        // The particles keep `Q_i^V`, so that a test can read it and run either entropy form.
        crate::systems::dissipation::keep_viscous_force::<D>(&mut world)
            .expect("a new World has no particles yet");
        let (points, mass) = match &self.points {
            Some((points, l)) => {
                let volume: f64 = (0..D::N).map(|k| l.get(k)).product();
                (
                    points.clone(),
                    self.rho0 * volume / points.len().max(1) as f64,
                )
            }
            None => {
                let mut points = lattice::<D>(self.counts, self.dx);
                if let Some((a, seed)) = self.perturbation {
                    perturb(&mut points, a * self.dx, seed);
                }
                (points, self.rho0 * pow_n::<D>(self.dx))
            }
        };
        let particles: Vec<FluidParticle<D>> = points
            .into_iter()
            .enumerate()
            .map(|(k, p)| {
                let u = self.velocity.map_or(D::Vector::ZERO, |f| f(p));
                FluidParticle::new(k as u64, p, u, mass, 0.0)
            })
            .collect();
        world.spawn_batch(particles);
        world
    }
}

/// Points per axis for [`LatticeWorld::new`]: `[nx, ny]` or `[nx, ny, nz]`.
#[derive(Copy, Clone, Debug)]
pub struct Counts(pub [usize; 3]);

impl From<[usize; 2]> for Counts {
    fn from(c: [usize; 2]) -> Self {
        Counts([c[0], c[1], 1])
    }
}

impl From<[usize; 3]> for Counts {
    fn from(c: [usize; 3]) -> Self {
        Counts(c)
    }
}
