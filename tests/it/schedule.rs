//! The step schedule: only the systems a scene asks for, ambiguity detection, user systems
//! composed like built-in ones, thread-count independence, and typed errors.

use crate::common::*;
use bevy_ecs::prelude::*;
use ecsph::prelude::*;

fn liquid() -> WeaklyCompressible {
    WeaklyCompressible::linear(1.0, 10.0)
}

fn has(names: &[String], needle: &str) -> bool {
    names.iter().any(|n| n.contains(needle))
}

#[test]
fn a_minimal_scene_schedules_only_what_it_needs() {
    let mut sim = periodic_box(8, 1.3, None, 0.0, None, liquid(), TimeStepping::default());
    sim.initialize().unwrap();
    let names = sim.system_names();
    for needed in [
        "kick_drift",
        "find_neighbours",
        "summation_density",
        "equation_of_state",
        "clear_forces",
        "pressure_force",
        "kick",
        "time_step",
        "diagnostics",
        "energy_check",
    ] {
        assert!(has(&names, needed), "{needed} missing from {names:?}");
    }
    for absent in ["dissipation", "entropy_rate", "body_force"] {
        assert!(
            !has(&names, absent),
            "{absent} scheduled in an inviscid isentropic scene: {names:?}"
        );
    }
    assert_eq!(names.len(), 10, "{names:?}");

    let mut full = Simulation::<D2>::builder()
        .domain(Domain::periodic(DVec2::ZERO, DVec2::ONE))
        .kernel(KernelKind::WendlandC2, 0.05)
        .eos(liquid())
        .dissipation(Morris1997::new(1e-3))
        .entropy(EntropyForm::Paper)
        .body_force(DVec2::new(0.0, -9.81))
        .build()
        .unwrap();
    full.spawn_fluid(
        &ecsph::testing::lattice::<D2>([20, 20, 1], 0.05),
        0.05,
        |_| DVec2::ZERO,
    );
    full.initialize().unwrap();
    let names = full.system_names();
    // The pressure force and Morris's dissipation share one pair pass (`fused`).
    for needed in [
        "pressure_and_dissipation",
        "Morris1997",
        "entropy_rate",
        "body_force",
    ] {
        assert!(has(&names, needed), "{needed} missing from {names:?}");
    }
    // Systems run in the algorithm's order.
    let pos = |s: &str| names.iter().position(|n| n.contains(s)).unwrap();
    assert!(pos("kick_drift") < pos("find_neighbours"));
    assert!(pos("clear_forces") < pos("Morris1997"));
    assert!(pos("Morris1997") < pos("body_force"));
    assert!(pos("entropy_rate") < pos("integrate::kick<"));
}

/// A user force written like the built-in body force.
fn push_right(mut particles: Query<(&Mass, &mut Force<D2>), With<Fluid>>) {
    for (m, mut f) in &mut particles {
        f.0.x += 2.0 * m.0;
    }
}

#[test]
fn conflicting_user_system_without_a_set_is_an_error_in_a_set_it_is_accepted() {
    let mut sim = periodic_box(8, 1.3, None, 0.0, None, liquid(), TimeStepping::default());
    sim.schedule_mut().add_systems(push_right);
    let err = sim.initialize().unwrap_err();
    let SphError::Schedule(msg) = &err else {
        panic!("expected a schedule error, got {err}")
    };
    assert!(msg.contains("push_right"), "{msg}");
    assert!(
        msg.to_lowercase().contains("ambigu") || msg.contains("conflict"),
        "{msg}"
    );

    let mut sim = periodic_box(8, 1.3, None, 0.0, None, liquid(), TimeStepping::default());
    sim.add_systems(SphSystems::BodyForces, push_right);
    sim.initialize().unwrap();
}

/// A user system in the body-force set gives exactly the trajectory of the built-in body
/// force with the same acceleration.
#[test]
fn user_force_equals_builtin_body_force() {
    let run = |builtin: bool| {
        let dx = 1.0 / 10.0;
        let mut b = Simulation::<D2>::builder()
            .domain(Domain::periodic(DVec2::ZERO, DVec2::ONE))
            .kernel(KernelKind::WendlandC2, 1.3 * dx)
            .eos(liquid())
            .dissipation(MonaghanClearyGingold::new(1e-3));
        if builtin {
            b = b.body_force(DVec2::new(2.0, 0.0));
        }
        let mut sim = b.build().unwrap();
        if !builtin {
            sim.add_systems(SphSystems::BodyForces, push_right);
        }
        sim.spawn_fluid(&ecsph::testing::lattice::<D2>([10, 10, 1], dx), dx, |_| {
            DVec2::ZERO
        });
        sim.run_steps(10).unwrap();
        (state(&mut sim), sim.clock().time)
    };
    let ((a, t), (b, _)) = (run(true), run(false));
    assert_eq!(a, b);
    // A uniform lattice accelerated as a whole: no pressure or viscous force, so u = (2 t, 0).
    for (_, _, u, _) in &a {
        assert!(
            (u.x - 2.0 * t).abs() < 1e-12 && u.y.abs() < 1e-12,
            "{u} at t = {t}"
        );
    }
}

