use crate::components::*;
use crate::dim::{D2, D3, Dim, Vector};

use crate::neighbours::find_neighbours;
use crate::systems::density::summation_density;
use crate::systems::dissipation::PaperDissipation;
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
/// C2) and the resolution error `~0.05 (k h)^2` (0.5% at `k h = 2 pi / 20`): 8% is twice
/// their sum.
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

mod fourth_moment {
    use super::*;
    use crate::kernel::KernelKind;
    use crate::systems::dissipation::fourth_moment::{
        fourth_moment_correction, isotropic_components, quartic_count,
    };
    use crate::systems::dissipation::{FourthMomentCorrection, PaperDissipation};
    use crate::validation::bulk_viscosity::{
        Arrangement, Polarization, WaveSetup, kappa_over_mu, lattice_shear_factor,
        static_coefficient_on,
    };

    fn axis<D: Dim>(n: usize, h_over_dx: f64, pol: Polarization, corrected: bool) -> f64 {
        let setup = WaveSetup {
            n,
            h_over_dx,
            kernel: KernelKind::WendlandC2,
            model: PaperDissipation::MonaghanClearyGingold,
            mu: MU,
            fourth_moment: corrected,
        };
        static_coefficient_on::<D>(&setup, Arrangement::Lattice, [1, 0, 0], pol)
    }

    /// A shear wave along a lattice axis at h/dx = 1.3: the literal MCG carries the lattice
    /// factor of its fourth moment (0.80 in 2D, 0.86 in 3D, whatever n), the corrected pairs
    /// carry `mu` up to the resolution error, which falls as `(k h)^2`: a quarter per doubling
    /// of n at fixed h/dx.
    #[test]
    fn the_corrected_shear_viscosity_converges_to_mu_at_second_order() {
        let t = Polarization::Transverse;
        for (d3, coarse) in [(false, 20), (true, 10)] {
            let (plain, c1, c2, factor) = if d3 {
                (
                    axis::<D3>(2 * coarse, 1.3, t, false) / MU,
                    axis::<D3>(coarse, 1.3, t, true) / MU,
                    axis::<D3>(2 * coarse, 1.3, t, true) / MU,
                    lattice_shear_factor::<D3>(KernelKind::WendlandC2, 1.3),
                )
            } else {
                (
                    axis::<D2>(2 * coarse, 1.3, t, false) / MU,
                    axis::<D2>(coarse, 1.3, t, true) / MU,
                    axis::<D2>(2 * coarse, 1.3, t, true) / MU,
                    lattice_shear_factor::<D2>(KernelKind::WendlandC2, 1.3),
                )
            };
            // The literal operator sits at its lattice factor, within the resolution error.
            assert!(
                (plain - factor).abs() < 0.02,
                "3D {d3}: {plain} vs {factor}"
            );
            assert!(factor < 0.87, "{factor}");
            let (e1, e2) = ((1.0 - c1).abs(), (1.0 - c2).abs());
            let order = (e1 / e2).log2();
            assert!(
                (1.6..2.4).contains(&order),
                "3D {d3}: errors {e1:.2e}, {e2:.2e}, order {order:.2}"
            );
            assert!(e2 < 0.02, "3D {d3}: {c2}");
        }
    }

    /// The paper's claim direction by direction: with the corrected pairs, `kappa / mu` along a
    /// lattice axis is MCG's 2 (2D) instead of the lattice's 2.8 at h/dx = 1.3.
    #[test]
    fn the_corrected_operator_carries_the_papers_bulk_viscosity_along_an_axis() {
        let n = 40;
        let kappa = |corrected| {
            kappa_over_mu::<D2>(
                axis::<D2>(n, 1.3, Polarization::Longitudinal, corrected),
                axis::<D2>(n, 1.3, Polarization::Transverse, corrected),
            )
        };
        let (plain, corrected) = (kappa(false), kappa(true));
        assert!(plain > 2.5, "{plain}");
        // Both coefficients carry the same relative resolution error, ~ (k h)^2 / 10 here.
        assert!((corrected - 2.0).abs() < 0.02, "{corrected}");
    }

