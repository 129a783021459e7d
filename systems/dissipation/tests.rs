use crate::components::*;
use crate::dim::{D2, D3, Dim, Vector};

use crate::systems::dissipation::PaperDissipation;
use crate::systems::{density::summation_density, neighbours::find_neighbours};
use crate::testing::{LatticeWorld, SplitMix64};
use bevy_ecs::prelude::*;
use bevy_ecs::system::RunSystemOnce;
use glam::{DVec2, DVec3};

const MU: f64 = 1e-2;

fn models() -> [PaperDissipation; 5] {
    [
        PaperDissipation::MonaghanClearyGingold,
        PaperDissipation::Morris,
        PaperDissipation::Newtonian { lambda: 0.0 },
        PaperDissipation::Newtonian { lambda: MU },
        PaperDissipation::Newtonian { lambda: 2.0 * MU },
    ]
}

/// Runs neighbours, density and one dissipation model on `world`, forces zeroed first.
fn dissipate<D: Dim>(world: &mut World, model: PaperDissipation) {
    world.run_system_once(find_neighbours::<D>).unwrap();
    world.run_system_once(summation_density::<D>).unwrap();
    for mut f in world.query::<&mut Force<D>>().iter_mut(world) {
        f.0 = D::Vector::ZERO;
    }
    model.run_once::<D>(world, MU).unwrap();
}

/// `(sum Q, sum r x Q, sum |Q|, sum heating, -sum u.Q)`.
fn totals<D: Dim>(world: &mut World) -> (DVec3, DVec3, f64, f64, f64) {
    let mut out = (DVec3::ZERO, DVec3::ZERO, 0.0, 0.0, 0.0);
    for (r, u, q, heat) in world
        .query::<(
            &Position<D>,
            &Velocity<D>,
            &ViscousForce<D>,
            &ViscousHeating,
        )>()
        .iter(world)
    {
        out.0 += q.0.to_3d();
        out.1 += r.0.cross3(q.0);
        out.2 += q.0.length();
        out.3 += heat.0;
        out.4 -= u.0.dot(q.0);
    }
    out
}

fn random_velocities<D: Dim>(world: &mut World, seed: u64) {
    let mut rng = SplitMix64::new(seed);
    for mut u in world.query::<&mut Velocity<D>>().iter_mut(world) {
        u.0 = rng.vector::<D::Vector>();
    }
}

#[test]
fn forces_sum_to_zero_and_heating_equals_dissipation_for_every_model() {
    for model in models() {
        let mut w2 = LatticeWorld::<D2>::new([14, 14], 0.1, 1.5)
            .perturbed(0.25, 3)
            .build();
        random_velocities::<D2>(&mut w2, 4);
        dissipate::<D2>(&mut w2, model);
        let (sum, _, scale, heat, work) = totals::<D2>(&mut w2);
        assert!(scale > 0.0);
        assert!(
            sum.length() < 1e-14 * scale,
            "{model:?} 2D: sum Q = {sum}, scale {scale}"
        );
        assert!(
            (heat - work).abs() < 1e-12 * work.abs(),
            "{model:?}: {heat} vs {work}"
        );

        let mut w3 = LatticeWorld::<D3>::new([7, 7, 7], 0.1, 1.3)
            .perturbed(0.25, 5)
            .build();
        random_velocities::<D3>(&mut w3, 6);
        dissipate::<D3>(&mut w3, model);
        let (sum, _, scale, heat, work) = totals::<D3>(&mut w3);
        assert!(
            sum.length() < 1e-14 * scale,
            "{model:?} 3D: sum Q = {sum}, scale {scale}"
        );
        assert!(
            (heat - work).abs() < 1e-12 * work.abs(),
            "{model:?}: {heat} vs {work}"
        );
    }
}