/// An `n` x `n` periodic box with MCG and the pairwise-split heating, random velocities.
fn heated_box(n: usize) -> Simulation<D2> {
    let mut sim = periodic_box(
        n,
        1.3,
        Some(PaperDissipation::MonaghanClearyGingold),
        1e-2,
        Some(EntropyForm::PairwiseSplit),
        liquid(),
        TimeStepping::default(),
    );
    set_velocities(&mut sim, 0.3, 9, |_| DVec2::ZERO);
    sim
}

/// Results are bit-identical with 1 and 2 threads.
#[test]
fn results_do_not_depend_on_the_thread_count() {
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let mut sim = heated_box(40);
            sim.run_steps(15).unwrap();
            (state(&mut sim), sim.diagnostics().clone())
        })
    };
    let (one, d1) = run(1);
    let (two, d2) = run(2);
    assert_eq!(one, two);
    assert_eq!(d1, d2);
}

/// Whole runs are bit-identical on 1, 3 and 7 threads where every parallel loop splits: a
/// Poiseuille channel with no-slip walls (the wall extrapolation, the penetration check)
/// and particle shifting, with more fluid particles than one `systems::PARTICLE_CHUNK`.
#[test]
fn a_wall_scene_with_shifting_is_the_same_on_1_3_and_7_threads() {
    use ecsph::validation::SceneBuild;
    use ecsph::validation::channel::{Channel, ChannelFlow};
    let run = |threads: usize| {
        ecsph::testing::on_threads(threads, false, || {
            let scene = Channel::morris1997(ChannelFlow::Poiseuille, 192);
            let shifted =
                |b: SimulationBuilder<D2>| b.particle_shifting(ParticleShifting::default());
            let mut sim = scene.build_with(None, shifted).unwrap();
            let fluid = sim.particle_count();
            sim.run_steps(15).unwrap();
            let state = ecsph::testing::state_bits::<D2>(sim.world_mut());
            (fluid, state, sim.diagnostics().clone())
        })
    };
    let one = run(1);
    assert!(
        one.0 > ecsph::systems::PARTICLE_CHUNK && one.1.len() > one.0,
        "{} fluid particles, {} in all",
        one.0,
        one.1.len()
    );
    for threads in [3, 7] {
        let other = run(threads);
        assert!(other.1 == one.1, "{threads} threads: another state");
        assert_eq!(other.2, one.2, "{threads} threads");
    }
}

/// The general form (III.55) refuses `lambda < -2 mu / n` (negative bulk viscosity) unless
/// asked; `lambda = -2 mu / n` itself (kappa = 0) and Morris (pairs dissipate `>= 0`) build.
#[test]
fn negative_bulk_viscosity_is_refused_unless_asked() {
    let mu = 0.01;
    let build2 = |m: EspanolRevenga2003| {
        Simulation::<D2>::builder()
            .domain(Domain::periodic(DVec2::ZERO, DVec2::ONE))
            .kernel(KernelKind::WendlandC2, 0.05)
            .eos(liquid())
            .dissipation(m)
            .build()
            .map(|_| ())
    };
    let build3 = |plugin: Box<dyn SphPlugin<D3>>| {
        Simulation::<D3>::builder()
            .domain(Domain::periodic(DVec3::ZERO, DVec3::ONE))
            .kernel(KernelKind::WendlandC2, 0.05)
            .eos(liquid())
            .add_boxed_plugin(plugin)
            .build()
            .map(|_| ())
    };
    let refused = |r: SphResult<()>| {
        matches!(r, Err(SphError::InvalidParameter { name: "lambda", reason, .. })
            if reason.contains("negative bulk viscosity"))
    };
    // 2D: kappa = lambda + mu.
    assert!(refused(build2(EspanolRevenga2003::new(mu, -1.2 * mu))));
    assert_eq!(build2(EspanolRevenga2003::new(mu, -mu)), Ok(()));
    assert_eq!(
        build2(EspanolRevenga2003::new(mu, -1.2 * mu).allowing_negative_bulk_viscosity()),
        Ok(())
    );
    // 3D: kappa = lambda + 2 mu / 3, so lambda = -mu is refused, Morris is not.
    assert!(refused(build3(
        PaperDissipation::Newtonian { lambda: -mu }.plugin::<D3>(mu)
    )));
    assert_eq!(
        build3(
            PaperDissipation::Newtonian {
                lambda: -2.0 * mu / 3.0
            }
            .plugin::<D3>(mu)
        ),
        Ok(())
    );
    assert_eq!(build3(PaperDissipation::Morris.plugin::<D3>(mu)), Ok(()));
}

