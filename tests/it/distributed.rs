//! Distributed runs over ranks that are threads ([`ThreadRanks`]): the particle state after N
//! steps on 2 and 3 ranks equals the one-rank run bit for bit (adaptive time step, shifting,
//! the fourth-moment correction, walls and gravity, periodic faces across ranks, re-balancing
//! every step), the diagnostics match to round-off, a halo too shallow for the step's chain of
//! neighbour sums is caught, and a failure on one rank stops every rank with its error.
//! The same tests over MPI processes: `examples/distributed.rs` under `mpirun` (CI).

use ecsph::prelude::*;
use ecsph::systems::decomposition::{Carried, Decomposition, DomainDecomposition, HaloDepth};
use ecsph::validation::dam_break::DamBreak;
use ecsph::validation::taylor_green::TaylorGreen;
use std::collections::BTreeMap;

/// Per particle id: its row of [`ecsph::testing::state_bits`] (the bits of r, u, s, rho of a
/// fluid particle, and of r, u, p and the no-slip velocity of a wall particle).
type State = BTreeMap<u64, Vec<u64>>;

fn owned_state<D: Dim>(sim: &mut Simulation<D>) -> State {
    let rows = ecsph::testing::state_bits::<D>(sim.world_mut());
    let count = rows.len();
    let state: State = rows.into_iter().map(|row| (row[0], row)).collect();
    assert_eq!(state.len(), count, "an id twice");
    state
}

/// The paper's model (II.13, II.19, II.43, II.12; linear EOS, c0 = 10 m/s, mu = 0.01 Pa s)
/// in the periodic box `[0, size)` with kernel radius `h`, decomposed by `d` if given; no
/// particles yet.
fn paper_box(size: DVec2, h: f64, d: Option<DomainDecomposition>) -> Simulation<D2> {
    let scheme = Colagrossi2017::new(WeaklyCompressible::linear(1.0, 10.0), 0.01);
    let b = Simulation::<D2>::builder()
        .domain(Domain::periodic(DVec2::ZERO, size))
        .kernel(KernelKind::WendlandC2, h)
        .scheme(scheme);
    decomposed(d)(b).build().unwrap()
}

struct Outcome {
    state: State,
    time: f64,
    kinetic: f64,
    total: f64,
    wall_work: f64,
    particles: u64,
    ghosts: usize,
    /// Wall ghosts over the ranks, and the most wall particles a rank owns.
    wall_ghosts: usize,
    walls_max: usize,
    /// Particles (and of them walls) moved to another rank and re-balances, over all steps
    /// and ranks.
    migrated: usize,
    walls_migrated: usize,
    rebalances: u64,
}

/// Runs `build` on `ranks` thread ranks (0: one process, no decomposition) for `steps`
/// steps and merges the owned particles of every rank.
fn run(
    ranks: usize,
    steps: u64,
    build: impl Fn(Option<DomainDecomposition>) -> Simulation<D2> + Sync,
    configure: impl Fn(DomainDecomposition) -> DomainDecomposition + Sync,
) -> Outcome {
    if ranks == 0 {
        let mut sim = build(None);
        sim.run_steps(steps).unwrap();
        let d = sim.diagnostics().clone();
        return Outcome {
            state: owned_state(&mut sim),
            time: sim.clock().time,
            kinetic: d.kinetic,
            total: d.total,
            wall_work: d.wall_work,
            particles: d.particles,
            ghosts: 0,
            wall_ghosts: 0,
            walls_max: 0,
            migrated: 0,
            walls_migrated: 0,
            rebalances: 0,
        };
    }
    let parts = ThreadRanks::run(ranks, |comm| {
        let mut sim = build(Some(configure(DomainDecomposition::new(Ranks::new(comm)))));
        sim.run_steps(steps).unwrap();
        let d = sim.diagnostics().clone();
        let dec = sim.world().resource::<Decomposition>().clone();
        (owned_state(&mut sim), sim.clock().time, d, dec)
    });
    let mut state = State::new();
    for (part, ..) in &parts {
        for (id, s) in part {
            assert!(
                state.insert(*id, s.clone()).is_none(),
                "particle {id} owned twice"
            );
        }
    }
    let (_, time, d, _) = &parts[0];
    for (_, t, other, _) in &parts {
        assert_eq!(t.to_bits(), time.to_bits(), "ranks disagree on the time");
        assert_eq!(
            other.total.to_bits(),
            d.total.to_bits(),
            "ranks disagree on the diagnostics"
        );
    }
    Outcome {
        state,
        time: *time,
        kinetic: d.kinetic,
        total: d.total,
        wall_work: d.wall_work,
        particles: d.particles,
        ghosts: parts.iter().map(|p| p.3.ghosts).sum(),
        wall_ghosts: parts.iter().map(|p| p.3.wall_ghosts).sum(),
        walls_max: parts.iter().map(|p| p.3.walls).max().unwrap_or(0),
        migrated: parts.iter().map(|p| p.3.migrated_total).sum(),
        walls_migrated: parts.iter().map(|p| p.3.walls_migrated_total).sum(),
        rebalances: parts[0].3.rebalances,
    }
}

fn taylor_green() -> TaylorGreen {
    TaylorGreen {
        nx: 96,
        relax_iterations: 30,
        fourth_moment: true,
        ..TaylorGreen::default()
    }
}

/// What a scene's `build_with` applies to its builder: the decomposition, when there is one.
fn decomposed<D: Dim>(
    d: Option<DomainDecomposition>,
) -> impl FnOnce(SimulationBuilder<D>) -> SimulationBuilder<D> {
    move |b| match d {
        Some(d) => b.add_plugin(d),
        None => b,
    }
}

fn build_tg(d: Option<DomainDecomposition>) -> Simulation<D2> {
    taylor_green().build_with(None, decomposed(d)).unwrap()
}

fn dam_break() -> DamBreak {
    DamBreak::wall_impact(0.6, 20)
}

fn build_db(d: Option<DomainDecomposition>) -> Simulation<D2> {
    dam_break().build_with(None, decomposed(d)).unwrap()
}

