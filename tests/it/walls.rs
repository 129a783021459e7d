//! Walls (Adami, Hu & Adams 2012): channel flows against their series solutions, free-slip,
//! the wall rows of the Parquet table, and restart with walls.

use bevy_ecs::prelude::With;
use ecsph::prelude::*;
use ecsph::validation::channel::{Channel, ChannelFlow, Lattice};
use std::path::PathBuf;

fn temp_dir(name: &str) -> PathBuf {
    crate::common::scratch_dir(&format!("walls-{name}"))
}

/// Every particle's `(id, [x, y, vx, vy])`, by id: what a restart must reproduce bit for bit.
fn kinematic_state(sim: &mut Simulation<D2>) -> Vec<(u64, [f64; 4])> {
    let world = sim.world_mut();
    let mut v: Vec<(u64, [f64; 4])> = world
        .query::<(&ParticleId, &Position<D2>, &Velocity<D2>)>()
        .iter(world)
        .map(|(id, r, u)| (id.0, [r.0.x, r.0.y, u.0.x, u.0.y]))
        .collect();
    v.sort_by_key(|p| p.0);
    v
}

fn linf_at(scene: &Channel, times: &[f64]) -> Vec<f64> {
    let mut sim = scene.build(None).unwrap();
    times
        .iter()
        .map(|&t| {
            sim.run_until(t).unwrap();
            scene.linf_rel(&mut sim)
        })
        .collect()
}

/// Morris et al. (1997)'s Poiseuille flow at 40 particles across (hexagonal lattice,
/// h/dx = 2, MCG): the target is an L_inf error under 1% of the peak velocity at
/// every comparison time. Measured: 0.45% (VALIDATION.md). On a square lattice the same
/// scene has a 3.7% floor that refinement at fixed h/dx does not remove (the lattice
/// anisotropy of MCG's shear term, VALIDATION.md); that is a documented result, not tested here.
#[test]
fn poiseuille_within_one_percent_at_40_across() {
    let scene = Channel::morris1997(ChannelFlow::Poiseuille, 40);
    let errors = linf_at(&scene, &[0.0225, 0.1125, 0.5]);
    eprintln!("Poiseuille ny = 40, L_inf / u_max: {errors:?}");
    for e in errors {
        assert!(e < 0.01, "{e}");
    }
}

/// Couette flow from rest, top wall moving (a moving wall): within 1% at 40 across, and the
/// error of the transient falls with resolution at second order for Morris (ratio of the
/// worst errors at ny = 10 and 20 measured 5.8, so > 3 is the bound).
#[test]
fn couette_within_one_percent_and_converging() {
    let scene = Channel::morris1997(ChannelFlow::Couette, 40);
    let errors = linf_at(&scene, &[0.0225, 0.1125, 0.5]);
    eprintln!("Couette ny = 40, L_inf / v0: {errors:?}");
    for e in &errors {
        assert!(*e < 0.01, "{e}");
    }
    let worst = |ny| {
        let s = Channel {
            model: PaperDissipation::Morris,
            ..Channel::morris1997(ChannelFlow::Couette, ny)
        };
        linf_at(&s, &[0.0225, 0.045, 0.1125])
            .into_iter()
            .fold(0.0, f64::max)
    };
    let (e10, e20) = (worst(10), worst(20));
    eprintln!("Couette Morris: ny 10 {e10:.3e}, ny 20 {e20:.3e}");
    assert!(
        e10 / e20 > 3.0,
        "no second-order convergence: {e10} -> {e20}"
    );
}

/// Couette flow driven by a sliding lid (`SurfaceVelocity`: the top wall's surface moves, its
/// particles stay in place, no periodic belt): within 1% of the series solution at 40 across,
/// as with a translated lid, and no wall particle moves.
#[test]
fn a_sliding_lid_drives_couette_flow_without_moving() {
    let scene = Channel {
        sliding_lid: true,
        ..Channel::morris1997(ChannelFlow::Couette, 40)
    };
    let mut sim = scene.build(None).unwrap();
    let walls_at = |sim: &mut Simulation<D2>| {
        let world = sim.world_mut();
        let mut v: Vec<(u64, DVec2)> = world
            .query_filtered::<(&ParticleId, &Position<D2>), With<Wall>>()
            .iter(world)
            .map(|(id, r)| (id.0, r.0))
            .collect();
        v.sort_by_key(|p| p.0);
        v
    };
    let before = walls_at(&mut sim);
    let mut errors = Vec::new();
    for t in [0.0225, 0.1125, 0.5] {
        sim.run_until(t).unwrap();
        errors.push(scene.linf_rel(&mut sim));
    }
    eprintln!("Couette, sliding lid, ny = 40, L_inf / v0: {errors:?}");
    for e in &errors {
        assert!(*e < 0.01, "{e}");
    }
    assert_eq!(walls_at(&mut sim), before);
}