#[test]
fn dissipation_is_non_negative_per_particle_for_mcg_and_morris() {
    for model in [
        PaperDissipation::MonaghanClearyGingold,
        PaperDissipation::Morris,
    ] {
        let mut world = LatticeWorld::<D2>::new([12, 12], 0.1, 1.5)
            .perturbed(0.3, 8)
            .build();
        random_velocities::<D2>(&mut world, 9);
        dissipate::<D2>(&mut world, model);
        for h in world.query::<&ViscousHeating>().iter(&world) {
            assert!(h.0 >= 0.0, "{model:?}: heating {}", h.0);
        }
        assert!(totals::<D2>(&mut world).3 > 0.0);
    }
}

#[test]
fn mcg_gives_no_force_for_rigid_translation_and_rotation() {
    let omega = 3.0;
    for rotate in [false, true] {
        let mut world = LatticeWorld::<D3>::new([6, 6, 6], 0.1, 1.5)
            .perturbed(0.3, 2)
            .open()
            .build();
        for (r, mut u) in world
            .query::<(&Position<D3>, &mut Velocity<D3>)>()
            .iter_mut(&mut world)
        {
            u.0 = if rotate {
                DVec3::new(0.3, -0.2, omega).cross(r.0)
            } else {
                DVec3::new(1.0, -2.0, 0.5)
            };
        }
        dissipate::<D3>(&mut world, PaperDissipation::MonaghanClearyGingold);
        for (q, h) in world
            .query::<(&ViscousForce<D3>, &ViscousHeating)>()
            .iter(&world)
        {
            // u_ij . r_ij = (w x r_ij) . r_ij = 0 exactly up to round-off of the products.
            assert!(q.0.length() < 1e-12, "rotate = {rotate}: Q = {}", q.0);
            assert!(h.0.abs() < 1e-24);
        }
    }
    // Morris resists rigid rotation (force along u_ij), which is why it cannot conserve L.
    let mut world = LatticeWorld::<D2>::new([10, 10], 0.1, 1.5)
        .perturbed(0.3, 2)
        .open()
        .build();
    for (r, mut u) in world
        .query::<(&Position<D2>, &mut Velocity<D2>)>()
        .iter_mut(&mut world)
    {
        u.0 = DVec2::new(-r.0.y, r.0.x) * omega;
    }
    dissipate::<D2>(&mut world, PaperDissipation::Morris);
    let (_, torque, ..) = totals::<D2>(&mut world);
    assert!(
        torque.z < -1e-6,
        "Morris torque on a rigid rotation: {torque}"
    );
}

/// Transverse shear wave `u = (0, U sin kx)` on a periodic lattice: every model's continuum
/// limit is `mu lap(u) = -mu k^2 u` (II.40 with `div u = 0`). The discrete MCG and Morris
/// operators reach it up to the lattice quadrature error (MCG about -4% at h/dx = 2, Wendland
/// C2) and the resolution error `~0.05 (2 pi k h)^2`; 8% covers both at `k h = 2 pi / 20`.
#[test]
fn shear_wave_force_matches_mu_laplacian() {
    let n = 40;
    let dx = 1.0 / n as f64;
    let k = 2.0 * std::f64::consts::PI;
    for model in [
        PaperDissipation::MonaghanClearyGingold,
        PaperDissipation::Morris,
    ] {
        let mut world = LatticeWorld::<D2>::new([n, n], dx, 2.0)
            .velocity(|r| DVec2::new(0.0, (2.0 * std::f64::consts::PI * r.x).sin()))
            .build();
        dissipate::<D2>(&mut world, model);
        let (mut num, mut den) = (0.0, 0.0);
        for (u, q) in world
            .query::<(&Velocity<D2>, &ViscousForce<D2>)>()
            .iter(&world)
        {
            // Force per unit volume f = Q / V; with V ~ dx^2 on the lattice.
            let f = q.0 / (dx * dx);
            num += f.y * u.0.y;
            den += u.0.y * u.0.y;
        }
        let coefficient = -num / den / (k * k);
        let rel = coefficient / MU - 1.0;
        assert!(rel.abs() < 0.08, "{model:?}: mu_eff / mu - 1 = {rel}");
    }
}