#[test]
fn bad_scenes_are_typed_errors() {
    let base = || {
        Simulation::<D2>::builder()
            .domain(Domain::periodic(DVec2::ZERO, DVec2::ONE))
            .kernel(KernelKind::WendlandC2, 0.05)
            .eos(liquid())
    };
    // No particles.
    let mut sim = base().build().unwrap();
    assert_eq!(sim.initialize().unwrap_err(), SphError::EmptyScene);
    // Non-positive h, negative mu, missing EOS, support wider than half the box.
    assert!(matches!(
        base()
            .kernel(KernelKind::WendlandC2, 0.0)
            .build()
            .unwrap_err(),
        SphError::InvalidParameter { name: "h", .. }
    ));
    assert!(matches!(
        base()
            .dissipation(MonaghanClearyGingold::new(-1.0))
            .build()
            .unwrap_err(),
        SphError::InvalidParameter { name: "mu", .. }
    ));
    assert!(matches!(
        Simulation::<D2>::builder()
            .kernel(KernelKind::WendlandC2, 0.05)
            .build()
            .unwrap_err(),
        SphError::InvalidParameter { name: "eos", .. }
    ));
    assert!(matches!(
        base()
            .kernel(KernelKind::WendlandC2, 0.3)
            .build()
            .unwrap_err(),
        SphError::SupportTooLarge { axis: 0, .. }
    ));
    // Non-positive sound speed or density, a non-positive fixed step, a NaN position.
    assert!(matches!(
        base()
            .eos(WeaklyCompressible::linear(1.0, 0.0))
            .build()
            .unwrap_err(),
        SphError::InvalidParameter {
            name: "eos reference sound speed",
            ..
        }
    ));
    assert!(matches!(
        base()
            .eos(WeaklyCompressible::linear(-1.0, 10.0))
            .build()
            .unwrap_err(),
        SphError::InvalidParameter {
            name: "eos reference density",
            ..
        }
    ));
    assert!(matches!(
        base()
            .time_stepping(TimeStepping {
                fixed: Some(0.0),
                ..Default::default()
            })
            .build()
            .unwrap_err(),
        SphError::InvalidParameter {
            name: "time_stepping.fixed",
            ..
        }
    ));
    let mut sim = base().build().unwrap();
    sim.spawn(FluidParticle::new(
        4,
        DVec2::new(f64::NAN, 0.5),
        DVec2::ZERO,
        1.0,
        0.0,
    ));
    assert!(matches!(
        sim.initialize().unwrap_err(),
        SphError::InvalidParticle {
            id: 4,
            quantity: "position",
            ..
        }
    ));
    // A particle with zero mass; a NaN velocity.
    let mut sim = base().build().unwrap();
    sim.spawn(FluidParticle::new(
        7,
        DVec2::splat(0.5),
        DVec2::ZERO,
        0.0,
        0.0,
    ));
    let err = sim.initialize().unwrap_err();
    assert!(
        matches!(
            err,
            SphError::InvalidParticle {
                id: 7,
                quantity: "mass",
                ..
            }
        ),
        "{err}"
    );
    let mut sim = base().build().unwrap();
    sim.spawn(FluidParticle::new(
        3,
        DVec2::splat(0.5),
        DVec2::new(f64::NAN, 0.0),
        1.0,
        0.0,
    ));
    assert!(matches!(
        sim.initialize().unwrap_err(),
        SphError::InvalidParticle {
            id: 3,
            quantity: "velocity",
            ..
        }
    ));
    // A particle leaving a bounded box stops the run with the step and the particle named
    // (two lone particles: their density is far below rho0, so the band is opened).
    let mut sim = Simulation::<D2>::builder()
        .domain(Domain::bounded(DVec2::ZERO, DVec2::ONE))
        .kernel(KernelKind::WendlandC2, 0.05)
        .eos(liquid())
        .stability(StabilityChecks {
            density_band: (0.0, f64::INFINITY),
            ..Default::default()
        })
        .build()
        .unwrap();
    spawn_two_particles(&mut sim, DVec2::new(0.99, 0.5), DVec2::new(50.0, 0.0));
    let err = sim.run_steps(100).unwrap_err();
    assert!(
        matches!(err, SphError::OutsideDomain { id: 1, .. }),
        "{err}"
    );
    assert!(err.to_string().contains("particle 1"), "{err}");
}

#[derive(Resource)]
struct NotInserted(f64);

fn needs_a_resource(r: Res<NotInserted>, mut q: Query<&mut Force<D2>>) {
    for mut f in &mut q {
        f.0.x += r.0;
    }
}

fn panics(_q: Query<&Position<D2>>) {
    panic!("user system failed");
}

