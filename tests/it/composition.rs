//! Composition: a user system beside a built-in one that writes the same component, a
//! built-in system replaced or removed, a user plugin, family replacement in the builder, the
//! paper's scheme.

use crate::common::*;
use ecsph::prelude::*;
use ecsph::systems::pressure::pressure_sums;
use ecsph::systems::{body_force::body_force, checks::energy_check};

fn liquid() -> WeaklyCompressible {
    WeaklyCompressible::linear(1.0, 10.0)
}

/// A viscous periodic box of 12 x 12 perturbed particles with random velocities; `extra`
/// edits the builder.
fn scene(extra: impl FnOnce(SimulationBuilder<D2>) -> SimulationBuilder<D2>) -> Simulation<D2> {
    let dx = 1.0 / 12.0;
    let b = Simulation::<D2>::builder()
        .domain(Domain::periodic(DVec2::ZERO, DVec2::ONE))
        .kernel(KernelKind::WendlandC2, 1.5 * dx)
        .eos(liquid())
        .dissipation(MonaghanClearyGingold::new(1e-2))
        .entropy(EntropyForm::PairwiseSplit);
    let mut sim = extra(b).build().unwrap();
    let mut pts = ecsph::scene::lattice::<D2>([12, 12, 1], dx);
    ecsph::testing::perturb(&mut pts, 0.1 * dx, 3);
    sim.spawn_fluid(&pts, dx, |_| DVec2::ZERO);
    set_velocities(&mut sim, 0.3, 5, |_| DVec2::ZERO);
    sim
}

/// User forces here do work outside any potential, which the energy check would (rightly)
/// report: these scenes turn it off.
fn unchecked(b: SimulationBuilder<D2>) -> SimulationBuilder<D2> {
    b.stability(StabilityChecks {
        energy_rise: None,
        ..Default::default()
    })
}

fn run(mut sim: Simulation<D2>, steps: u64) -> Vec<(u64, DVec2, DVec2, f64)> {
    sim.run_steps(steps).unwrap();
    state(&mut sim)
}

/// A user force: 2 m/s^2 along x.
fn push_right(mut particles: Query<(&Mass, &mut Force<D2>), With<Fluid>>) {
    for (m, mut f) in &mut particles {
        f.0.x += 2.0 * m.0;
    }
}

/// A user force beside gravity in the same set: both write `Force`, they run in the order
/// added (no ambiguity error), and the trajectory is that of the combined body force bit for
/// bit (`(p + g m) + a m` and `p + (a + g) m` agree exactly here: `g` has no x and `a` no y
/// component).
#[test]
fn a_user_force_accumulates_beside_gravity() {
    let g = DVec2::new(0.0, -9.81);
    let mut with_user = scene(|b| unchecked(b).body_force(g));
    with_user.add_systems(SphSystems::BodyForces, push_right);
    with_user.initialize().unwrap();
    let names = with_user.system_names();
    let pos = |s: &str| names.iter().position(|n| n.contains(s)).unwrap();
    assert!(pos("body_force") < pos("push_right"), "{names:?}");
    let combined = scene(|b| unchecked(b).body_force(g + DVec2::new(2.0, 0.0)));
    assert_eq!(run(with_user, 10), run(combined, 10));
}

/// Largest difference of positions and velocities between two runs of the same particles.
fn max_deviation(a: &[(u64, DVec2, DVec2, f64)], b: &[(u64, DVec2, DVec2, f64)]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| {
            assert_eq!(x.0, y.0);
            (x.1 - y.1).length().max((x.2 - y.2).length())
        })
        .fold(0.0, f64::max)
}

