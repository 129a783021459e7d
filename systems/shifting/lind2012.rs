//! Particle shifting (opt-in): moves particles down the gradient of the particle
//! concentration, which keeps the distribution uniform where the plain model lets it pair
//! up or cluster (e.g. Taylor-Green without background pressure).
//!
//! Fickian shifting (Lind et al. 2012, J. Comput. Phys. 231) with the diffusion coefficient of
//! Skillen et al. (2013) and the anti-clumping term of Sun et al. (2017, delta+-SPH):
//! `delta r_i = D sum_j [1 + R (W_ij / W(dx_i))^4] F(r_ij) r_ij V_j` (m), i.e.
//! `-D grad C_i` with `grad_i W_ij = -r_ij F(r_ij)`, `D = A h |u|max dt` (m^2), `dx_i = V_i^(1/n)`,
//! and `|delta r_i|` capped at a fraction of `h`. Applied once per step after the closing kick;
//! the velocity is not corrected, so the shift is a small non-conservative diffusion of the
//! particle positions: it breaks the exact momentum and energy conservation of the model,
//! which is why it is opt-in.

use crate::components::{DenseIndex, Fluid, Position, Velocity, Volume, Wall};
use crate::dim::{Dim, Vector};
use crate::kernel::{Kernel, KernelEval, SmoothingKernel};
use crate::neighbours::NeighbourList;
use crate::resources::{Clock, Domain};
use crate::systems::gather;
use crate::with_kernel;
use bevy_ecs::prelude::*;

/// Shifting parameters.
#[derive(Resource, Copy, Clone, Debug, PartialEq)]
pub struct ParticleShifting {
    /// `A` in `D = A h |u|max dt` (Skillen et al. use 1-6).
    pub coefficient: f64,
    /// `R`, the weight of the anti-clumping term (0.2 in Sun et al.).
    pub tensile: f64,
    /// Cap on `|delta r|` as a fraction of `h`.
    pub max_fraction: f64,
}

impl Default for ParticleShifting {
    fn default() -> Self {
        Self {
            coefficient: 2.0,
            tensile: 0.2,
            max_fraction: 0.05,
        }
    }
}

/// Scratch of the shifting system.
#[derive(Default)]
pub struct ShiftScratch<D: Dim> {
    vol: Vec<f64>,
    delta: Vec<D::Vector>,
}

/// `sum_j [1 + R (W_ij / W(dx_i))^4] F_ij r_ij V_j` per particle (m^-1... times D gives m).
pub fn shift_sums<D: Dim, K: Kernel>(
    list: &NeighbourList<D>,
    h: f64,
    tensile: f64,
    vol: &[f64],
    out: &mut Vec<D::Vector>,
) {
    let kern = KernelEval::<D, K>::new(h);
    list.par_compute(out, |i| {
        let w_ref = kern.w(vol[i].powf(1.0 / D::N as f64));
        let mut acc = D::Vector::ZERO;
        list.for_each_neighbour(i, |j, rij| {
            let r = rij.length();
            let ratio = kern.w(r) / w_ref;
            let r2 = ratio * ratio;
            acc += rij * ((1.0 + tensile * r2 * r2) * kern.f(r) * vol[j]);
        });
        acc
    });
}

/// Shifts the fluid particles (after the closing kick of the step).
pub fn shift_particles<D: Dim>(
    shifting: Res<ParticleShifting>,
    list: Res<NeighbourList<D>>,
    kernel: Res<SmoothingKernel>,
    clock: Res<Clock>,
    domain: Res<Domain<D>>,
    mut particles: Query<(&DenseIndex, &Volume, &Velocity<D>, &mut Position<D>), With<Fluid>>,
    walls: Query<(&DenseIndex, &Volume), (With<Wall>, Without<Fluid>)>,
    mut scratch: Local<ShiftScratch<D>>,
) {
    let ShiftScratch { vol, delta } = &mut *scratch;
    // Walls count in the particle concentration, so the fluid is not drawn into them.
    gather(
        vol,
        list.len(),
        particles
            .iter()
            .map(|(d, v, ..)| (d.0, v.0))
            .chain(walls.iter().map(|(d, v)| (d.0, v.0))),
    );
    let u_max = particles
        .iter()
        .map(|(_, _, u, _)| u.0.length_squared())
        .fold(0.0, f64::max)
        .sqrt();
    let diffusion = shifting.coefficient * kernel.h * u_max * clock.dt;
    if diffusion == 0.0 {
        return;
    }
    with_kernel!(kernel.kind, K => shift_sums::<D, K>(&list, kernel.h, shifting.tensile, vol, delta));
    let cap = shifting.max_fraction * kernel.h;
    for (d, _, _, mut r) in &mut particles {
        let mut dr = delta[d.0 as usize] * diffusion;
        let len = dr.length();
        if len > cap {
            dr *= cap / len;
        }
        r.0 = domain.wrap(r.0 + dr);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::components::Density;
    use crate::dim::D2;
    use crate::systems::{density::summation_density, neighbours::find_neighbours};
    use crate::testing::LatticeWorld;
    use bevy_ecs::system::RunSystemOnce;
    use glam::DVec2;

    fn density_spread(world: &mut World) -> f64 {
        world.run_system_once(find_neighbours::<D2>).unwrap();
        world.run_system_once(summation_density::<D2>).unwrap();
        let rho: Vec<f64> = world.query::<&Density>().iter(world).map(|r| r.0).collect();
        let mean = rho.iter().sum::<f64>() / rho.len() as f64;
        (rho.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / rho.len() as f64).sqrt() / mean
    }

    fn shifted(world: &mut World, steps: usize) {
        world.insert_resource(ParticleShifting {
            max_fraction: 0.2,
            ..Default::default()
        });
        world.resource_mut::<Clock>().dt = 0.05;
        for _ in 0..steps {
            density_spread(world);
            world.run_system_once(shift_particles::<D2>).unwrap();
        }
    }

    /// A perfect periodic lattice is a fixed point: the concentration gradient vanishes.
    #[test]
    fn lattice_is_not_moved() {
        let mut world = LatticeWorld::<D2>::new([12, 12], 0.1, 1.5)
            .velocity(|_| DVec2::X)
            .build();
        let before: Vec<DVec2> = world
            .query::<&Position<D2>>()
            .iter(&world)
            .map(|p| p.0)
            .collect();
        shifted(&mut world, 3);
        for (p, q) in world.query::<&Position<D2>>().iter(&world).zip(before) {
            assert!((p.0 - q).length() < 1e-12, "{} moved from {q}", p.0);
        }
    }

    /// On a disordered arrangement shifting makes the particle distribution more uniform: the
    /// spread of summation density falls.
    #[test]
    fn disorder_is_reduced() {
        let mut world = LatticeWorld::<D2>::new([16, 16], 0.1, 1.5)
            .perturbed(0.35, 7)
            .velocity(|_| DVec2::X)
            .build();
        let before = density_spread(&mut world);
        shifted(&mut world, 20);
        let after = density_spread(&mut world);
        assert!(
            after < 0.5 * before,
            "density spread {before:.3e} -> {after:.3e}"
        );
    }
}
