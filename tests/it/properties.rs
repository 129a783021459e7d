//! Property tests on random particle sets, over every kernel and dissipation model:
//! the neighbour list equals brute force, pair forces sum to zero, MCG exerts no torque,
//! the dissipation is non-negative, the density is II.13's sum.

use bevy_ecs::prelude::*;
use bevy_ecs::system::RunSystemOnce;
use ecsph::prelude::*;
use ecsph::testing::insert_default_resources;
use proptest::prelude::*;

#[derive(Debug, Clone)]
struct Cloud {
    points: Vec<(f64, f64, f64, f64)>,
    h: f64,
    kernel: KernelKind,
    periodic: bool,
}

fn cloud() -> impl Strategy<Value = Cloud> {
    (
        prop::collection::vec(
            (0.0..1.0f64, 0.0..1.0f64, -1.0..1.0f64, -1.0..1.0f64),
            2..80,
        ),
        0.03..0.12f64,
        prop::sample::select(KernelKind::ALL.to_vec()),
        any::<bool>(),
    )
        .prop_map(|(points, h, kernel, periodic)| Cloud {
            points,
            h,
            kernel,
            periodic,
        })
}

fn world(c: &Cloud) -> World {
    let mut w = World::new();
    let domain = if c.periodic {
        Domain::<D2>::periodic(DVec2::ZERO, DVec2::ONE)
    } else {
        Domain::<D2>::unbounded()
    };
    insert_default_resources::<D2>(&mut w, SmoothingKernel::new(c.kernel, c.h), domain);
    for (k, &(x, y, u, v)) in c.points.iter().enumerate() {
        w.spawn(FluidParticle::<D2>::new(
            k as u64,
            DVec2::new(x, y),
            DVec2::new(u, v),
            1e-3,
            0.0,
        ));
    }
    w
}

fn forces(w: &mut World, model: PaperDissipation) {
    w.run_system_once(find_neighbours::<D2>).unwrap();
    w.run_system_once(summation_density::<D2>).unwrap();
    w.run_system_once(equation_of_state::<Eos>).unwrap();
    w.run_system_once(pressure_force::<D2>).unwrap();
    model.run_once::<D2>(w, 0.1).unwrap();
}

fn models() -> impl Strategy<Value = PaperDissipation> {
    prop_oneof![
        Just(PaperDissipation::MonaghanClearyGingold),
        Just(PaperDissipation::Morris),
        (-0.1..0.1f64).prop_map(|lambda| PaperDissipation::Newtonian { lambda }),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]

    #[test]
    fn neighbour_list_equals_brute_force(c in cloud()) {
        let mut w = world(&c);
        w.run_system_once(find_neighbours::<D2>).unwrap();
        let list = w.resource::<NeighbourList<D2>>();
        let domain = w.resource::<Domain<D2>>().clone();
        let radius = c.kernel.support() * c.h;
        let pts: Vec<DVec2> = c.points.iter().map(|p| DVec2::new(p.0, p.1)).collect();
        for i in 0..list.len() {
            let id = list.ids[i] as usize;
            let mut got: Vec<u64> = list.of(i).iter().map(|&j| list.ids[j as usize]).collect();
            got.sort_unstable();
            let want: Vec<u64> = (0..pts.len())
                .filter(|&j| j != id && domain.separation(pts[id], pts[j]).length() < radius)
                .map(|j| j as u64)
                .collect();
            prop_assert_eq!(got, want);
        }
    }

    #[test]
    fn pair_forces_sum_to_zero_density_positive_dissipation_non_negative(c in cloud(), model in models()) {
        let mut w = world(&c);
        forces(&mut w, model);
        // II.13 by brute force over every pair (the self term included): the same positive
        // terms summed in another order, so within n eps of the largest sum (n <= 80 here).
        let kernel = SmoothingKernel::new(c.kernel, c.h);
        let domain = w.resource::<Domain<D2>>().clone();
        let at: Vec<(DVec2, f64)> = w
            .query::<(&Position<D2>, &Density)>()
            .iter(&w)
            .map(|(r, rho)| (r.0, rho.0))
            .collect();
        for &(ri, rho) in &at {
            let want: f64 = at
                .iter()
                .map(|&(rj, _)| 1e-3 * kernel.w::<D2>(domain.separation(ri, rj).length()))
                .sum();
            prop_assert!((rho - want).abs() <= 1e-13 * want, "rho {} against II.13 {}", rho, want);
        }
        let (mut sum, mut scale, mut heat, mut heat_scale) = (DVec2::ZERO, 0.0, 0.0, 0.0);
        for (f, h) in w.query::<(&Force<D2>, &ViscousHeating)>().iter(&w) {
            sum += f.0;
            scale += f.0.length();
            heat += h.0;
            heat_scale += h.0.abs();
            if !matches!(model, PaperDissipation::Newtonian { .. }) {
                prop_assert!(h.0 >= 0.0, "{:?} heating {}", model, h.0);
            }
        }
        prop_assert!(sum.length() <= 1e-12 * scale.max(1e-300), "sum {} scale {}", sum, scale);
        // III.55 with lambda <= mu keeps Phi_D >= 0 (positive definiteness, appendix A).
        // Round-off of a sum of heating shares (W) against their own size.
        prop_assert!(heat >= -1e-12 * heat_scale.max(1e-300), "Phi_D = {}", heat);
    }

    #[test]
    fn mcg_exerts_no_torque(c in cloud()) {
        let c = Cloud { periodic: false, ..c };
        let model = PaperDissipation::MonaghanClearyGingold;
        let mut w = world(&c);
        forces(&mut w, model);
        let (mut torque, mut scale) = (0.0, 0.0);
        for (r, f) in w.query::<(&Position<D2>, &Force<D2>)>().iter(&w) {
            torque += r.0.perp_dot(f.0);
            scale += r.0.length() * f.0.length();
        }
        prop_assert!(torque.abs() <= 1e-12 * scale.max(1e-300), "torque {} scale {}", torque, scale);
    }
}