/// Free-slip walls exert no shear: a body-force-driven channel accelerates as a plug,
/// `u = F t` everywhere, while no-slip holds the wall layer back.
#[test]
fn free_slip_walls_let_the_channel_flow_as_a_plug() {
    let scene = Channel::morris1997(ChannelFlow::Poiseuille, 12);
    let t = 0.05;
    let plug = |slip: WallSlip| {
        let mut sim = scene.build(None).unwrap();
        sim.world_mut().insert_resource(WallBoundary {
            slip,
            ..Default::default()
        });
        sim.run_until(t).unwrap();
        let world = sim.world_mut();
        world
            .query_filtered::<&Velocity<D2>, With<Fluid>>()
            .iter(world)
            .map(|u| (u.0.x / (scene.force * t) - 1.0).abs())
            .fold(0.0, f64::max)
    };
    let free = plug(WallSlip::FreeSlip);
    let no_slip = plug(WallSlip::NoSlip);
    eprintln!("max |u / (F t) - 1|: free-slip {free:.3e}, no-slip {no_slip:.3e}");
    assert!(free < 1e-6, "free-slip: {free}");
    assert!(no_slip > 0.3, "no-slip: {no_slip}");
}

/// Walls are written as `kind = wall` rows, and a restart from a snapshot (walls, moving
/// walls included) continues the run bit for bit.
#[test]
fn walls_in_the_table_and_restart_bit_for_bit() {
    let dir = temp_dir("walls_restart");
    let scene = Channel {
        lattice: Lattice::Square,
        ..Channel::morris1997(ChannelFlow::Couette, 10)
    };
    let every = 10;
    let mut full = scene
        .build(Some(OutputConfig::new(&dir).every_steps(every)))
        .unwrap();
    full.run_steps(20).unwrap();
    full.finish().unwrap();
    let snap = dir.join("particles/step-000000000010.r0000.parquet");
    let table = ecsph::output::restart::read_snapshot(&snap).unwrap();
    let kinds = table
        .batch
        .column_by_name("kind")
        .unwrap()
        .as_any()
        .downcast_ref::<arrow_array::StringArray>()
        .unwrap()
        .iter()
        .filter(|k| *k == Some("wall"))
        .count();
    assert_eq!(kinds, 2 * 4 * scene.nx, "4 wall rows per side");
    let mut fresh = scene.empty(None).unwrap();
    fresh.restart_from(&snap).unwrap();
    fresh.run_steps(10).unwrap();
    assert_eq!(kinematic_state(&mut fresh), kinematic_state(&mut full));
}

/// A restart of a channel driven by a sliding lid (`SurfaceVelocity`, columns
/// `surface_vx, surface_vy`) keeps the lid sliding: bit for bit with the uninterrupted run.
#[test]
fn a_sliding_lid_restarts_bit_for_bit() {
    let dir = temp_dir("sliding_restart");
    let scene = Channel {
        lattice: Lattice::Square,
        sliding_lid: true,
        ..Channel::morris1997(ChannelFlow::Couette, 10)
    };
    let mut full = scene
        .build(Some(OutputConfig::new(&dir).every_steps(10)))
        .unwrap();
    full.run_steps(20).unwrap();
    full.finish().unwrap();
    let snap = dir.join("particles/step-000000000010.r0000.parquet");
    let mut fresh = scene.empty(None).unwrap();
    fresh.restart_from(&snap).unwrap();
    let sliding = fresh
        .world_mut()
        .query::<&SurfaceVelocity<D2>>()
        .iter(fresh.world())
        .count();
    assert_eq!(sliding, 4 * scene.nx, "the lid's 4 layers slide again");
    fresh.run_steps(10).unwrap();
    assert_eq!(kinematic_state(&mut fresh), kinematic_state(&mut full));
    let _ = std::fs::remove_dir_all(&dir);
}