/// Two user forces in one set, added in two calls, also accumulate without an ambiguity:
/// the trajectory is the one of their sum up to the rounding of `(f + a m) + a m` against
/// `f + 2 a m` (a few ulps per step, grown over 5 steps).
#[test]
fn two_user_forces_in_one_set_are_ordered() {
    let mut sim = scene(unchecked);
    sim.add_systems(SphSystems::BodyForces, push_right);
    sim.add_systems(SphSystems::BodyForces, push_right);
    sim.initialize().unwrap();
    let twice = run(sim, 5);
    let gravity = run(scene(|b| unchecked(b).body_force(DVec2::new(4.0, 0.0))), 5);
    let dev = max_deviation(&twice, &gravity);
    assert!(dev < 1e-13, "{dev:e}");
}

/// II.19 written as a user system, with the crate's public pair sum.
fn user_pressure(
    list: Res<NeighbourList<D2>>,
    kernel: Res<SmoothingKernel>,
    mut particles: Query<(&DenseIndex, &Pressure, &Volume, &mut Force<D2>), With<Fluid>>,
    mut pv2: Local<Vec<f64>>,
    mut out: Local<Vec<DVec2>>,
) {
    ecsph::systems::gather(
        &mut pv2,
        list.len(),
        particles.iter().map(|(d, p, v, _)| (d.0, p.0 * v.0 * v.0)),
    );
    assert_eq!(kernel.kind, KernelKind::WendlandC2);
    pressure_sums::<D2, ecsph::kernel::WendlandC2>(&list, kernel.h, &pv2, &mut out);
    for (d, _, _, mut f) in &mut particles {
        f.0 += out[d.0 as usize];
    }
}

/// A system that adds nothing.
fn no_pressure() {}

#[test]
fn a_builtin_system_is_replaced_at_its_place() {
    let reference = run(scene(|b| b), 10);

    // The same equation as a user system: the same trajectory, bit for bit.
    let mut sim = scene(|b| b);
    sim.replace_system(pressure_force::<D2>, user_pressure)
        .unwrap();
    sim.initialize().unwrap();
    let names = sim.system_names();
    assert!(
        !names.iter().any(|n| n.contains("pressure_force")),
        "{names:?}"
    );
    let pos = |s: &str| names.iter().position(|n| n.contains(s)).unwrap();
    assert!(pos("clear_forces") < pos("user_pressure"), "{names:?}");
    assert!(
        pos("user_pressure") < pos("MonaghanClearyGingold"),
        "{names:?}"
    );
    assert_eq!(run(sim, 10), reference);

    // A different system changes the result: the replacement took effect (and, without the
    // pressure, the energy is no longer conserved, so the check is off).
    let mut sim = scene(unchecked);
    sim.replace_system(pressure_force::<D2>, no_pressure)
        .unwrap();
    assert_ne!(run(sim, 10), reference);
}

#[test]
fn a_builtin_system_is_removed() {
    // Gravity's system removed: the state follows the scene without gravity.
    let mut sim = scene(|b| b.body_force(DVec2::new(0.0, -9.81)));
    assert_eq!(sim.remove_system(body_force::<D2>).unwrap(), 1);
    assert_eq!(run(sim, 8), run(scene(|b| b), 8));

    // The energy check removed: its system is gone, the rest of the step stays in order.
    let mut sim = scene(|b| b);
    sim.remove_system(energy_check).unwrap();
    sim.initialize().unwrap();
    assert!(
        !sim.system_names()
            .iter()
            .any(|n| n.contains("energy_check"))
    );

    // Removing or replacing what is not there is a typed error, not a panic.
    let mut sim = scene(|b| b);
    assert!(matches!(
        sim.remove_system(body_force::<D2>),
        Err(SphError::Schedule(_))
    ));
    assert!(matches!(
        sim.replace_system(body_force::<D2>, no_pressure),
        Err(SphError::Schedule(_))
    ));
}