/// A user system whose resource is missing, or that panics, is a typed error naming the
/// system, not an abort.
#[test]
fn system_failures_are_errors_not_aborts() {
    let mut sim = periodic_box(8, 1.3, None, 0.0, None, liquid(), TimeStepping::default());
    sim.add_systems(SphSystems::BodyForces, needs_a_resource);
    let err = sim.step().unwrap_err();
    let SphError::System(msg) = &err else {
        panic!("{err}")
    };
    assert!(
        msg.contains("needs_a_resource") && msg.contains("NotInserted"),
        "{msg}"
    );

    let mut sim = periodic_box(8, 1.3, None, 0.0, None, liquid(), TimeStepping::default());
    sim.add_systems(SphSystems::Output, panics);
    let err = sim.step().unwrap_err();
    assert!(
        err.to_string().contains("panics") && err.to_string().contains("panicked"),
        "{err}"
    );
}

/// Morris et al.'s (1997) channel at 12 particles across, with the given wall slip.
fn channel(
    flow: ecsph::validation::channel::ChannelFlow,
    sliding_lid: bool,
    slip: WallSlip,
) -> Simulation<D2> {
    use ecsph::validation::channel::Channel;
    let scene = Channel {
        sliding_lid,
        ..Channel::morris1997(flow, 12)
    };
    let mut sim = scene.build(None).unwrap();
    sim.world_mut().insert_resource(WallBoundary {
        slip,
        ..Default::default()
    });
    sim
}

/// A 3D periodic box with the paper's scheme (fourth-moment weights on every pair), 10^3
/// perturbed particles in a shear and a uniform flow.
fn paper_box_3d() -> Simulation<D3> {
    let n = 10;
    let dx = 1.0 / n as f64;
    let mut sim = Simulation::<D3>::builder()
        .domain(Domain::periodic(DVec3::ZERO, DVec3::ONE))
        .kernel(KernelKind::WendlandC2, 1.5 * dx)
        .scheme(Colagrossi2017::new(liquid(), 1e-2))
        .build()
        .unwrap();
    let mut pts = ecsph::testing::lattice::<D3>([n; 3], dx);
    ecsph::testing::perturb(&mut pts, 0.1 * dx, 3);
    sim.spawn_fluid(&pts, dx, |r| DVec3::new((6.0 * r.y).sin(), 0.0, 0.2 * r.x));
    sim
}

/// The pair loops run four neighbours at a time on AVX2 where the CPU has it and on portable
/// lanes elsewhere (`ecsph::simd`); a run is the same bit for bit on both: the 2D box of the
/// test above, a 3D box with the paper's scheme (fourth-moment weights on every pair), and
/// channels with no-slip (a sliding lid) and free-slip walls.
#[test]
fn results_do_not_depend_on_the_vector_unit() {
    use ecsph::simd::{avx2, avx2_available, with_path};
    use ecsph::validation::channel::ChannelFlow;
    if !avx2_available() {
        eprintln!("no AVX2 here: both paths are the portable one, the comparison is empty");
    }
    // Each run holds the path (`with_path`): no other test switches it meanwhile.
    fn both<T: PartialEq + std::fmt::Debug>(run: impl Fn() -> T) {
        let portable = with_path(true, || {
            assert!(!avx2());
            run()
        });
        let wide = with_path(false, || {
            assert_eq!(avx2(), avx2_available());
            run()
        });
        assert_eq!(portable, wide);
    }
    both(|| {
        let mut sim = heated_box(24);
        sim.run_steps(10).unwrap();
        (state(&mut sim), sim.diagnostics().clone())
    });
    both(|| {
        let mut sim = paper_box_3d();
        sim.run_steps(5).unwrap();
        state(&mut sim)
    });
    for (flow, lid, slip) in [
        (ChannelFlow::Couette, true, WallSlip::NoSlip),
        (ChannelFlow::Poiseuille, false, WallSlip::FreeSlip),
    ] {
        both(|| {
            let mut sim = channel(flow, lid, slip);
            sim.run_steps(20).unwrap();
            (state(&mut sim), sim.diagnostics().clone())
        });
    }
}

/// The pressure and dissipation pair passes run fused by default (one pass over the pairs,
/// `F(r_ij)` once per pair; `ecsph::systems::dissipation::fused`); a run is the same bit for bit
/// with the separate passes, which replacing either system puts back, on the scenes of the
/// test above: no walls, the paper's scheme with fourth-moment weights, no-slip and free-slip
/// walls.
#[test]
fn fused_pair_passes_equal_the_separate_passes() {
    use ecsph::systems::dissipation::fused::METADATA_KEY;
    use ecsph::systems::pressure::pressure_force;
    use ecsph::validation::channel::ChannelFlow;
    fn both<D: Dim, T: PartialEq + std::fmt::Debug>(
        make: impl Fn() -> Simulation<D>,
        run: impl Fn(&mut Simulation<D>) -> T,
    ) {
        let mut fused = make();
        let meta = |sim: &Simulation<D>| {
            sim.world()
                .resource::<RunMetadata>()
                .get(METADATA_KEY)
                .map(str::to_owned)
        };
        assert!(
            meta(&fused).is_some_and(|m| m.starts_with("pressure_force+")),
            "{:?}",
            meta(&fused)
        );
        assert!(!fused.has_system(pressure_force::<D>));
        let a = run(&mut fused);
        let mut separate = make();
        separate
            .replace_system(pressure_force::<D>, pressure_force::<D>)
            .unwrap();
        assert_eq!(meta(&separate).as_deref(), Some("no"));
        let b = run(&mut separate);
        assert_eq!(a, b);
    }
    both(
        || heated_box(24),
        |sim| {
            sim.run_steps(10).unwrap();
            (state(sim), sim.diagnostics().clone())
        },
    );
    both(paper_box_3d, |sim| {
        sim.run_steps(5).unwrap();
        state(sim)
    });
    for (flow, lid, slip) in [
        (ChannelFlow::Couette, true, WallSlip::NoSlip),
        (ChannelFlow::Poiseuille, false, WallSlip::FreeSlip),
    ] {
        both(
            || channel(flow, lid, slip),
            |sim| {
                sim.run_steps(20).unwrap();
                (state(sim), sim.diagnostics().clone())
            },
        );
    }
}