/// A scene with wall particles but no wall treatment is refused before the first step.
#[test]
fn wall_particles_need_the_wall_treatment() {
    let mut sim = Simulation::<D2>::builder()
        .kernel(KernelKind::WendlandC2, 0.13)
        .eos(WeaklyCompressible::linear(1000.0, 10.0))
        .build()
        .unwrap();
    sim.spawn_fluid(&[DVec2::ZERO, DVec2::new(0.1, 0.0)], 0.1, |_| DVec2::ZERO);
    sim.spawn_walls(&[DVec2::new(0.0, -0.1)], 0.1, |_| DVec2::ZERO);
    let err = sim.initialize().unwrap_err();
    assert!(
        err.to_string().contains("SimulationBuilder::walls"),
        "{err}"
    );
}

/// A jet at `U = 2 m/s` onto the top of a plate (`c0 = 10 (U + sqrt(2 g h_j))`, dx = 0.02):
/// with the default policy the first particle to reach the plate stops the run with an error
/// naming it (measured: at the first impact, step 366); with `PushOut` the run goes on, every
/// particle found is put back and counted, none is inside the plate after any step (a
/// brute-force test against the plate's box), and none went deeper than the compression of
/// one spacing, `(U / c0) dx` (measured 1.1e-2 dx against the bound 5.0e-2 dx; the depth
/// halves when c0 doubles, VALIDATION.md).
#[test]
fn a_jet_on_a_wall_top_is_an_error_by_default_and_pushed_out_when_asked() {
    use ecsph::validation::wall_jet::WallJet;
    let strict = WallJet {
        dx: 0.02,
        ..Default::default()
    };
    let mut sim = strict.build().unwrap();
    let err = sim.run_until(0.25).unwrap_err();
    let SphError::WallPenetration { id, position, .. } = &err else {
        panic!("{err}")
    };
    eprintln!("default policy: {err}");
    assert!(
        position[0].abs() < strict.plate_half_width() && position[1] < 0.0,
        "{id}"
    );
    let scene = WallJet {
        penetration: WallPenetration::PushOut,
        ..strict
    };
    let mut sim = scene.build().unwrap();
    let n0 = sim.particle_count();
    while sim.clock().time < 0.25 {
        sim.step().unwrap();
        assert_eq!(scene.inside_plate(&mut sim), 0, "step {}", sim.clock().step);
    }
    let c = *sim.world().resource::<WallPenetrationCount>();
    eprintln!(
        "push-out: {} steps, {} found and put back, deepest {:.3e} dx",
        sim.clock().step,
        c.total_corrected,
        c.deepest_ever / scene.dx
    );
    assert_eq!(sim.particle_count(), n0);
    assert!(c.total_inside > 0 && c.total_corrected == c.total_inside);
    let bound = scene.speed / scene.c0() * scene.dx;
    assert!(
        c.deepest_ever > 0.0 && c.deepest_ever < bound,
        "{} vs {bound}",
        c.deepest_ever
    );
}

/// The dam break run to T = 20 (impacts on the far wall, the plunging breaker, sloshing;
/// n = 10): no particle lost, none inside a wall after any step (a brute-force test against
/// the tank's walls), and the diagnostics count the ones put back.
#[test]
fn dam_break_to_t_20_loses_no_particle_and_leaves_none_in_a_wall() {
    use ecsph::validation::dam_break::DamBreak;
    let scene = DamBreak {
        n: 10,
        ..Default::default()
    };
    let mut sim = scene.build(None).unwrap();
    let n0 = sim.particle_count();
    let (a, end) = (scene.a, scene.time_of(20.0));
    let mut steps = 0;
    while sim.clock().time < end {
        sim.step().unwrap();
        steps += 1;
        let inside_now = sim.diagnostics_column("inside_walls").unwrap();
        if steps % 10 == 0 || inside_now > 0.0 {
            let world = sim.world_mut();
            let bad: Vec<_> = world
                .query_filtered::<(&ParticleId, &Position<D2>, &Velocity<D2>), With<Fluid>>()
                .iter(world)
                .filter(|(_, r, _)| {
                    r.0.y < 0.0 || r.0.x < 0.0 || (r.0.x > 4.0 * a && r.0.y < 8.0 * a)
                })
                .map(|(id, r, u)| (id.0, r.0, u.0))
                .collect();
            if !bad.is_empty() {
                eprintln!("step {steps}: {bad:?}; inside this step {inside_now}");
            }
            let inside = bad.len();
            assert_eq!(inside, 0, "step {steps}");
        }
    }
    assert_eq!(sim.particle_count(), n0);
    let (found, corrected, deepest) = scene.wall_corrections(&sim);
    eprintln!(
        "dam break n = 10 to T = 20: {steps} steps, {found} found in walls and put back, \
         deepest {:.2e} dx",
        deepest / scene.dx()
    );
    assert_eq!(found, corrected);
}