/// The pressure force is a default plugin: a scene can drop it, and the force accumulator
/// still starts from zero each step (the core's `clear_forces`), so a force-free lattice stays
/// at rest.
#[test]
fn the_default_pressure_plugin_can_be_dropped() {
    let dx = 1.0 / 10.0;
    let mut sim = Simulation::<D2>::builder()
        .domain(Domain::periodic(DVec2::ZERO, DVec2::ONE))
        .kernel(KernelKind::WendlandC2, 1.3 * dx)
        .eos(liquid())
        .without::<PressureForce>()
        .build()
        .unwrap();
    let mut pts = ecsph::scene::lattice::<D2>([10, 10, 1], dx);
    ecsph::testing::perturb(&mut pts, 0.2 * dx, 1);
    sim.spawn_fluid(&pts, dx, |_| DVec2::new(0.5, 0.0));
    sim.run_steps(5).unwrap();
    assert!(
        !sim.system_names()
            .iter()
            .any(|n| n.contains("pressure_force"))
    );
    for (_, _, u, _) in state(&mut sim) {
        assert_eq!(u, DVec2::new(0.5, 0.0));
    }
}

/// A user plugin: parameters as a resource, a system in a set, a metadata key, a column.
#[derive(Component, Default)]
struct Tracer(f64);

#[derive(Resource)]
struct TracerRate(f64);

fn grow_tracer(rate: Res<TracerRate>, clock: Res<Clock>, mut q: Query<&mut Tracer>) {
    for mut t in &mut q {
        t.0 += rate.0 * clock.dt;
    }
}

struct TracerPlugin(f64);

impl SphPlugin<D2> for TracerPlugin {
    fn name(&self) -> &'static str {
        "tracer"
    }
    fn validate(&self, _scene: &Scene<'_, D2>) -> SphResult<()> {
        if self.0 >= 0.0 {
            Ok(())
        } else {
            Err(SphError::InvalidParameter {
                name: "tracer rate",
                value: self.0,
                reason: "must be >= 0",
            })
        }
    }
    fn describe(&self, m: &mut RunMetadata) {
        m.set("tracer_rate", self.0);
    }
    fn columns(&self, c: &mut ParticleColumns) {
        c.add_f64::<Tracer>("tracer", "1", |t| t.0);
    }
    fn build(&self, sim: &mut Simulation<D2>) -> SphResult<()> {
        sim.world_mut().insert_resource(TracerRate(self.0));
        sim.add_systems(SphSystems::Output, grow_tracer);
        Ok(())
    }
}

#[test]
fn a_user_plugin_is_built_like_a_builtin_one() {
    let err = scene(|b| b.add_plugin(TracerPlugin(1.0)))
        .world()
        .resource::<RunMetadata>()
        .get("tracer_rate")
        .map(str::to_string);
    assert_eq!(err.as_deref(), Some("1"));
    let bad = Simulation::<D2>::builder()
        .kernel(KernelKind::WendlandC2, 0.1)
        .eos(liquid())
        .add_plugin(TracerPlugin(-1.0))
        .build()
        .unwrap_err();
    assert!(matches!(
        bad,
        SphError::InvalidParameter {
            name: "tracer rate",
            ..
        }
    ));

    let dt = 1e-3;
    let mut sim = scene(|b| {
        b.add_plugin(TracerPlugin(3.0)).time_stepping(TimeStepping {
            fixed: Some(dt),
            ..Default::default()
        })
    });
    let entities: Vec<Entity> = sim
        .world_mut()
        .query_filtered::<Entity, With<Fluid>>()
        .iter(sim.world())
        .collect();
    for e in entities {
        sim.world_mut().entity_mut(e).insert(Tracer::default());
    }
    sim.run_steps(4).unwrap();
    assert_eq!(sim.clock().step, 4);
    // The Output set ran at the first force evaluation and after each of the four steps,
    // each time adding `rate dt`: 5 x 3 x 1e-3, to the round-off of five additions.
    let want = 5.0 * 3.0 * dt;
    for tr in sim.world_mut().query::<&Tracer>().iter(sim.world()) {
        assert!(
            (tr.0 - want).abs() <= 5.0 * f64::EPSILON * want,
            "{} vs {want}",
            tr.0
        );
    }
    assert!(sim.world().resource::<ParticleColumns>().contains("tracer"));
}