/// The fusion never gets in a user's way: a scene that asks for the separate passes keeps
/// them, replacing the dissipation system puts the pressure force back in its own set, and a
/// scene without the built-in pressure force is not fused.
#[test]
fn fusion_is_an_implementation_a_scene_can_opt_out_of() {
    use ecsph::systems::dissipation::fused::{
        METADATA_KEY, SeparatePairLoops, pressure_and_dissipation,
    };
    use ecsph::systems::dissipation::{MonaghanClearyGingold, dissipation};
    use ecsph::systems::pressure::pressure_force;
    let builder = || {
        Simulation::<D2>::builder()
            .domain(Domain::periodic(DVec2::ZERO, DVec2::ONE))
            .kernel(KernelKind::WendlandC2, 0.13)
            .eos(liquid())
            .dissipation(MonaghanClearyGingold::new(1e-2))
    };
    let meta = |sim: &Simulation<D2>| {
        sim.world()
            .resource::<RunMetadata>()
            .get(METADATA_KEY)
            .map(str::to_owned)
    };
    let fused = pressure_and_dissipation::<D2, MonaghanClearyGingold>;
    let sim = builder().build().unwrap();
    assert_eq!(meta(&sim).as_deref(), Some("pressure_force+mcg"));
    assert!(sim.has_system(fused));
    assert!(!sim.has_system(pressure_force::<D2>));

    let sim = builder().add_plugin(SeparatePairLoops).build().unwrap();
    assert_eq!(meta(&sim).as_deref(), Some("no"));
    assert!(sim.has_system(pressure_force::<D2>));
    assert!(sim.has_system(dissipation::<D2, MonaghanClearyGingold>));
    assert!(!sim.has_system(fused));

    let mut sim = builder().build().unwrap();
    let dx = 0.125;
    sim.spawn_fluid(&ecsph::testing::lattice::<D2>([8, 8, 1], dx), dx, |_| {
        DVec2::ZERO
    });
    fn user_dissipation() {}
    sim.replace_system(dissipation::<D2, MonaghanClearyGingold>, user_dissipation)
        .unwrap();
    assert!(sim.has_system(pressure_force::<D2>));
    sim.initialize().unwrap();
    let names = sim.system_names();
    let pos = |s: &str| names.iter().position(|n| n.contains(s)).unwrap();
    assert!(pos("pressure_force") < pos("user_dissipation"), "{names:?}");
    assert!(!has(&names, "pressure_and_dissipation"), "{names:?}");

    let sim = builder()
        .without_family::<ecsph::systems::pressure::PressureFamily>()
        .build()
        .unwrap();
    assert_eq!(meta(&sim), None);
    assert!(sim.has_system(dissipation::<D2, MonaghanClearyGingold>));
}

/// The heated box of `n`^2 with each pair stored once (`HalfPairLoops`) or not, with the
/// Fickian shifting (velocity correction on, so that all three of its pair sums run) or not.
fn pair_storage_box(n: usize, half: bool, shifting: bool) -> Simulation<D2> {
    skinned_box(n, half, shifting, None)
}

fn skinned_box(n: usize, half: bool, shifting: bool, skin: Option<f64>) -> Simulation<D2> {
    perturbed_box(n, EntropyForm::PairwiseSplit, |mut b| {
        if half {
            b = b.add_plugin(HalfPairLoops);
        }
        if let Some(skin) = skin {
            b = b.add_plugin(NeighbourSkin { skin });
        }
        if shifting {
            b = b.particle_shifting(ParticleShifting {
                correct_velocity: true,
                ..Default::default()
            });
        }
        b
    })
}