fn assert_same(one: &Outcome, many: &Outcome, what: &str) {
    assert_eq!(one.time.to_bits(), many.time.to_bits(), "{what}: time");
    assert_eq!(one.state.len(), many.state.len(), "{what}: particle count");
    let differing = one
        .state
        .iter()
        .filter(|(id, s)| many.state.get(id) != Some(s))
        .count();
    assert_eq!(
        differing, 0,
        "{what}: particles whose state differs in some bit"
    );
    assert_eq!(one.particles, many.particles, "{what}: diagnostics count");
    // The diagnostics' sums are reduced in rank order: equal to round-off, not to the bit.
    let tol = 1e-12 * one.kinetic.abs().max(1e-300) + 1e-12 * one.total.abs();
    assert!((one.kinetic - many.kinetic).abs() <= tol, "{what}: kinetic");
    assert!(
        (one.total - many.total).abs() <= tol,
        "{what}: total energy"
    );
    // The walls' work: each rank counts the pairs of the walls it owns, summed over the ranks.
    assert!(
        (one.wall_work - many.wall_work).abs() <= 1e-9 * one.wall_work.abs() + 1e-12 * one.kinetic,
        "{what}: wall work {} against {}",
        many.wall_work,
        one.wall_work
    );
}

/// Periodic Taylor-Green with shifting, the entropy equation and the fourth-moment
/// correction (the deepest chain of neighbour sums of the built-in systems), slabs along the
/// periodic x: 2 and 3 ranks give the one-rank state bit for bit after 40 adaptive steps.
#[test]
fn taylor_green_on_two_and_three_ranks_is_bit_identical() {
    let steps = 40;
    let one = run(0, steps, build_tg, |d| d);
    for ranks in [2, 3] {
        let many = run(ranks, steps, build_tg, |d| d);
        assert!(many.ghosts > 0);
        assert_same(&one, &many, &format!("{ranks} ranks"));
    }
}

/// A user-chosen pressure plugin in place of II.19: Bonet & Lok's (1999) corrected force reads
/// its neighbours' correction matrices, which read their neighbours' volumes (three supports,
/// inside the default halo): bit-identical on 2 ranks.
#[test]
fn the_kernel_gradient_correction_on_two_ranks_is_bit_identical() {
    let build = |d: Option<DomainDecomposition>| {
        TaylorGreen {
            kernel_correction: true,
            ..taylor_green()
        }
        .build_with(None, decomposed(d))
        .unwrap()
    };
    let steps = 20;
    let one = run(0, steps, build, |d| d);
    let two = run(2, steps, build, |d| d);
    assert!(two.ghosts > 0);
    assert_same(&one, &two, "2 ranks, corrected pressure");
}

/// The dam break (walls, gravity, Antuono et al.'s density diffusion, free-slip walls) on 3
/// ranks, re-cut at every step (every exchange migrates fluid and wall particles between
/// uneven slabs): bit-identical to one rank, the walls' extrapolated pressure and no-slip
/// velocity too, with each rank holding only its part of the walls and ghosts of the others'
/// near its fluid.
#[test]
fn dam_break_on_three_ranks_rebalanced_every_step_is_bit_identical() {
    let steps = 60;
    let one = run(0, steps, build_db, |d| d);
    let walls = one.state.len() as u64 - one.particles;
    let many = run(3, steps, build_db, |d| d.axis(0).rebalance_above(0.0));
    assert_same(&one, &many, "3 ranks, rebalanced");
    assert!(
        many.rebalances > 0 && many.migrated > many.walls_migrated && many.walls_migrated > 0,
        "{} re-balances, {} moved, {} of them walls",
        many.rebalances,
        many.migrated,
        many.walls_migrated
    );
    assert!(
        (many.walls_max as u64) < walls && many.wall_ghosts > 0,
        "{} of {walls} walls on one rank, {} wall ghosts",
        many.walls_max,
        many.wall_ghosts
    );
    let two = run(2, steps, build_db, |d| d.axis(0));
    assert_same(&one, &two, "2 ranks");
}

/// A tank shaken sideways (a wall body in prescribed motion, its particles placed by the
/// motion every step) on 3 ranks by bisection: the tank moves by more than a particle
/// spacing (`A (1 - cos omega t)` up to `2A = 1.2 dx`), so its walls cross the cuts and
/// travel to their new owners with their body and acceleration, and the state, walls
/// included, is the one-rank run's bit for bit.
#[test]
fn a_shaken_tank_s_walls_cross_the_cuts_bit_identically() {
    use ecsph::validation::sloshing::SloshingTank;
    let tank = SloshingTank {
        n: 24,
        amplitude: 0.025,
        frequency_ratio: 10.0,
        ..Default::default()
    };
    let build = |d: Option<DomainDecomposition>| tank.build_with(None, decomposed(d)).unwrap();
    let steps = 80;
    let one = run(0, steps, build, |d| d);
    let many = run(3, steps, build, |d| d);
    assert_same(&one, &many, "3 ranks, shaken");
    assert!(many.walls_migrated > 0, "no wall crossed a cut");
}

/// The dam break's probes see the whole fluid in a distributed run: in a tank as wide as the
/// column (the right-wall probes wet from the start), the surge front on 3 ranks equals one
/// rank's bit for bit (a maximum) and the wall-probe pressures equal it to round-off (sums
/// added over the ranks in another order), while each rank holds part of the fluid only;
/// counted over its local particles, as before, a rank far from the wall read a dry probe.
#[test]
fn the_dam_break_probes_reduce_over_the_ranks() {
    let scene = {
        let d = dam_break();
        DamBreak {
            tank: glam::DVec2::new(d.column.x, d.tank.y),
            ..d
        }
    };
    let build = |d: Option<DomainDecomposition>| scene.build_with(None, decomposed(d)).unwrap();
    let steps = 20;
    let mut one = build(None);
    one.run_steps(steps).unwrap();
    let (front, pressures) = (
        scene.front(&mut one).unwrap(),
        scene.pressures(&mut one).unwrap(),
    );
    assert!(
        pressures.iter().all(|&p| p > 0.0),
        "wet probes: {pressures:?}"
    );
    let many = ThreadRanks::run(3, |comm| {
        let mut sim = build(Some(DomainDecomposition::new(Ranks::new(comm))));
        sim.run_steps(steps).unwrap();
        let local = sim.particle_count();
        (
            scene.front(&mut sim).unwrap(),
            scene.pressures(&mut sim).unwrap(),
            local,
        )
    });
    for (rank, (f, p, local)) in many.iter().enumerate() {
        assert!(*local < 800, "rank {rank} holds {local} of 800");
        assert_eq!(f.to_bits(), front.to_bits(), "rank {rank}: front");
        for (a, b) in p.iter().zip(&pressures) {
            assert!((a - b).abs() <= 1e-12 * b.abs(), "rank {rank}: {a} {b}");
        }
    }
}