/// Calling a family's method twice keeps one plugin of the family, the last one, in the
/// place of the first.
#[test]
fn a_family_holds_one_plugin() {
    let b = Simulation::<D2>::builder()
        .kernel(KernelKind::WendlandC2, 0.1)
        .eos(liquid())
        .dissipation(Morris1997::new(1e-3))
        .dissipation(MonaghanClearyGingold::new(2e-3));
    let names = b.plugin_names();
    assert_eq!(
        names.iter().filter(|n| **n == "mcg").count(),
        1,
        "{names:?}"
    );
    assert!(!names.contains(&"morris"), "{names:?}");
    let sim = b.build().unwrap();
    let m = sim.world().resource::<RunMetadata>();
    assert_eq!(m.get("dissipation"), Some("mcg"));
    assert_eq!(m.get("mu"), Some("0.002"));
    assert_eq!(sim.world().resource::<Viscosity>().lambda, 2e-3);
}

/// The paper's scheme is the same scene as the plugins named one by one, bit for bit: the
/// literal II.43 when uncorrected, the fourth-moment-corrected MCG by default.
#[test]
fn the_colagrossi2017_scheme_is_its_plugins() {
    let literal = run(
        scene(|b| b.scheme(Colagrossi2017::new(liquid(), 1e-2).uncorrected())),
        10,
    );
    assert_eq!(literal, run(scene(|b| b), 10));
    let by_scheme = run(scene(|b| b.scheme(Colagrossi2017::new(liquid(), 1e-2))), 10);
    let corrected = run(
        scene(|b| b.add_plugin(FourthMomentCorrected(MonaghanClearyGingold::new(1e-2)))),
        10,
    );
    assert_eq!(by_scheme, corrected);
    assert_ne!(by_scheme, literal);
}

/// Scenes that do work on the fluid say so in the metadata and turn the energy check off:
/// the shifting (whose work term holds its energy to first order only) and Bonet & Lok's
/// corrected force (not the gradient of an energy); an isolated scene keeps it.
#[test]
fn the_energy_invariant_is_stated() {
    let sim = scene(|b| b);
    let invariant = |sim: &Simulation<D2>| {
        let m = sim.world().resource::<RunMetadata>();
        m.get("energy_invariant").unwrap_or_default().to_string()
    };
    assert_eq!(invariant(&sim), "yes");
    let shifted = scene(|b| b.particle_shifting(Default::default()));
    assert!(
        invariant(&shifted).contains("shifting"),
        "{}",
        invariant(&shifted)
    );
    let m = shifted.world().resource::<RunMetadata>();
    assert_eq!(m.get("work_terms"), Some("shifting"));
    assert!(!shifted.world().resource::<EnergyInvariant>().0);
    let corrected = scene(|b| b.add_plugin(ecsph::systems::pressure::BonetLok1999));
    let said = invariant(&corrected);
    assert!(said.contains("pressure_force_bonet_lok1999"), "{said}");
    assert!(!corrected.world().resource::<EnergyInvariant>().0);
}