/// A perturbed periodic lattice of `n^2` particles with MCG, the entropy in `form` and random
/// velocities; `configure` adds the plugins a test varies.
fn perturbed_box(
    n: usize,
    form: EntropyForm,
    configure: impl FnOnce(SimulationBuilder<D2>) -> SimulationBuilder<D2>,
) -> Simulation<D2> {
    let dx = 1.0 / n as f64;
    let b = Simulation::<D2>::builder()
        .domain(Domain::periodic(DVec2::ZERO, DVec2::ONE))
        .kernel(KernelKind::WendlandC2, 1.3 * dx)
        .eos(liquid())
        .paper_dissipation(PaperDissipation::MonaghanClearyGingold, 1e-2)
        .entropy(form);
    let mut sim = configure(b).build().unwrap();
    let mut pts = ecsph::testing::lattice::<D2>([n, n, 1], dx);
    ecsph::testing::perturb(&mut pts, 0.1 * dx, 17);
    sim.spawn_fluid(&pts, dx, |_| DVec2::ZERO);
    set_velocities(&mut sim, 0.3, 9, |_| DVec2::ZERO);
    sim
}

/// Each pair once gives the full lists' run to round-off: the same pairs, each sum in another
/// order. Over 20 steps of the heated box (1.3e-3 s, about 0.4 of a sound crossing of the
/// kernel support), positions agree to 1e-12 dx and velocities, entropies and energies to
/// 1e-9 of their scale: round-off (1e-16 per operation) amplified by the step's sensitivity,
/// far below any discretisation error. The half run is the same bit for bit on 1 and
/// 2 threads, and the pair forces' antisymmetry keeps the momentum to round-off. With the
/// Fickian shifting (its three pair sums in half form) the same holds for the positions,
/// velocities and energies, and the shift's recorded work agrees to 1e-9 of itself.
#[test]
fn half_pair_loops_give_the_full_lists_run_to_round_off() {
    for shifting in [false, true] {
        half_against_full(shifting);
    }
}

fn half_against_full(shifting: bool) {
    use ecsph::neighbours::PAIR_STORAGE_KEY;
    let n = 48;
    let run = |half: bool, threads: usize| {
        ecsph::testing::on_threads(threads, false, || {
            let mut sim = pair_storage_box(n, half, shifting);
            let storage = sim
                .world()
                .resource::<RunMetadata>()
                .get(PAIR_STORAGE_KEY)
                .map(str::to_owned);
            assert_eq!(storage.as_deref(), half.then_some("half"));
            let p0 = sim
                .initialize()
                .map(|_| sim.diagnostics().momentum)
                .unwrap();
            sim.run_steps(20).unwrap();
            let work = sim.world().get_resource::<ShiftingWork>().copied();
            (state(&mut sim), sim.diagnostics().clone(), p0, work)
        })
    };
    let (full, df, _, wf) = run(false, 2);
    let (half, dh, p0, wh) = run(true, 1);
    let (half2, dh2, _, wh2) = run(true, 2);
    assert_eq!(half, half2);
    assert_eq!(dh, dh2);
    assert_eq!(wh, wh2);
    if let (Some(wf), Some(wh)) = (wf, wh) {
        assert!(wf.kinetic != 0.0 && wf.mechanical != 0.0, "{wf:?}");
        assert!(
            (wf.kinetic - wh.kinetic).abs() < 1e-9 * wf.kinetic.abs(),
            "{wf:?} {wh:?}"
        );
        assert!(
            (wf.mechanical - wh.mechanical).abs() < 1e-9 * wf.mechanical.abs(),
            "{wf:?} {wh:?}"
        );
    } else {
        assert!(!shifting && wf.is_none() && wh.is_none());
    }
    let dx = 1.0 / n as f64;
    let umax = same_to_round_off(n, (&full, &df), (&half, &dh));
    // Total momentum: sum of m u, of size m umax sqrt(N) at most for random velocities. The
    // shifting's velocity correction does not conserve it.
    let scale = dx * dx * umax * n as f64;
    assert!(
        shifting || (dh.momentum - p0).length() < 1e-13 * scale,
        "{:?}",
        dh.momentum - p0
    );
}

/// Two runs of the `n x n` box that differ in summation order only: positions within
/// 1e-12 dx, velocities, entropies and energies within 1e-9 of their scale. Returns the
/// largest speed of `a`.
fn same_to_round_off(
    n: usize,
    (a, da): (&[(u64, DVec2, DVec2, f64)], &Diagnostics),
    (b, db): (&[(u64, DVec2, DVec2, f64)], &Diagnostics),
) -> f64 {
    let dx = 1.0 / n as f64;
    let umax = a.iter().map(|p| p.2.length()).fold(0.0, f64::max);
    let smax = a.iter().map(|p| p.3.abs()).fold(0.0, f64::max);
    assert_eq!(a.len(), b.len());
    for (x, y) in a.iter().zip(b) {
        assert_eq!(x.0, y.0);
        assert!((x.1 - y.1).length() < 1e-12 * dx, "{x:?} vs {y:?}");
        assert!((x.2 - y.2).length() < 1e-9 * umax, "{x:?} vs {y:?}");
        assert!((x.3 - y.3).abs() < 1e-9 * smax, "{x:?} vs {y:?}");
    }
    assert!((da.kinetic - db.kinetic).abs() < 1e-9 * da.kinetic);
    assert!((da.internal - db.internal).abs() < 1e-9 * da.kinetic);
    umax
}