/// Runs the dam break on `ranks` thread ranks for `steps` steps with a snapshot at the last,
/// in row groups of `rows` rows; returns rank 0's file of it.
fn write_dam_break(
    dir: &std::path::Path,
    ranks: usize,
    steps: u64,
    rows: usize,
) -> std::path::PathBuf {
    ThreadRanks::run(ranks, |comm| {
        let d = DomainDecomposition::new(Ranks::new(comm));
        let out = OutputConfig::new(dir)
            .every_steps(steps)
            .row_group_rows(rows);
        let mut sim = dam_break()
            .build_with(Some(out), |b| b.add_plugin(d))
            .unwrap();
        sim.run_steps(steps).unwrap();
        sim.finish().unwrap();
    });
    dir.join(format!("particles/step-{steps:012}.r0000.parquet"))
}

/// The dam break (the continuity form of the density, whose first drift after a restart
/// sums over the neighbour list of the restored positions) written on 3 ranks, fluid and
/// walls in row groups of 64 rows, continues on 2 ranks and on 1 as the uninterrupted
/// one-rank run, bit for bit, walls included.
#[test]
fn the_dam_break_restarts_bit_for_bit_on_other_rank_counts() {
    let dir = crate::common::scratch_dir("dist-db");
    let (first, more) = (10, 10);
    let reference = run(0, first + more, build_db, |d| d);
    let snapshot = write_dam_break(&dir, 3, first, 64);
    let restart = |d: Option<DomainDecomposition>| {
        let mut sim = build_db(d);
        sim.despawn_fluid();
        sim.despawn_walls();
        sim.restart_from(&snapshot).unwrap();
        sim
    };
    for ranks in [0, 2] {
        let restarted = run(ranks, more, restart, |d| d);
        assert_same(
            &reference,
            &restarted,
            &format!("restarted on {} ranks", ranks.max(1)),
        );
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The test can fail: a halo of half a support leaves owned particles near a cut with some
/// of their neighbours missing, and their state differs.
#[test]
fn a_halo_shallower_than_one_support_is_caught() {
    let steps = 5;
    let one = run(0, steps, build_tg, |d| d);
    let shallow = run(2, steps, build_half_halo, |d| d.halo_supports(0.5));
    let differing = one
        .state
        .iter()
        .filter(|(id, s)| shallow.state.get(id) != Some(s))
        .count();
    assert!(
        differing > 0,
        "a half-support halo should not reproduce the one-rank run"
    );
}

/// The Taylor-Green scene with the declared halo depth lowered to half a support.
fn build_half_halo(d: Option<DomainDecomposition>) -> Simulation<D2> {
    let mut sim = build_tg(d);
    sim.world_mut().resource_mut::<HaloDepth>().supports = 0.5;
    sim
}

/// An error on one rank (a user system that fails on rank 1 only, in the fourth step's
/// density stage) stops every rank in the same step: the failing rank returns its own error,
/// the others [`SphError::OnRank`] naming it, from wherever they had got to; nobody hangs.
#[test]
fn a_failure_on_one_rank_stops_every_rank() {
    let results = ThreadRanks::run(3, |comm| {
        let ranks = Ranks::new(comm);
        let me = ranks.rank();
        let mut sim = build_db(Some(DomainDecomposition::new(ranks).axis(0)));
        sim.run_steps(3).unwrap();
        if me == 1 {
            sim.add_systems(SphSystems::Density, |mut status: ResMut<RunStatus>| {
                status.fail(SphError::System("injected on rank 1".into()))
            });
        }
        let outcome = (0..3).find_map(|k| sim.step().err().map(|e| (k, e)));
        (me, outcome)
    });
    for (me, outcome) in results {
        let Some((k, error)) = outcome else {
            panic!("rank {me} did not stop")
        };
        assert_eq!(k, 0, "rank {me} stopped a step late");
        match (me, error) {
            (1, SphError::System(m)) => assert!(m.contains("injected"), "{m}"),
            (
                _,
                SphError::OnRank {
                    rank: 1,
                    size: 3,
                    message,
                },
            ) if me != 1 => assert!(message.contains("injected on rank 1"), "{message}"),
            (me, other) => panic!("rank {me}: {other}"),
        }
    }
}

/// The output of a 2-rank run (each rank's particles in its own file of one dataset) restarts
/// on 3 ranks, and on one: both continue the uninterrupted one-rank run bit for bit.
#[test]
fn a_two_rank_snapshot_restarts_on_three_ranks_and_on_one() {
    let dir = crate::common::scratch_dir("dist-restart");
    let (first, more) = (10, 10);
    let reference = run(0, first + more, build_tg, |d| d);
    let out = || {
        OutputConfig::new(&dir)
            .every_steps(first)
            .on_existing(OnExisting::Append)
    };
    std::fs::create_dir_all(&dir).unwrap();
    ThreadRanks::run(2, |comm| {
        let d = DomainDecomposition::new(Ranks::new(comm));
        let mut sim = taylor_green()
            .build_with(Some(out()), |b| b.add_plugin(d))
            .unwrap();
        sim.run_steps(first).unwrap();
        sim.finish().unwrap();
    });
    let snapshot = dir.join(format!("particles/step-{first:012}.r0000.parquet"));
    assert!(
        dir.join(format!("particles/step-{first:012}.r0001.parquet"))
            .exists()
    );
    let restart = |sim: &mut Simulation<D2>| {
        // The scene's own particles out, the snapshot's in.
        assert!(sim.despawn_fluid() > 0);
        sim.restart_from(&snapshot).unwrap();
        assert_eq!(sim.clock().step, first);
    };
    for ranks in [3, 0] {
        let restarted = |d| {
            let mut sim = build_tg(d);
            restart(&mut sim);
            sim
        };
        let what = format!("restarted on {} rank(s)", ranks.max(1));
        assert_same(&reference, &run(ranks, more, restarted, |d| d), &what);
    }
    // A set with a rank's file missing, or with a file of another step under a rank's name,
    // is refused with the file named: nothing is silently lost.
    let second = dir.join(format!("particles/step-{first:012}.r0001.parquet"));
    let kept = dir.join("kept.parquet");
    std::fs::rename(&second, &kept).unwrap();
    let refused = |what: &str, file: &std::path::Path| {
        let mut sim = build_tg(None);
        sim.despawn_fluid();
        match sim.restart_from(&snapshot) {
            Err(SphError::Restart { path, reason }) => {
                assert!(
                    path.ends_with(file.file_name().unwrap().to_str().unwrap()),
                    "{what}: {path}"
                );
                reason
            }
            other => panic!("{what}: {other:?}"),
        }
    };
    let reason = refused("a missing rank", &second);
    assert!(
        reason.contains("rank 1") && reason.contains("missing"),
        "{reason}"
    );
    let other_step = dir.join(format!("particles/step-{:012}.r0001.parquet", 0));
    std::fs::copy(&other_step, &second).unwrap();
    let reason = refused("another step's file", &second);
    assert!(
        reason.contains("step") && reason.contains("differs"),
        "{reason}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A user's particle components: a passive tracer and a two-value tag derived from the id.
#[derive(Component, Clone, Copy, Debug, PartialEq)]
struct Tracer(f64);

#[derive(Component, Clone, Copy, Debug, PartialEq)]
struct Tag {
    id: u64,
    half: f64,
}

impl Carried for Tracer {
    const VALUES: usize = 1;
    fn write(&self, out: &mut Vec<f64>) {
        out.push(self.0);
    }
    fn read(values: &[f64]) -> Self {
        Tracer(values[0])
    }
}

impl Carried for Tag {
    const VALUES: usize = 2;
    fn write(&self, out: &mut Vec<f64>) {
        out.extend([f64::from_bits(self.id), self.half]);
    }
    fn read(values: &[f64]) -> Self {
        Tag {
            id: values[0].to_bits(),
            half: values[1],
        }
    }
}

fn tracer_of(id: u64) -> f64 {
    (id as f64 * 0.37).sin()
}

/// The components a user named travel with their particles between ranks and onto ghosts, a
/// particle without one arrives without it, and the run stays bit-identical to one rank; an
/// unnamed component is lost where a particle changes rank (so that the test can fail).
#[test]
fn carried_components_travel_with_their_particles() {
    let steps = 30;
    // The tracer on every fluid particle, the tag on those with an even id only.
    let label = |mut sim: Simulation<D2>| {
        let world = sim.world_mut();
        let fluid: Vec<(Entity, u64)> = world
            .query_filtered::<(Entity, &ParticleId), With<Fluid>>()
            .iter(world)
            .map(|(e, id)| (e, id.0))
            .collect();
        for (e, id) in fluid {
            world.entity_mut(e).insert(Tracer(tracer_of(id)));
            if id % 2 == 0 {
                world.entity_mut(e).insert(Tag {
                    id,
                    half: 0.5 * id as f64,
                });
            }
        }
        sim
    };
    let one = run(0, steps, |d| label(build_db(d)), |d| d);
    let many = run(
        3,
        steps,
        |d| label(build_db(d)),
        |d| {
            d.axis(0)
                .rebalance_above(0.0)
                .carry::<Tracer>()
                .carry::<Tag>()
                .carry::<Tracer>()
        },
    );
    assert_same(&one, &many, "3 ranks, carried components");
    let counts = ThreadRanks::run(3, |comm| {
        let d = DomainDecomposition::new(Ranks::new(comm))
            .axis(0)
            .rebalance_above(0.0)
            .carry::<Tracer>()
            .carry::<Tag>();
        assert_eq!(d.carried().count(), 2);
        let mut sim = label(build_db(Some(d)));
        sim.run_steps(steps).unwrap();
        let migrated = sim.world().resource::<Decomposition>().migrated_total;
        let world = sim.world_mut();
        let (mut owned, mut ghosts, mut tags) = (0, 0, 0);
        for (id, tracer, tag, ghost) in world
            .query_filtered::<(&ParticleId, Option<&Tracer>, Option<&Tag>, Has<Ghost>), With<Fluid>>()
            .iter(world)
        {
            assert_eq!(tracer, Some(&Tracer(tracer_of(id.0))), "particle {}", id.0);
            let want = (id.0 % 2 == 0).then_some(Tag { id: id.0, half: 0.5 * id.0 as f64 });
            assert_eq!(tag, want.as_ref(), "particle {}", id.0);
            tags += tag.is_some() as usize;
            if ghost {
                ghosts += 1
            } else {
                owned += 1
            }
        }
        (owned, ghosts, tags, migrated)
    });
    let moved: usize = counts.iter().map(|c| c.3).sum();
    assert!(moved > 0 && counts.iter().all(|c| c.1 > 0), "{counts:?}");
    assert_eq!(
        counts.iter().map(|c| c.0 as u64).sum::<u64>(),
        one.particles,
        "{counts:?}"
    );
    // Not named: every particle that arrived on another rank, and every ghost, lacks it.
    let missing = ThreadRanks::run(2, |comm| {
        let d = DomainDecomposition::new(Ranks::new(comm))
            .axis(0)
            .rebalance_above(0.0);
        let mut sim = label(build_db(Some(d)));
        sim.run_steps(steps).unwrap();
        let world = sim.world_mut();
        world
            .query_filtered::<(), (With<Fluid>, Without<Tracer>)>()
            .iter(world)
            .count()
    });
    assert!(missing.iter().sum::<usize>() > 0, "{missing:?}");
}

/// A stop asked of one rank only (rank 1, after its third step) stops every rank after the
/// same step, each with the interruption naming rank 1; nobody waits in the next step.
#[test]
fn a_stop_asked_of_one_rank_stops_every_rank_after_the_same_step() {
    let results = ThreadRanks::run(3, |comm| {
        let ranks = Ranks::new(comm);
        let me = ranks.rank();
        let stop = StopRequest::new();
        let mut sim = dam_break()
            .build_with(None, |b| {
                b.add_plugin(DomainDecomposition::new(ranks).axis(0))
                    .stop_on(stop.clone())
            })
            .unwrap();
        sim.run_steps(3).unwrap();
        if me == 1 {
            stop.request();
        }
        let outcome = (0..3).find_map(|k| sim.step().err().map(|e| (k, e)));
        (me, outcome, sim.clock().step)
    });
    for (me, outcome, step) in results {
        match outcome {
            Some((
                0,
                SphError::Interrupted {
                    reason, step: s, ..
                },
            )) => {
                assert_eq!((s, step), (4, 4), "rank {me}");
                assert_eq!(reason, "a stop request on rank 1 of 3", "rank {me}");
            }
            other => panic!("rank {me}: {other:?}"),
        }
    }
}

/// Recursive coordinate bisection on 4 ranks cuts the periodic square along both axes; the
/// state is the one-rank state bit for bit, each rank's halo is one support deep (its ghosts
/// fill the band of width `R` around its 48 x 48 part, within the density fluctuations of the
/// packed start), and the ghost entities are kept from step to step (only the change in
/// their number is spawned or despawned).
#[test]
fn bisection_on_four_ranks_is_bit_identical_with_a_one_support_halo() {
    let steps = 20;
    let one = run(0, steps, build_tg, |d| d);
    let parts = ThreadRanks::run(4, |comm| {
        let mut sim = build_tg(Some(DomainDecomposition::new(Ranks::new(comm))));
        let mut churn = 0;
        for _ in 0..steps {
            sim.step().unwrap();
            let d = sim.world().resource::<Decomposition>();
            churn = churn.max(d.ghosts_spawned + d.ghosts_despawned);
        }
        let d = sim.world().resource::<Decomposition>().clone();
        (owned_state(&mut sim), d, churn)
    });
    let mut state = State::new();
    for (part, ..) in &parts {
        state.extend(part.iter().map(|(k, v)| (*k, v.clone())));
    }
    assert_eq!(state, one.state, "4 ranks by bisection");
    let axes: std::collections::BTreeSet<usize> =
        parts[0].1.partition.cuts.iter().map(|c| c.axis).collect();
    assert_eq!(
        axes.len(),
        2,
        "cuts along both axes: {:?}",
        parts[0].1.partition
    );
    // In units of dx: the part's side L = 48, the support R = 2 h = 4 dx.
    let (side, r) = (48.0, 4.0);
    let band = |w: f64| 4.0 * side * w + std::f64::consts::PI * w * w;
    for (rank, (_, d, churn)) in parts.iter().enumerate() {
        let ghosts = d.ghosts as f64;
        assert!(
            ghosts >= 0.9 * band(r - 1.0) && ghosts <= 1.1 * band(r),
            "rank {rank}: {ghosts} ghosts, a band of one support holds {:.0}",
            band(r)
        );
        assert!(
            *churn * 10 <= d.ghosts,
            "rank {rank}: {churn} ghosts spawned or despawned of {}",
            d.ghosts
        );
    }
}

/// The 3D Taylor-Green vortex at 16^3 with shifting and the entropy equation.
fn build_tg3d(d: Option<DomainDecomposition>) -> Simulation<D3> {
    use ecsph::validation::taylor_green_3d::TaylorGreen3d;
    let scene = TaylorGreen3d {
        n: 16,
        relax_iterations: 10,
        shifting: Some(ParticleShifting::default()),
        ..TaylorGreen3d::default()
    };
    scene.build_with(None, decomposed(d)).unwrap()
}

/// [`build_tg3d`] on one rank after `steps` steps.
fn one_rank_3d(steps: u64) -> State {
    let mut one = build_tg3d(None);
    one.run_steps(steps).unwrap();
    owned_state(&mut one)
}

/// The 3D Taylor-Green vortex with shifting and the entropy equation on 2, 3 and 4 ranks by
/// bisection and on 2 ranks in slabs: the one-rank state bit for bit.
#[test]
fn taylor_green_3d_by_bisection_and_in_slabs_is_bit_identical() {
    use ecsph::systems::decomposition::Partitioning;
    let build = build_tg3d;
    let steps = 10;
    let one = one_rank_3d(steps);
    for (ranks, how) in [
        (2, Partitioning::Bisection),
        (3, Partitioning::Bisection),
        (4, Partitioning::Bisection),
        (2, Partitioning::Slabs(Some(2))),
    ] {
        let parts = ThreadRanks::run(ranks, |comm| {
            let mut sim = build(Some(
                DomainDecomposition::new(Ranks::new(comm)).partitioning(how),
            ));
            sim.run_steps(steps).unwrap();
            (
                owned_state(&mut sim),
                sim.world().resource::<Decomposition>().ghosts,
            )
        });
        assert!(parts.iter().all(|p| p.1 > 0));
        let mut many = BTreeMap::new();
        for (part, _) in parts {
            many.extend(part);
        }
        assert_eq!(many.len(), one.len(), "{ranks} ranks, {how:?}");
        let differing = one
            .iter()
            .filter(|(id, s)| many.get(*id) != Some(*s))
            .count();
        assert_eq!(
            differing, 0,
            "{ranks} ranks, {how:?}: particles that differ"
        );
    }
}

/// The fluid particles a rank holds right after this step's exchange: id, position, ghost.
#[derive(Resource, Default)]
struct AtExchange(Vec<(u64, DVec3, bool)>);

fn record_at_exchange(
    particles: Query<(&ParticleId, &Position<D3>, Has<Ghost>), With<Fluid>>,
    mut at: ResMut<AtExchange>,
) {
    at.0 = particles.iter().map(|(id, r, g)| (id.0, r.0, g)).collect();
}

/// The halo trimmed to reach (the default) holds exactly the other ranks' particles within
/// one support of one of the rank's own at the exchange's positions, no more and no fewer
/// (brute force over every pair),
/// fewer than the halo measured from the box around them, and either way the run is the
/// one-rank run bit for bit: the 3D Taylor-Green vortex on 4 ranks by bisection and on 8.
#[test]
fn the_halo_holds_exactly_the_particles_within_one_support_of_a_rank_s_own() {
    type Points = Vec<(u64, DVec3)>;
    let build = build_tg3d;
    let steps = 6;
    let one = one_rank_3d(steps);
    for ranks in [4, 8] {
        let mut trimmed = 0;
        for trim in [true, false] {
            let parts = ThreadRanks::run(ranks, |comm| {
                let d = DomainDecomposition::new(Ranks::new(comm)).trim_halo(trim);
                let mut sim = build(Some(d));
                sim.world_mut().insert_resource(AtExchange::default());
                sim.add_systems(SphSystems::Neighbours, record_at_exchange);
                sim.run_steps(steps).unwrap();
                let world = sim.world();
                let at = &world.resource::<AtExchange>().0;
                let points = |ghost: bool| -> Points {
                    at.iter()
                        .filter(|p| p.2 == ghost)
                        .map(|&(id, r, _)| (id, r))
                        .collect()
                };
                let (own, ghosts) = (points(false), points(true));
                let radius = world.resource::<SmoothingKernel>().radius();
                let domain = world.resource::<Domain<D3>>().clone();
                (owned_state(&mut sim), own, ghosts, radius, domain)
            });
            let mut many = BTreeMap::new();
            for p in &parts {
                many.extend(p.0.clone());
            }
            assert_eq!(
                many, one,
                "{ranks} ranks, trimmed {trim}: the one-rank state"
            );
            let everyone: Points = parts.iter().flat_map(|p| p.1.clone()).collect();
            let mut held = 0;
            for (rank, (_, own, ghosts, radius, domain)) in parts.iter().enumerate() {
                let ids: std::collections::BTreeSet<u64> = own.iter().map(|p| p.0).collect();
                let near: std::collections::BTreeSet<u64> = everyone
                    .iter()
                    .filter(|(id, x)| {
                        !ids.contains(id)
                            && own
                                .iter()
                                .any(|(_, y)| domain.separation(*x, *y).length() < *radius)
                    })
                    .map(|p| p.0)
                    .collect();
                let got: std::collections::BTreeSet<u64> = ghosts.iter().map(|p| p.0).collect();
                assert!(
                    near.is_subset(&got),
                    "{ranks} ranks, trimmed {trim}, rank {rank}: a neighbour is not a ghost"
                );
                if trim {
                    assert_eq!(got, near, "{ranks} ranks, rank {rank}: ghosts beyond reach");
                }
                held += got.len();
            }
            if trim {
                trimmed = held;
            } else {
                assert!(
                    trimmed < held,
                    "{ranks} ranks: {trimmed} ghosts trimmed, {held} by the box"
                );
            }
        }
    }
}

/// More ranks than useful: a 6 x 6 lattice filling a periodic box, cut among 40 ranks,
/// leaves ranks without a particle; they take part in every collective with nothing to send,
/// and the run is the one-rank run bit for bit.
#[test]
fn ranks_without_particles_run_along() {
    let n = 6;
    let dx = 1.0 / n as f64;
    let build = |d: Option<DomainDecomposition>| {
        let mut sim = paper_box(DVec2::splat(1.0), 1.3 * dx, d);
        let lattice = ecsph::scene::lattice::<D2>([n, n, 1], dx);
        let tau = 2.0 * std::f64::consts::PI;
        sim.spawn_fluid(&lattice, dx, |r| DVec2::new(0.01 * (tau * r.y).sin(), 0.0));
        sim.initialize().unwrap();
        sim
    };
    let steps = 10;
    let one = run(0, steps, build, |d| d);
    let parts = ThreadRanks::run(40, |comm| {
        let mut sim = build(Some(DomainDecomposition::new(Ranks::new(comm))));
        sim.run_steps(steps).unwrap();
        (
            owned_state(&mut sim),
            sim.world().resource::<Decomposition>().owned,
        )
    });
    assert!(
        parts.iter().any(|p| p.1 == 0),
        "some rank should hold nothing"
    );
    let mut many = State::new();
    for (part, _) in parts {
        many.extend(part);
    }
    assert_eq!(many.len(), n * n);
    assert_eq!(many, one.state);
}

/// A scene built per rank: each of 3 ranks spawns only its share of a perturbed lattice
/// (`Simulation::share`, `scene::lattice_range`, `testing::perturb_from`), never the whole
/// lattice; the first exchange cuts space at the quantiles of all shares (found
/// collectively) and sends every particle to its owner. The run equals one rank building
/// the whole lattice, bit for bit; so does the Taylor-Green start built per rank.
#[test]
fn a_scene_built_per_rank_holds_only_its_share_and_runs_bit_identical() {
    use ecsph::scene::{lattice_len, lattice_range};
    let counts = [24, 18, 1];
    let dx = 1.0 / 24.0;
    let build = |d: Option<DomainDecomposition>| {
        let mut sim = paper_box(DVec2::new(1.0, 0.75), 1.5 * dx, d);
        let range = sim.share().range(lattice_len::<D2>(counts));
        let mut points = lattice_range::<D2>(counts, dx, range.clone());
        ecsph::testing::perturb_from(&mut points, 0.2 * dx, 7, range.start);
        let tau = 2.0 * std::f64::consts::PI;
        sim.spawn_fluid_from(range.start as u64, &points, dx, |r| {
            DVec2::new(0.01 * (tau * r.y / 0.75).sin(), 0.0)
        });
        let held = sim.particle_count();
        sim.initialize().unwrap();
        (sim, held)
    };
    let steps = 10;
    let (mut one, all) = build(None);
    assert_eq!(all, 24 * 18);
    one.run_steps(steps).unwrap();
    let one = owned_state(&mut one);
    let parts = ThreadRanks::run(3, |comm| {
        let (mut sim, held) = build(Some(DomainDecomposition::new(Ranks::new(comm))));
        sim.run_steps(steps).unwrap();
        (owned_state(&mut sim), held)
    });
    let mut many = State::new();
    for (part, held) in parts {
        assert_eq!(held, 24 * 18 / 3, "a rank spawned more than its share");
        many.extend(part);
    }
    assert_eq!(many, one);

    // The Taylor-Green starts, on the lattice and packed (each rank packs its share with
    // the others' around it, `scene::relax_share`).
    for relax_iterations in [0, 20] {
        let scene = TaylorGreen {
            nx: 48,
            relax_iterations,
            ..TaylorGreen::default()
        };
        let build = |d: Option<DomainDecomposition>| scene.build_with(None, decomposed(d)).unwrap();
        let one = run(0, steps, build, |d| d);
        let many = run(3, steps, build, |d| d);
        assert!(
            many.migrated > 0,
            "the shares should have moved to their owners"
        );
        assert_same(
            &one,
            &many,
            &format!(
                "Taylor-Green built per rank on 3 ranks, {relax_iterations} packing iterations"
            ),
        );
    }
}

/// Shares that overlap (two ranks spawning a particle of the same id) are refused on every
/// rank with the smallest repeated id, before any step.
#[test]
fn overlapping_shares_are_a_typed_error_on_every_rank() {
    let dx = 0.05;
    let errors = ThreadRanks::run(2, |comm| {
        let ranks = Ranks::new(comm);
        let me = ranks.rank();
        let mut sim = Simulation::<D2>::builder()
            .domain(Domain::periodic(DVec2::ZERO, DVec2::ONE))
            .kernel(KernelKind::WendlandC2, 1.5 * dx)
            .eos(WeaklyCompressible::linear(1.0, 10.0))
            .add_plugin(DomainDecomposition::new(ranks))
            .build()
            .unwrap();
        let points = ecsph::scene::lattice::<D2>([20, 20, 1], dx);
        // Rank 0 spawns indices 0..250, rank 1 indices 150..400: 150..250 twice.
        let range = if me == 0 { 0..250 } else { 150..400 };
        sim.spawn_fluid_from(range.start as u64, &points[range], dx, |_| DVec2::ZERO);
        sim.initialize().err()
    });
    for e in errors {
        match e {
            Some(SphError::InvalidParticle { id, quantity, .. }) => {
                assert_eq!((id, quantity), (150, "id"));
            }
            other => panic!("expected the repeated id, got {other:?}"),
        }
    }
}

/// A per-rank memory budget that the scene's estimate exceeds on one rank is a typed error
/// before any particle is spawned, naming the ranks it needs; on 4 ranks the same scene runs
/// under the same budget, bit-identical to one rank without it.
#[test]
fn the_memory_budget_refuses_one_rank_and_the_scene_runs_on_four() {
    use ecsph::systems::decomposition::budget::rank_particles;
    let scene = TaylorGreen {
        nx: 40,
        relax_iterations: 0,
        ..TaylorGreen::default()
    };
    let dx = 1.0 / 40.0;
    let radius = SmoothingKernel::new(scene.kernel, scene.h_over_dx * dx).radius();
    let per = ecsph::systems::decomposition::MemoryBudget::DEFAULT_BYTES_PER_PARTICLE[0];
    // Between the estimates of 4 ranks and of 2: refused on 1 (and 2), admitted on 4.
    let four = rank_particles(1600, 4, 2, dx, radius) * per;
    let two = rank_particles(1600, 2, 2, dx, radius) * per;
    assert!(four < two);
    let budget = ((four + two) / 2.0) as u64;
    let build = |d: Option<DomainDecomposition>| scene.build_with(None, decomposed(d));
    let refused = ThreadRanks::run(1, |comm| {
        build(Some(
            DomainDecomposition::new(Ranks::new(comm)).memory_budget(budget),
        ))
        .err()
    });
    match &refused[0] {
        Some(SphError::MemoryBudget {
            ranks: 1,
            ranks_needed: Some(r),
            particles: 1600,
            ..
        }) => {
            let fewest = (1..=4)
                .find(|&r| rank_particles(1600, r, 2, dx, radius) * per <= budget as f64)
                .unwrap();
            assert_eq!(*r, fewest);
        }
        other => panic!("expected the budget's refusal, got {other:?}"),
    }
    let message = refused[0].as_ref().unwrap().to_string();
    assert!(message.contains("at least"), "{message}");
    let steps = 5;
    let one = run(0, steps, |d| build(d).unwrap(), |d| d);
    let many = run(4, steps, |d| build(d).unwrap(), |d| d.memory_budget(budget));
    assert_same(&one, &many, "4 ranks under the budget");
}

/// A restart on several ranks divides a snapshot by row groups, not by files: a 3-rank
/// snapshot of 1600 particles in row groups of 64 rows read on 2 and 4 ranks gives each rank
/// at most its share of the row groups (whole files would give one rank two thirds of the
/// rows on 2 ranks and a third on 4), every row once.
#[test]
fn a_restart_divides_the_snapshot_by_row_groups() {
    use ecsph::output::restart::{read_snapshot, read_snapshot_share};
    let dir = crate::common::scratch_dir("dist-groups");
    let scene = TaylorGreen {
        nx: 40,
        relax_iterations: 0,
        ..TaylorGreen::default()
    };
    let rows = 64;
    ThreadRanks::run(3, |comm| {
        let out = OutputConfig::new(&dir).every_steps(1).row_group_rows(rows);
        let d = DomainDecomposition::new(Ranks::new(comm));
        let mut sim = scene.build_with(Some(out), |b| b.add_plugin(d)).unwrap();
        sim.run_steps(1).unwrap();
        sim.finish().unwrap();
    });
    let file = |r: usize| dir.join(format!("particles/step-000000000001.r{r:04}.parquet"));
    let groups: usize = (0..3)
        .map(|r| {
            read_snapshot(&file(r))
                .unwrap()
                .batch
                .num_rows()
                .div_ceil(rows)
        })
        .sum();
    assert!(groups >= 24, "{groups} row groups");
    for ranks in [2, 4] {
        let mut ids: Vec<u64> = Vec::new();
        for r in 0..ranks {
            let share = ecsph::scene::Share::new(r, ranks);
            let s = read_snapshot_share(&file(0), share).unwrap();
            let n = s.batch.num_rows();
            assert!(
                n <= rows * groups.div_ceil(ranks),
                "rank {r} of {ranks} read {n} rows"
            );
            let id = s.batch.column_by_name("id").unwrap();
            let id = id
                .as_any()
                .downcast_ref::<arrow_array::UInt64Array>()
                .unwrap();
            ids.extend(id.values().iter());
        }
        ids.sort_unstable();
        assert_eq!(
            ids,
            (0..1600).collect::<Vec<u64>>(),
            "every row once on {ranks} ranks"
        );
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A restart on several ranks reads its part of space: the dam break written on 3 ranks in
/// row groups of 64 rows (fluid and walls), restarted on 2 and on 4 ranks. Each rank reads
/// only the row groups whose box meets its part (by the footers' statistics), keeps the rows
/// in it, every row once over the ranks, and the first exchange (which the continuity form
/// runs inside the restart) finds every particle, fluid or wall, on its owner: nothing
/// migrates. A read by count (the fallback) would move most of them.
#[test]
fn a_restart_reads_each_ranks_part_of_space() {
    use ecsph::output::restart::snapshot_row_groups;
    let dir = crate::common::scratch_dir("dist-region");
    let snapshot = write_dam_break(&dir, 3, 10, 64);
    let groups = snapshot_row_groups(&snapshot).unwrap();
    let total: usize = groups.iter().map(|g| g.rows).sum();
    assert_eq!(total, 800 + 1038, "fluid and walls");
    for ranks in [2, 4] {
        let reads = ThreadRanks::run(ranks, |comm| {
            let mut sim = build_db(Some(DomainDecomposition::new(Ranks::new(comm))));
            sim.despawn_fluid();
            sim.despawn_walls();
            sim.restart_from(&snapshot).unwrap();
            let dec = sim.world().resource::<Decomposition>().clone();
            (
                dec.restart.expect("a restart read"),
                dec.migrated,
                dec.exchanges,
            )
        });
        let kept: usize = reads.iter().map(|r| r.0.rows_kept).sum();
        assert_eq!(kept, total, "every row once on {ranks} ranks");
        for (r, (read, migrated, exchanges)) in reads.iter().enumerate() {
            let what = format!("rank {r} of {ranks}: {read:?}");
            assert!(!read.fell_back, "{what}");
            assert_eq!((*exchanges, *migrated), (1, 0), "{what}");
            assert_eq!(read.groups, groups.len(), "{what}");
            assert!(read.groups_read < read.groups, "{what}");
            assert!(
                read.rows_read < total && read.rows_kept <= read.rows_read,
                "{what}"
            );
        }
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Restarts read per rank: a Couette channel (walls, written by rank 0 only) run on 3 ranks
/// to a snapshot of row groups of 8 rows (rank 0's walls and fluid across them) continues on
/// 2 ranks and on 4, each rank reading its share of the row groups and every wall, each the
/// uninterrupted one-rank run bit for bit.
#[test]
fn a_wall_scene_restarts_on_fewer_and_more_ranks_reading_shares() {
    use ecsph::validation::channel::{Channel, ChannelFlow};
    let dir = crate::common::scratch_dir("dist-walls");
    let scene = Channel::morris1997(ChannelFlow::Couette, 10);
    let (first, more) = (10, 10);
    let with = |d: Option<DomainDecomposition>| {
        move |b: SimulationBuilder<D2>| match d {
            Some(d) => b.add_plugin(d),
            None => b,
        }
    };
    let reference = run(
        0,
        first + more,
        |d| scene.build_with(None, with(d)).unwrap(),
        |d| d,
    );
    ThreadRanks::run(3, |comm| {
        let d = DomainDecomposition::new(Ranks::new(comm));
        let out = OutputConfig::new(&dir).every_steps(first).row_group_rows(8);
        let mut sim = scene.build_with(Some(out), with(Some(d))).unwrap();
        sim.run_steps(first).unwrap();
        sim.finish().unwrap();
    });
    let snapshot = dir.join(format!("particles/step-{first:012}.r0000.parquet"));
    for ranks in [2, 4] {
        let restarted = run(
            ranks,
            more,
            |d| {
                let mut sim = scene.empty_with(None, with(d)).unwrap();
                sim.restart_from(&snapshot).unwrap();
                sim
            },
            |d| d,
        );
        assert_same(
            &reference,
            &restarted,
            &format!("restarted on {ranks} ranks"),
        );
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A plugin's time-step limit proposed only where some particles are (here, by the ranks
/// that own a particle left of x = 0.3): the ranks take the smallest over all of them, so 3
/// ranks step as one does, bit for bit.
#[test]
fn a_plugin_s_time_step_limit_is_the_same_on_every_rank() {
    struct Capped;
    fn propose(
        clock: Res<Clock>,
        particles: Query<&Position<D2>, (With<Fluid>, Without<Ghost>)>,
        mut limits: ResMut<PluginStepLimits>,
    ) {
        if clock.ready && particles.iter().any(|r| r.0.x < 0.3) {
            // Below the acoustic limit after the first step, so it sets every later one.
            limits.propose("left_cap", 0.8 * clock.dt).unwrap();
        }
    }
    impl SphPlugin<D2> for Capped {
        fn name(&self) -> &'static str {
            "capped"
        }
        fn time_step_limits(&self) -> &'static [&'static str] {
            &["left_cap"]
        }
        fn build(&self, sim: &mut Simulation<D2>) -> SphResult<()> {
            sim.add_systems(SphSystems::BodyForces, propose);
            Ok(())
        }
    }
    let build = |d: Option<DomainDecomposition>| {
        taylor_green()
            .build_with(None, |b| decomposed(d)(b.add_plugin(Capped)))
            .unwrap()
    };
    let steps = 12;
    let one = run(0, steps, build, |d| d);
    let three = run(3, steps, build, |d| d);
    assert_same(&one, &three, "3 ranks, a plugin's limit");
    // Each capped step is 0.8 of the one before: the limit set them, and the run covered
    // less time than the uncapped one.
    let free = run(0, steps, build_tg, |d| d);
    assert!(
        one.time < 0.5 * free.time,
        "{} against {}",
        one.time,
        free.time
    );
}