/// Two user plugins of a family of the user's own: the second takes the first's place, as a
/// built-in family's does; and a user pair pass that declares full lists only is refused by
/// `HalfPairLoops` (and by nothing else) when the scene is built, naming it.
#[test]
fn a_user_family_and_a_user_pair_pass_declare_themselves() {
    enum ForcingFamily {}
    struct Forcing(&'static str, PairLists);
    impl SphPlugin<D2> for Forcing {
        fn name(&self) -> &'static str {
            self.0
        }
        fn family(&self) -> Option<Family> {
            Some(Family::of::<ForcingFamily>())
        }
        fn pair_lists(&self, _scene: &Scene<'_, D2>) -> PairLists {
            self.1
        }
        fn build(&self, _sim: &mut Simulation<D2>) -> SphResult<()> {
            Ok(())
        }
    }
    let full = PairLists::FULL.because("my pair sum has a full-list form only");
    let base = || {
        Simulation::<D2>::builder()
            .domain(Domain::periodic(DVec2::ZERO, DVec2::ONE))
            .kernel(KernelKind::WendlandC2, 0.065)
            .eos(liquid())
            .paper_dissipation(PaperDissipation::MonaghanClearyGingold, 1e-2)
    };
    let b = base()
        .add_plugin(Forcing("a", PairLists::ANY))
        .add_plugin(Forcing("b", full));
    let names = b.plugin_names();
    assert!(names.contains(&"b") && !names.contains(&"a"), "{names:?}");
    assert!(b.build().is_ok());
    let b = base()
        .add_plugin(Forcing("a", PairLists::ANY))
        .without_family::<ForcingFamily>();
    assert!(!b.plugin_names().contains(&"a"));

    let err = base()
        .add_plugin(Forcing("mine", full))
        .add_plugin(HalfPairLoops)
        .build()
        .err();
    match err {
        Some(
            e @ SphError::Incompatible {
                plugin: "HalfPairLoops",
                other: "mine",
                ..
            },
        ) => {
            assert!(
                e.to_string()
                    .contains("my pair sum has a full-list form only"),
                "{e}"
            )
        }
        e => panic!("{e:?}"),
    }
    // A full list with a skin is what it reads: NeighbourSkin takes it.
    assert!(
        base()
            .add_plugin(Forcing("mine", full))
            .add_plugin(NeighbourSkin::default())
            .build()
            .is_ok()
    );
}

/// A time-step limit of a user's plugin: proposed each step from the particles, it sets `dt`
/// when it is the smallest (the clock and the diagnostics name it), and not otherwise; a name
/// already taken is refused when the scene is built.
#[test]
fn a_plugin_adds_a_time_step_limit() {
    struct Capped(f64, &'static [&'static str]);
    #[derive(Resource)]
    struct Cap(f64);
    fn propose(cap: Res<Cap>, mut limits: ResMut<PluginStepLimits>) {
        limits.propose("user_cap", cap.0).unwrap();
    }
    impl SphPlugin<D2> for Capped {
        fn name(&self) -> &'static str {
            "capped"
        }
        fn time_step_limits(&self) -> &'static [&'static str] {
            self.1
        }
        fn build(&self, sim: &mut Simulation<D2>) -> SphResult<()> {
            sim.world_mut().insert_resource(Cap(self.0));
            sim.add_systems(SphSystems::BodyForces, propose);
            Ok(())
        }
    }
    let run = |cap: f64| {
        let mut sim = scene(|b| b.add_plugin(Capped(cap, &["user_cap"])));
        sim.run_steps(3).unwrap();
        (
            sim.clock().dt,
            sim.clock().limit,
            sim.diagnostics().dt_limit,
        )
    };
    let (free_dt, free_limit, _) = run(f64::INFINITY);
    assert_eq!(free_limit, DtLimit::Acoustic);
    let cap = 0.5 * free_dt;
    let (dt, limit, logged) = run(cap);
    assert_eq!(
        (dt, limit, logged),
        (
            cap,
            DtLimit::Plugin("user_cap"),
            DtLimit::Plugin("user_cap")
        )
    );
    assert_eq!(limit.name(), "user_cap");
    let (dt, limit, _) = run(2.0 * free_dt);
    assert_eq!(
        (dt.to_bits(), limit),
        (free_dt.to_bits(), DtLimit::Acoustic)
    );

    for taken in [&["acoustic"], &["user_cap"]] {
        let err = Simulation::<D2>::builder()
            .kernel(KernelKind::WendlandC2, 0.1)
            .eos(liquid())
            .add_plugin(Capped(1.0, &["user_cap"]))
            .add_plugin(Capped(1.0, taken))
            .build()
            .err();
        assert!(
            matches!(
                err,
                Some(SphError::InvalidParameter {
                    name: "time_step_limits",
                    ..
                })
            ),
            "{taken:?}: {err:?}"
        );
    }
}