/// A Verlet skin keeps the rebuilt lists' run to round-off: the same pairs within the
/// support, in the order of the last build. Over 40 steps of the heated box (full and half
/// lists, with and without the Fickian shifting, which moves the particles once more per
/// step) the list is rebuilt on some steps and reused on others, and positions agree to
/// 1e-12 dx, velocities, entropies and energies to 1e-9 of their scale, as for the half
/// lists above; the skinned run is the same bit for bit on 1 and 2 threads. A skin outside
/// `(0, 1]` and a scene with walls are refused when built.
#[test]
fn neighbour_skin_gives_the_rebuilt_lists_run_to_round_off() {
    let n = 48;
    let steps = 40;
    for (half, shifting) in [(false, false), (true, false), (true, true)] {
        let run = |skin: Option<f64>, threads: usize| {
            ecsph::testing::on_threads(threads, false, || {
                let mut sim = skinned_box(n, half, shifting, skin);
                sim.initialize().unwrap();
                let before = sim.world().resource::<NeighbourList<D2>>().builds;
                sim.run_steps(steps).unwrap();
                let builds = sim.world().resource::<NeighbourList<D2>>().builds - before;
                (state(&mut sim), sim.diagnostics().clone(), builds)
            })
        };
        let (plain, dp, every) = run(None, 2);
        let (skinned, ds, builds) = run(Some(0.1), 1);
        let (skinned2, ds2, builds2) = run(Some(0.1), 2);
        assert_eq!(every, steps);
        assert!(
            builds > 1 && builds < steps,
            "{builds} builds in {steps} steps"
        );
        assert_eq!((&skinned, &ds, builds), (&skinned2, &ds2, builds2));
        same_to_round_off(n, (&plain, &dp), (&skinned, &ds));
        eprintln!("half {half} shifting {shifting}: {builds} builds in {steps} steps");
    }
    for skin in [0.0, -0.1, 1.5, f64::NAN] {
        let err = Simulation::<D2>::builder()
            .domain(Domain::periodic(DVec2::ZERO, DVec2::ONE))
            .kernel(KernelKind::WendlandC2, 0.065)
            .eos(liquid())
            .add_plugin(NeighbourSkin { skin })
            .build()
            .err();
        assert!(
            matches!(err, Some(SphError::InvalidParameter { .. })),
            "{skin}: {err:?}"
        );
    }
    let err = Simulation::<D2>::builder()
        .domain(Domain::periodic(DVec2::ZERO, DVec2::ONE))
        .kernel(KernelKind::WendlandC2, 0.065)
        .eos(liquid())
        .walls(WallBoundary::default())
        .add_plugin(NeighbourSkin::default())
        .build()
        .err();
    assert!(
        matches!(
            err,
            Some(SphError::Incompatible {
                plugin: "NeighbourSkin",
                other: "walls_adami2012",
                ..
            })
        ),
        "{err:?}"
    );
}

/// `HalfPairLoops` covers the plugins whose pair systems have half-list forms
/// (`SphPlugin::pair_lists`): a scene with any other is refused when it is built, with a
/// typed error naming the plugin in the way and why, and a user's pair pass added without a
/// plugin that reads full lists fails its step (the panic's message, printed where it
/// happens, names `HalfPairLoops`) instead of summing half the pairs.
#[test]
fn half_pair_loops_refuse_the_scenes_they_do_not_cover() {
    use ecsph::systems::dissipation::fused::SeparatePairLoops;
    let dx = 0.05;
    let base = || {
        Simulation::<D2>::builder()
            .domain(Domain::periodic(DVec2::ZERO, DVec2::ONE))
            .kernel(KernelKind::WendlandC2, 1.3 * dx)
            .eos(liquid())
            .add_plugin(HalfPairLoops)
    };
    let mcg = PaperDissipation::MonaghanClearyGingold;
    let refused = |b: SimulationBuilder<D2>, name: &str, why: &str| {
        let Err(err) = b.build() else {
            panic!("not refused: {name}")
        };
        let msg = err.to_string();
        match err {
            SphError::Incompatible { plugin, other, .. } => assert!(
                plugin == "HalfPairLoops" && other == name && msg.contains(why),
                "{msg}"
            ),
            e => panic!("another error: {e}"),
        }
    };
    refused(base(), "pressure_force", "without a dissipation model");
    refused(
        base()
            .paper_dissipation(mcg, 1e-2)
            .add_plugin(ConsistentShifting::default()),
        "consistent_shifting_sun2019",
        "consistent shifting's pair sums",
    );
    refused(
        base()
            .paper_dissipation(mcg, 1e-2)
            .add_plugin(SeparatePairLoops),
        "separate_pair_loops",
        "separate pressure and dissipation passes",
    );
    refused(
        base()
            .paper_dissipation(mcg, 1e-2)
            .density(DensityForm::Continuity { delta: 0.1 }),
        "continuity_density",
        "continuity rate",
    );
    refused(
        base().scheme(Colagrossi2017::new(liquid(), 1e-2)),
        "mcg",
        "fourth-moment correction",
    );
    refused(
        base()
            .paper_dissipation(mcg, 1e-2)
            .walls(WallBoundary::default()),
        "walls_adami2012",
        "sized by the kernel support",
    );
    // The scenes it covers build: summation density, II.19 and MCG in the fused pass, with
    // or without the Fickian shifting.
    assert!(base().paper_dissipation(mcg, 1e-2).build().is_ok());
    assert!(
        base()
            .paper_dissipation(mcg, 1e-2)
            .add_plugin(ParticleShifting::default())
            .build()
            .is_ok()
    );

    fn full_list_pass(list: Res<NeighbourList<D2>>) {
        let mut out = Vec::new();
        list.par_compute(&mut out, |i| list.of(i).len());
    }
    let mut sim = base().paper_dissipation(mcg, 1e-2).build().unwrap();
    let pts = ecsph::testing::lattice::<D2>([20, 20, 1], dx);
    sim.spawn_fluid(&pts, dx, |_| DVec2::ZERO);
    sim.add_systems(SphSystems::Density, full_list_pass);
    let err = sim.step().unwrap_err().to_string();
    assert!(
        err.contains("full_list_pass") && err.contains("panicked"),
        "{err}"
    );
}