/// A tank shaken at 0.9 of its first mode's frequency from rest (`validation::sloshing`, 20
/// particles across, A = 2 mm, 3.4 periods): the first mode's amplitude follows the linear
/// theory (transient and forced response, viscous damping) within 10% of its peak. Measured
/// 5.2% at 20, 7.7% at 40 and 8.8% at 80 across: what bounds it is SPH's first mode being
/// 0.7-1.0% stiffer than potential theory at 40-80 (fitted; amplified fivefold this near
/// resonance) and 1.5-2 times the viscous damping (the density diffusion's), VALIDATION.md.
/// Without the wall motion nothing would slosh; the tank's walls follow the motion exactly.
#[test]
fn a_shaken_tank_sloshes_as_linear_theory_says() {
    use ecsph::validation::sloshing::{SloshingTank, errors};
    let scene = SloshingTank {
        n: 20,
        ..Default::default()
    };
    let mut sim = scene.build(None).unwrap();
    let samples = scene.run(&mut sim, 4.0, 0.02).unwrap();
    let (beta, wall) = errors(&samples);
    let peak = samples
        .iter()
        .map(|s| s.beta_theory.abs())
        .fold(0.0, f64::max);
    eprintln!("sloshing n = 20: beta_1 error {beta:.3e}, wall {wall:.3e} of the peak {peak:.3e} m");
    assert!(peak > 5e-3, "the tank did not slosh: {peak}");
    assert!(beta < 0.10, "first mode off the linear theory by {beta}");
    // The wall body is where its motion puts it (exactly, not integrated).
    let t = sim.clock().time;
    let shift =
        ecsph::systems::walls::motion::WallMotion::<D2>::state(&scene.motion(), t).displacement;
    let world = sim.world_mut();
    for (r, b) in world.query::<(&Position<D2>, &WallBody<D2>)>().iter(world) {
        assert_eq!(r.0, b.reference + shift);
    }
}

/// The same tank shaken at resonance at ten times the amplitude (A = 2 cm) for 15 s: waves
/// run up the walls and hit the lid; no particle is lost and none is left inside a wall
/// (the scene puts them back and counts them).
#[test]
fn a_tank_shaken_at_resonance_loses_no_particle() {
    use ecsph::validation::sloshing::SloshingTank;
    let scene = SloshingTank {
        n: 20,
        amplitude: 0.02,
        frequency_ratio: 1.0,
        ..Default::default()
    };
    let mut sim = scene.build(None).unwrap();
    let count = sim.particle_count();
    let mut max_kinetic = 0.0f64;
    while sim.clock().time < 15.0 {
        sim.step().unwrap();
        let (inside, corrected) = (
            sim.diagnostics_column("inside_walls").unwrap(),
            sim.diagnostics_column("wall_corrections").unwrap(),
        );
        let d = sim.diagnostics();
        assert_eq!(inside, corrected, "left inside at step {}", d.step);
        max_kinetic = max_kinetic.max(d.kinetic);
    }
    let pen = *sim.world().resource::<WallPenetrationCount>();
    eprintln!(
        "resonant sloshing to 15 s: {} steps, max kinetic {max_kinetic:.3e} J, {} put back, deepest {:.2e} dx",
        sim.clock().step,
        pen.total_corrected,
        pen.deepest_ever / scene.dx()
    );
    assert_eq!(sim.particle_count(), count);
    // Violent: the kinetic energy of a wave as high as the tank is deep, ~ rho g h^2 L / 8.
    assert!(max_kinetic > 10.0, "{max_kinetic}");
}