/// A user plugin's refresh of a restored state: registered at build, it runs in step order
/// with the built-in ones when a failed step puts the last good state back (before the
/// snapshot to restart from is written), and not on a step that succeeds.
#[test]
fn a_plugin_refreshes_a_restored_state() {
    #[derive(Resource, Default)]
    struct Refreshed(u32);
    #[derive(Resource)]
    struct FailAt(u64);
    fn fail(clock: Res<Clock>, at: Res<FailAt>, mut status: ResMut<RunStatus>) {
        if clock.step + 1 == at.0 {
            status.fail(SphError::System("injected".into()));
        }
    }
    struct Mine;
    impl SphPlugin<D2> for Mine {
        fn name(&self) -> &'static str {
            "mine"
        }
        fn build(&self, sim: &mut Simulation<D2>) -> SphResult<()> {
            sim.world_mut().init_resource::<Refreshed>();
            sim.world_mut().insert_resource(FailAt(3));
            sim.add_systems(SphSystems::BodyForces, fail);
            sim.on_refresh(
                RefreshAfter::FailedStep,
                SphSystems::Pressure,
                "mine",
                |sim| {
                    sim.world_mut().resource_mut::<Refreshed>().0 += 1;
                    Ok(())
                },
            );
            Ok(())
        }
    }
    let dir = std::env::temp_dir().join(format!("ecsph-refresh-{}", std::process::id()));
    let mut sim = scene(|b| {
        b.add_plugin(Mine)
            .output(OutputConfig::new(&dir).on_existing(OnExisting::Overwrite))
    });
    assert_eq!(
        sim.refresh_names(RefreshAfter::FailedStep),
        [
            "neighbour list",
            "summation density",
            "equation of state",
            "mine"
        ]
    );
    sim.run_steps(2).unwrap();
    assert_eq!(sim.world().resource::<Refreshed>().0, 0);
    let err = sim.step().unwrap_err();
    assert!(err.to_string().contains("injected"), "{err}");
    assert_eq!(sim.world().resource::<Refreshed>().0, 1);
    std::fs::remove_dir_all(&dir).ok();
}

