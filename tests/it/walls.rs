//! Walls (Adami, Hu & Adams 2012): channel flows against their series solutions, free-slip,
//! the wall rows of the Parquet table, and restart with walls.

use bevy_ecs::prelude::With;
use ecsph::prelude::*;
use ecsph::validation::channel::{Channel, ChannelFlow, Lattice};
use std::path::PathBuf;

fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("ecsph-walls-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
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
    let state = |sim: &mut Simulation<D2>| {
        let world = sim.world_mut();
        let mut v: Vec<(u64, [f64; 4])> = world
            .query::<(&ParticleId, &Position<D2>, &Velocity<D2>)>()
            .iter(world)
            .map(|(id, r, u)| (id.0, [r.0.x, r.0.y, u.0.x, u.0.y]))
            .collect();
        v.sort_by_key(|p| p.0);
        v
    };
    assert_eq!(state(&mut fresh), state(&mut full));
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