    /// The corrected pairs are still a pair force: momentum and angular momentum conserved to
    /// round-off, heating equal to `-sum u . Q` exactly, and every pair's weight in `[0, 2]`
    /// so that the dissipation is positive, on a disordered open block (free surfaces on
    /// every side) with random velocities.
    #[test]
    fn the_corrected_pairs_conserve_momentum_and_energy() {
        for model in models() {
            let mut w = LatticeWorld::<D2>::new([14, 14], 0.1, 1.5)
                .perturbed(0.25, 3)
                .open()
                .build();
            random_velocities::<D2>(&mut w, 4);
            w.run_system_once(find_neighbours::<D2>).unwrap();
            w.run_system_once(summation_density::<D2>).unwrap();
            model.run_corrected_once::<D2>(&mut w, MU).unwrap();
            let (sum, torque, scale, heat, work) = totals::<D2>(&mut w);
            assert!(sum.length() < 1e-14 * scale, "{model:?}: {sum}");
            if model == PaperDissipation::MonaghanClearyGingold {
                assert!(torque.length() < 1e-13 * scale, "{torque}");
            }
            assert!(
                heat > 0.0 && (heat - work).abs() < 1e-12 * work,
                "{heat} {work}"
            );
            let c = w.resource::<FourthMomentCorrection<D2>>();

            assert_eq!(c.coefficients.len(), 14 * 14 * quartic_count(2));
        }
        let mut w = LatticeWorld::<D3>::new([7, 7, 7], 0.1, 1.3)
            .perturbed(0.2, 5)
            .open()
            .build();
        random_velocities::<D3>(&mut w, 6);
        w.run_system_once(find_neighbours::<D3>).unwrap();
        w.run_system_once(summation_density::<D3>).unwrap();
        PaperDissipation::MonaghanClearyGingold
            .run_corrected_once::<D3>(&mut w, MU)
            .unwrap();
        let (sum, torque, scale, heat, work) = totals::<D3>(&mut w);
        assert!(sum.length() < 1e-14 * scale && torque.length() < 1e-13 * scale);
        assert!(heat > 0.0 && (heat - work).abs() < 1e-12 * work);
    }

    /// The weights restore the isotropic fourth moment exactly on the particle's own
    /// neighbourhood: `sum_j V F r^2 w_i(e) p_I(e) = Gamma_i S_I / (n+2)` on a disordered
    /// arrangement (to round-off; the pair weights use the mean of `i` and `j`, the moments
    /// `i`'s own).
    #[test]
    fn the_weighted_fourth_moment_is_isotropic() {
        use crate::kernel::SmoothingKernel;
        use crate::neighbours::NeighbourList;
        use crate::systems::dissipation::fourth_moment::quartics;
        let mut w = LatticeWorld::<D3>::new([8, 8, 8], 0.1, 1.5)
            .perturbed(0.2, 9)
            .build();
        w.run_system_once(find_neighbours::<D3>).unwrap();
        w.run_system_once(summation_density::<D3>).unwrap();
        w.init_resource::<FourthMomentCorrection<D3>>();
        w.run_system_once(fourth_moment_correction::<D3>).unwrap();
        let mut volume = vec![0.0; 512];
        for (d, v) in w.query::<(&DenseIndex, &Volume)>().iter(&w) {
            volume[d.0 as usize] = v.0;
        }
        let list = w.resource::<NeighbourList<D3>>();
        let kernel = *w.resource::<SmoothingKernel>();
        let c = w.resource::<FourthMomentCorrection<D3>>();
        let s = isotropic_components();
        for i in [0, 100, 511] {
            let d = c.row(i);
            let (mut moment, mut gamma) = ([0.0; 15], volume[i] * kernel.w::<D3>(0.0));
            list.for_each_neighbour(i, |j, rij| {
                let r2 = rij.length_squared();
                let q = quartics(rij);
                let wi = 1.0 + d.iter().zip(&q).map(|(a, b)| a * b).sum::<f64>() / (r2 * r2);
                let omega = volume[j] * kernel.f::<D3>(r2.sqrt()) * r2;
                gamma += volume[j] * kernel.w::<D3>(r2.sqrt());
                for (m, qk) in moment.iter_mut().zip(&q) {
                    *m += omega * wi * qk / (r2 * r2);
                }
            });
            for k in 0..15 {
                let target = gamma * s[k] / 5.0;
                assert!(
                    (moment[k] - target).abs() < 1e-10,
                    "{i} {k}: {} vs {target}",
                    moment[k]
                );
            }
        }
    }