/// A user's force that does work the model's budget does not hold (a uniform push, not the
/// gradient of the body-force potential): with its work declared as a term and added each
/// step, the energy check stays on and the balance `total - sum(work)` closes to the
/// integration error; undeclared, the same run fails the check. The term is a diagnostics
/// column and a restart continues it.
#[test]
fn a_plugin_s_work_enters_the_energy_balance() {
    const PUSH: f64 = 2.0; // m/s^2
    struct Push(bool);
    fn push(
        clock: Res<Clock>,
        mut work: ResMut<ExternalWork>,
        declared: Res<Declared>,
        mut particles: Query<(&Mass, &Velocity<D2>, &mut Force<D2>), With<Fluid>>,
    ) {
        // The power at this force evaluation, at the velocity the forces see (the prediction
        // `u*`, within O(dt^2) of the end-of-step velocity); `add_power` turns it into the
        // work kick-drift-kick does.
        let mut power = 0.0;
        for (m, u, mut f) in &mut particles {
            f.0.x += m.0 * PUSH;
            power += m.0 * PUSH * u.0.x;
        }
        if declared.0 {
            work.add_power("push", power, &clock).unwrap();
        }
    }
    #[derive(Resource)]
    struct Declared(bool);
    impl SphPlugin<D2> for Push {
        fn name(&self) -> &'static str {
            "push"
        }
        fn work_terms(&self) -> &'static [&'static str] {
            if self.0 { &["push"] } else { &[] }
        }
        fn build(&self, sim: &mut Simulation<D2>) -> SphResult<()> {
            sim.world_mut().insert_resource(Declared(self.0));
            sim.add_systems(SphSystems::BodyForces, push);
            Ok(())
        }
    }
    let steps = 40;
    // Undeclared: the push's work reads as energy created.
    let mut sim = scene(|b| b.add_plugin(Push(false)));
    let err = sim.run_steps(steps).unwrap_err();
    assert!(
        matches!(err, SphError::Unstable { quantity, .. } if quantity.contains("energy")),
        "{err}"
    );

    let dir = std::env::temp_dir().join(format!("ecsph-work-{}", std::process::id()));
    let mut sim = scene(|b| {
        b.add_plugin(Push(true)).output(
            OutputConfig::new(&dir)
                .every_steps(20)
                .on_existing(OnExisting::Overwrite),
        )
    });
    sim.run_steps(steps).unwrap();
    let (first, last) = {
        let log = sim.world().resource::<DiagnosticsLog>();
        (log.first().unwrap().clone(), log.last().unwrap().clone())
    };
    let w = last.work[0];
    // The push did work of the order of the initial kinetic energy, far beyond the check's
    // 5%. `add_power`'s trapezoidal sum is the work kick-drift-kick does, to second order in
    // dt. Summed as `P dt` at each evaluation instead, the last force's second half-kick
    // (half a step) would be counted in full, `M a |u| dt / 2` (7e-4 J here, 2% of the work):
    // the bound of 0.2% of the work tells the two apart.
    // The same scene unpushed drifts by its own integration error (0.6% of the initial
    // kinetic energy in these 40 steps, dissipation at the predicted velocity): the push's
    // balance must be that drift.
    let mut free = scene(|b| b);
    free.run_steps(steps).unwrap();
    let drift = {
        let log = free.world().resource::<DiagnosticsLog>();
        log.last().unwrap().total - log.first().unwrap().total
    };
    let balance = (last.total - w) - first.total - drift;
    assert!(balance.abs() < 2e-3 * w, "balance {balance:e}, work {w:e}");
    sim.finish().unwrap();
    let files = ecsph::output::table_files(&dir, "diagnostics").unwrap();
    let table = ecsph::output::restart::read_snapshot(files.last().unwrap()).unwrap();
    let column = table.batch.column_by_name("work_push").unwrap();
    let column = column
        .as_any()
        .downcast_ref::<ecsph::arrow_array::Float64Array>()
        .unwrap();
    assert_eq!(column.value(column.len() - 1), w);
    // A restart from the last snapshot continues the term from its total.
    let snaps = ecsph::output::table_files(&dir, "particles").unwrap();
    let mut again = Simulation::<D2>::builder()
        .domain(Domain::periodic(DVec2::ZERO, DVec2::ONE))
        .kernel(KernelKind::WendlandC2, 1.5 / 12.0)
        .eos(liquid())
        .dissipation(MonaghanClearyGingold::new(1e-2))
        .entropy(EntropyForm::PairwiseSplit)
        .add_plugin(Push(true))
        .build()
        .unwrap();
    again.restart_from(snaps.last().unwrap()).unwrap();
    assert_eq!(again.world().resource::<ExternalWork>().values(), &[w]);
    // ... and its trapezoidal sum from the snapshot's last power: ten more steps give the
    // uninterrupted run's work bit for bit.
    again.run_steps(10).unwrap();
    sim.run_steps(10).unwrap();
    assert_eq!(again.diagnostics().work, sim.diagnostics().work);
    std::fs::remove_dir_all(&dir).ok();
}