/// `Q_i^V` is stored only where a plugin asks for it. The default (pairwise) heating needs
/// none, and its particles carry no `ViscousForce`; `RecordViscousForce` keeps it without
/// changing the run (the same bits); the paper's entropy form keeps it itself, and its
/// heating `-u_i . Q_i^V` sums to the pairwise heating's total, `Phi_D` (A.2), to the
/// round-off of the two sums. Asking for it once fluid particles exist, and the paper's form
/// on particles without it, are typed errors.
#[test]
fn the_viscous_force_is_kept_only_where_a_plugin_asks() {
    use bevy_ecs::system::RunSystemOnce;
    use ecsph::systems::dissipation::keep_viscous_force;
    use ecsph::systems::entropy::entropy_rate;
    let n = 24;
    let build = |record: bool, form: EntropyForm| {
        perturbed_box(n, form, |b| {
            if record {
                b.add_plugin(RecordViscousForce)
            } else {
                b
            }
        })
    };
    let kept = |sim: &mut Simulation<D2>| {
        let world = sim.world_mut();
        world.query::<&ViscousForce<D2>>().iter(world).count()
    };
    let mut plain = build(false, EntropyForm::PairwiseSplit);
    let mut recorded = build(true, EntropyForm::PairwiseSplit);
    plain.run_steps(5).unwrap();
    recorded.run_steps(5).unwrap();
    assert_eq!(kept(&mut plain), 0);
    assert_eq!(kept(&mut recorded), n * n);
    assert_eq!(state(&mut plain), state(&mut recorded));
    assert_eq!(plain.diagnostics(), recorded.diagnostics());

    // The first evaluation's forces at the current velocities: sum_i h_i = -sum_i u_i . Q_i^V.
    let mut paper = build(false, EntropyForm::Paper);
    paper.initialize().unwrap();
    assert_eq!(kept(&mut paper), n * n);
    let world = paper.world_mut();
    let (mut split, mut minus_uq, mut scale) = (0.0, 0.0, 0.0);
    for (u, q, h) in world
        .query::<(&Velocity<D2>, &ViscousForce<D2>, &ViscousHeating)>()
        .iter(world)
    {
        split += h.0;
        minus_uq -= u.0.dot(q.0);
        scale += u.0.dot(q.0).abs() + h.0.abs();
    }
    assert!(split > 0.0, "a sheared field dissipates: {split}");
    assert!(
        (split - minus_uq).abs() < 1e-12 * scale,
        "{split} vs {minus_uq} (scale {scale})"
    );
    paper.run_steps(3).unwrap();

    // Too late: particles without it exist. The paper's form on them fails the step.
    let mut world = World::new();
    ecsph::testing::insert_default_resources::<D2>(
        &mut world,
        SmoothingKernel::new(KernelKind::WendlandC2, 0.13),
        Domain::periodic(DVec2::ZERO, DVec2::ONE),
    );
    world.spawn(FluidParticle::<D2>::new(
        0,
        DVec2::splat(0.5),
        DVec2::X,
        1e-2,
        0.0,
    ));
    assert!(matches!(
        keep_viscous_force::<D2>(&mut world),
        Err(SphError::InvalidParameter {
            name: "ViscousForce",
            ..
        })
    ));
    world.insert_resource(EntropyForm::Paper);
    world.run_system_once(entropy_rate::<D2>).unwrap();
    let error = world.resource::<RunStatus>().error.clone();
    assert!(
        matches!(error, Some(SphError::InvalidParameter { name: "ViscousForce", value, .. }) if value == 1.0),
        "{error:?}"
    );
}
