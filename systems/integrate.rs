//! Kick-drift-kick time integration, with the entropy advanced in the same stages.
//!
//! Step `n -> n+1` with `dt` (s), forces `a_n = Force_n / m` and rates `sdot_n` from the end
//! of the previous step:
//! 1. [`kick_drift`]: `u_(n+1/2) = u_n + dt/2 a_n`, `s_(n+1/2) = s_n + dt/2 sdot_n`,
//!    `r_(n+1) = r_n + dt u_(n+1/2)`; then the prediction `u* = u_(n+1/2) + dt/2 a_n`,
//!    `s* = s_(n+1/2) + dt/2 sdot_n` is written to [`Velocity`] and [`Entropy`].
//! 2. Neighbours, density (recomputed at `r_(n+1)`), EOS, forces and `sdot` are evaluated with
//!    `(r_(n+1), u*, s*)`.
//! 3. [`kick`]: `u_(n+1) = u_(n+1/2) + dt/2 a_(n+1)`, `s_(n+1) = s_(n+1/2) + dt/2 sdot_(n+1)`.
//!
//! The conservative part is the symplectic leapfrog. The dissipative force depends on the
//! velocity; evaluating it at the half-step velocity would make that term first order, while
//! the predicted `u*` differs from `u_(n+1)` by `O(dt^2)`, which keeps the scheme second order
//! (verified by halving `dt` in `tests/conservation.rs`).

use crate::clock::Clock;
use crate::components::{Entropy, EntropyRate, Fluid, Force, HalfStep, Mass, Position, Velocity};
use crate::dim::Dim;
use crate::domain::Domain;
use bevy_ecs::prelude::*;

/// Stage 1: half kick, drift, prediction.
pub fn kick_drift<D: Dim>(
    clock: Res<Clock>,
    domain: Res<Domain<D>>,
    mut particles: Query<
        (
            &mut Position<D>,
            &mut Velocity<D>,
            &mut Entropy,
            &mut HalfStep<D>,
            &Force<D>,
            &Mass,
            &EntropyRate,
        ),
        With<Fluid>,
    >,
) {
    let half = 0.5 * clock.dt;
    let dt = clock.dt;
    let domain = &*domain;
    let one = |r: &mut Position<D>,
               u: &mut Velocity<D>,
               s: &mut Entropy,
               mid: &mut HalfStep<D>,
               f: &Force<D>,
               m: &Mass,
               sdot: &EntropyRate| {
        let du = f.0 * (half / m.0);
        let ds = half * sdot.0;
        mid.velocity = u.0 + du;
        mid.entropy = s.0 + ds;
        r.0 = domain.wrap(r.0 + mid.velocity * dt);
        u.0 = mid.velocity + du;
        s.0 = mid.entropy + ds;
    };
    // Each particle on its own: any split of the chunks gives the same result.
    crate::for_each_particle!(particles, |mut r, mut u, mut s, mut mid, f, m, sdot| {
        one(r, u, s, mid, f, m, sdot)
    });
}

/// Stage 3: closing half kick with the new forces; advances the [`Clock`].
pub fn kick<D: Dim>(
    mut clock: ResMut<Clock>,
    mut particles: Query<
        (
            &mut Velocity<D>,
            &mut Entropy,
            &HalfStep<D>,
            &Force<D>,
            &Mass,
            &EntropyRate,
        ),
        With<Fluid>,
    >,
) {
    let half = 0.5 * clock.dt;
    let one = |u: &mut Velocity<D>,
               s: &mut Entropy,
               mid: &HalfStep<D>,
               f: &Force<D>,
               m: &Mass,
               sdot: &EntropyRate| {
        u.0 = mid.velocity + f.0 * (half / m.0);
        s.0 = mid.entropy + half * sdot.0;
    };
    crate::for_each_particle!(particles, |mut u, mut s, mid, f, m, sdot| {
        one(u, s, mid, f, m, sdot)
    });
    clock.time += clock.dt;
    clock.step += 1;
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dim::D2;
    use crate::testing::LatticeWorld;
    use bevy_ecs::system::RunSystemOnce;
    use glam::DVec2;

    /// A constant force: kick-drift-kick is exact for uniform acceleration,
    /// `r = r0 + u0 t + a t^2 / 2`, `u = u0 + a t`; positions wrap in the periodic box.
    #[test]
    fn constant_acceleration_is_integrated_exactly() {
        let mut world = LatticeWorld::<D2>::new([2, 2], 0.5, 1.3).build();
        let a = DVec2::new(0.3, -0.2);
        let u0 = DVec2::new(0.1, 0.05);
        let mut start = Vec::new();
        for (r, mut u, mut f, m, mut sdot) in world
            .query::<(
                &Position<D2>,
                &mut Velocity<D2>,
                &mut Force<D2>,
                &Mass,
                &mut EntropyRate,
            )>()
            .iter_mut(&mut world)
        {
            u.0 = u0;
            f.0 = a * m.0;
            sdot.0 = 2.0;
            start.push(r.0);
        }
        world.resource_mut::<Clock>().dt = 0.1;
        for _ in 0..10 {
            world.run_system_once(kick_drift::<D2>).unwrap();
            world.run_system_once(kick::<D2>).unwrap();
        }
        let t = world.resource::<Clock>().time;
        assert!((t - 1.0).abs() < 1e-14);
        assert_eq!(world.resource::<Clock>().step, 10);
        let domain = world.resource::<Domain<D2>>().clone();
        for ((r, u, s), r0) in world
            .query::<(&Position<D2>, &Velocity<D2>, &Entropy)>()
            .iter(&world)
            .zip(start)
        {
            let expect = domain.wrap(r0 + u0 * t + a * (0.5 * t * t));
            assert!(
                domain.separation(r.0, expect).length() < 1e-13,
                "{} vs {expect}",
                r.0
            );
            assert!((u.0 - (u0 + a * t)).length() < 1e-14);
            assert!((s.0 - 2.0 * t).abs() < 1e-13);
        }
    }
}