/// A plugin's own diagnostics column: the largest pressure of each step, registered with
/// its unit, filled by the plugin's system, reduced over the ranks by its maximum. It is the
/// largest `Pressure` of the step, a column of the `diagnostics/` table with `unit = Pa`,
/// and the same on two thread ranks as on one; a name the core already writes is refused.
#[test]
fn a_plugin_s_diagnostics_column_is_written_and_reduced_over_ranks() {
    use ecsph::systems::decomposition::DomainDecomposition;
    use ecsph::systems::diagnostics::{DiagnosticsColumn, DiagnosticsColumns};
    struct PeakPressure(&'static str);
    fn peak(
        mut columns: ResMut<DiagnosticsColumns>,
        particles: Query<&Pressure, (With<Fluid>, Without<Ghost>)>,
    ) {
        let p = particles.iter().map(|p| p.0).fold(f64::MIN, f64::max);
        // A rank without particles reports the lowest value the maximum can meet.
        columns.set("p_max", p.max(-1e300)).unwrap();
    }
    impl SphPlugin<D2> for PeakPressure {
        fn name(&self) -> &'static str {
            "peak_pressure"
        }
        fn diagnostics_columns(&self) -> &'static [DiagnosticsColumn] {
            const P_MAX: [DiagnosticsColumn; 1] = [DiagnosticsColumn::max("p_max", "Pa")];
            const TAKEN: [DiagnosticsColumn; 1] = [DiagnosticsColumn::max("kinetic", "J")];
            if self.0 == "p_max" { &P_MAX } else { &TAKEN }
        }
        fn build(&self, sim: &mut Simulation<D2>) -> SphResult<()> {
            sim.add_systems(SphSystems::Kick, peak);
            Ok(())
        }
    }
    let err = Simulation::<D2>::builder()
        .kernel(KernelKind::WendlandC2, 0.1)
        .eos(liquid())
        .add_plugin(PeakPressure("kinetic"))
        .build()
        .map(|_| ())
        .unwrap_err();
    assert!(
        matches!(
            err,
            SphError::InvalidParameter {
                name: "diagnostics_columns",
                ..
            }
        ),
        "{err}"
    );

    let dir = crate::common::scratch_dir("diag-column");
    let mut sim = scene(|b| {
        b.add_plugin(PeakPressure("p_max"))
            .output(OutputConfig::new(&dir).on_existing(OnExisting::Overwrite))
    });
    sim.run_steps(5).unwrap();
    let world = sim.world_mut();
    let largest = world
        .query_filtered::<&Pressure, With<Fluid>>()
        .iter(world)
        .map(|p| p.0)
        .fold(f64::MIN, f64::max);
    assert_eq!(sim.diagnostics_column("p_max"), Some(largest));
    assert_eq!(sim.diagnostics_column("p_min"), None);
    let one_rank: Vec<f64> = sim.diagnostics_log().iter().map(|d| d.columns[0]).collect();
    sim.finish().unwrap();
    let mut written = Vec::new();
    for file in ecsph::output::table_files(&dir, "diagnostics").unwrap() {
        let table = ecsph::output::restart::read_snapshot(&file).unwrap();
        let schema = table.batch.schema();
        let field = schema.field_with_name("p_max").unwrap();
        assert_eq!(field.metadata().get("unit").map(String::as_str), Some("Pa"));
        let column = table.batch.column_by_name("p_max").unwrap();
        let column = column
            .as_any()
            .downcast_ref::<ecsph::arrow_array::Float64Array>()
            .unwrap();
        written.extend(column.values().iter().copied());
    }
    assert_eq!(written, one_rank);
    std::fs::remove_dir_all(&dir).ok();

    // Over ranks: the Taylor-Green scene (each rank spawns its share) on one rank and on two
    // thread ranks, the column the largest pressure over every rank.
    use ecsph::validation::SceneBuild;
    let tg = ecsph::validation::taylor_green::TaylorGreen {
        nx: 24,
        relax_iterations: 10,
        ..Default::default()
    };
    let peaks = |d: Option<DomainDecomposition>| {
        let mut sim = tg
            .build_with(None, |b| {
                match d {
                    Some(d) => b.add_plugin(d),
                    None => b,
                }
                .add_plugin(PeakPressure("p_max"))
            })
            .unwrap();
        sim.run_steps(5).unwrap();
        let k = sim.diagnostics_column_index("p_max").unwrap();
        sim.diagnostics_log()
            .iter()
            .map(|d| d.columns[k])
            .collect::<Vec<f64>>()
    };
    let one = peaks(None);
    let on_two = ThreadRanks::run(2, |comm| {
        peaks(Some(DomainDecomposition::new(Ranks::new(comm))))
    });
    assert_eq!(on_two[0], one);
    assert_eq!(on_two[1], one);
}