    /// A particle whose neighbours cannot span the quartics (two neighbours) keeps the plain
    /// weights, is counted, and nothing is NaN.
    #[test]
    fn a_sparse_neighbourhood_falls_back_to_the_plain_pairs() {
        let mut w = LatticeWorld::<D2>::new([3, 1], 0.1, 1.3).build();
        w.run_system_once(find_neighbours::<D2>).unwrap();
        w.run_system_once(summation_density::<D2>).unwrap();
        PaperDissipation::MonaghanClearyGingold
            .run_corrected_once::<D2>(&mut w, MU)
            .unwrap();
        let c = w.resource::<FourthMomentCorrection<D2>>();
        assert_eq!(c.singular, 3);
        assert!(c.coefficients.iter().all(|&d| d == 0.0));
    }

    /// The coefficients do not depend on the number of threads.
    #[test]
    fn the_coefficients_are_the_same_on_one_and_two_threads() {
        let run = |threads| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            pool.install(|| {
                let mut w = LatticeWorld::<D2>::new([40, 40], 0.1, 2.0)
                    .perturbed(0.2, 11)
                    .build();
                w.run_system_once(find_neighbours::<D2>).unwrap();
                w.run_system_once(summation_density::<D2>).unwrap();
                w.init_resource::<FourthMomentCorrection<D2>>();
                w.run_system_once(fourth_moment_correction::<D2>).unwrap();
                w.resource::<FourthMomentCorrection<D2>>()
                    .coefficients
                    .clone()
            })
        };
        assert_eq!(run(1), run(2));
    }
}

/// The four-lane pair forms (`DissipationModel::pair4`, what the pair loop calls) equal
/// `pair` bit for bit, lane by lane, for every built-in model in 2D and 3D, on the portable
/// lanes and, where the CPU has them, the AVX2 lanes.
#[test]
fn four_lane_pair_forms_equal_pair_bit_for_bit() {
    use crate::simd::{Lanes, Portable};
    use crate::systems::dissipation::{
        DissipationModel, EspanolRevenga2003, MonaghanClearyGingold, Morris1997,
    };
    fn check<V: Vector, L: Lanes, M: DissipationModel>(m: M) {
        let mut rng = SplitMix64::new(11);
        for _ in 0..200 {
            let u: [V; 4] = std::array::from_fn(|_| rng.vector::<V>());
            let r: [V; 4] = std::array::from_fn(|_| rng.vector::<V>() * 1e-2);
            let r2 = r.map(|r| r.length_squared());
            let comps = |v: [V; 4]| {
                [0, 1, 2].map(|k| L::from_array(v.map(|v| if k < V::DIM { v.get(k) } else { 0.0 })))
            };
            let q = m.pair4::<V, L>(comps(u), comps(r), L::from_array(r2));
            for lane in 0..4 {
                let want = m.pair(u[lane], r[lane], r2[lane]);
                for (k, qk) in q.iter().enumerate().take(V::DIM) {
                    assert_eq!(
                        qk.to_array()[lane].to_bits(),
                        want.get(k).to_bits(),
                        "{m:?}"
                    );
                }
            }
        }
    }
    fn all<L: Lanes>() {
        check::<DVec2, L, _>(MonaghanClearyGingold::new(MU));
        check::<DVec3, L, _>(MonaghanClearyGingold::new(MU));
        check::<DVec2, L, _>(Morris1997 { mu: MU });
        check::<DVec3, L, _>(EspanolRevenga2003::new(MU, 0.5 * MU));
    }
    all::<Portable>();
    #[cfg(target_arch = "x86_64")]
    {
        #[target_feature(enable = "avx2")]
        fn wide() {
            all::<crate::simd::x86::Avx>();
        }
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: AVX2 checked.
            unsafe { wide() };
        }
    }
}
