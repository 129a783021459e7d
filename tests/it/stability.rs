//! Runs that leave their stability envelope stop with a typed error that names the step, the
//! particle, the quantity and the likely cause, and leave their output readable.

use crate::common::*;
use bevy_ecs::prelude::*;
use ecsph::output::restart::read_snapshot;
use ecsph::output::table_files;
use ecsph::prelude::*;

fn tg(
    stepping: TimeStepping,
    checks: StabilityChecks,
    output: Option<&std::path::Path>,
) -> Simulation<D2> {
    let n = 20;
    let dx = 1.0 / n as f64;
    let mut b = Simulation::<D2>::builder()
        .domain(Domain::periodic(DVec2::ZERO, DVec2::ONE))
        .kernel(KernelKind::WendlandC2, 1.5 * dx)
        .eos(WeaklyCompressible::linear(1.0, 10.0))
        .dissipation(MonaghanClearyGingold::new(1e-2))
        .time_stepping(stepping)
        .stability(checks);
    if let Some(dir) = output {
        b = b.output(OutputConfig::new(dir).every_steps(5));
    }
    let mut sim = b.build().unwrap();
    sim.spawn_fluid(&ecsph::testing::lattice::<D2>([n, n, 1], dx), dx, |_| {
        DVec2::ZERO
    });
    let pi2 = 2.0 * std::f64::consts::PI;
    set_velocities(&mut sim, 0.05, 3, |r: DVec2| {
        DVec2::new(
            -(pi2 * r.x).cos() * (pi2 * r.y).sin(),
            (pi2 * r.x).sin() * (pi2 * r.y).cos(),
        )
    });
    sim
}

/// The acoustic limit here is h/(c0 + |u|) = 0.075 / 11 = 6.8e-3 s; a fixed step 4x that
/// blows up, and the error says so.
#[test]
fn a_step_beyond_the_cfl_limit_is_caught_with_its_cause() {
    let dir = crate::common::scratch_dir("stab");
    let stepping = TimeStepping {
        fixed: Some(4.0 * 0.075 / 11.0),
        ..Default::default()
    };
    let mut sim = tg(stepping, StabilityChecks::default(), Some(&dir));
    let err = sim.run_steps(500).unwrap_err();
    let msg = err.to_string();
    eprintln!("{msg}");
    assert!(
        matches!(err, SphError::Unstable { .. } | SphError::NonFinite { .. }),
        "{err}"
    );
    assert!(msg.contains("acoustic CFL limit"), "{msg}");
    assert!(
        msg.contains("step 2,"),
        "the blow-up is caught at its first step: {msg}"
    );
    // Every snapshot written before the failure is readable, and the failing state is kept
    // apart from the dataset with the error in its metadata.
    for f in table_files(&dir, "particles").unwrap() {
        read_snapshot(&f).unwrap();
    }
    let failed = table_files(&dir, "failure").unwrap();
    assert_eq!(failed.len(), 1);
    let snap = read_snapshot(&failed[0]).unwrap();
    assert_eq!(snap.metadata.get("error"), Some(&msg));
    // The last good state (the start of the failing step) is a regular snapshot, and the run
    // restarts from it.
    let (SphError::Unstable { step, .. } | SphError::NonFinite { step, .. }) = err else {
        unreachable!()
    };
    let last = table_files(&dir, "particles").unwrap().pop().unwrap();
    let good = read_snapshot(&last).unwrap();
    assert_eq!(
        good.metadata["step"],
        (step - 1).to_string(),
        "{}",
        last.display()
    );
    assert_eq!(sim.clock().step, step - 1);
    let mut empty = Simulation::<D2>::builder()
        .domain(Domain::periodic(DVec2::ZERO, DVec2::ONE))
        .kernel(KernelKind::WendlandC2, 1.5 / 20.0)
        .eos(WeaklyCompressible::linear(1.0, 10.0))
        .dissipation(MonaghanClearyGingold::new(1e-2))
        .build()
        .unwrap();
    empty.restart_from(&last).unwrap();
    empty.run_steps(5).unwrap();
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The default checks with the debug invariants on.
fn debug_invariants() -> StabilityChecks {
    StabilityChecks {
        debug_invariants: true,
        ..Default::default()
    }
}

#[test]
fn a_stable_run_passes_the_checks() {
    let mut sim = tg(TimeStepping::default(), debug_invariants(), None);
    sim.run_steps(100).unwrap();
}

/// A user force that feeds the flow (`f = +0.5 m u`): energy is created, which an isolated
/// scene never does.
fn pump(mut q: Query<(&Mass, &Velocity<D2>, &mut Force<D2>), With<Fluid>>) {
    for (m, u, mut f) in &mut q {
        f.0 += u.0 * (5.0 * m.0);
    }
}

#[test]
fn energy_created_from_nothing_is_caught() {
    let mut sim = tg(TimeStepping::default(), StabilityChecks::default(), None);
    sim.add_systems(SphSystems::BodyForces, pump);
    let err = sim.run_steps(2000).unwrap_err();
    assert!(
        matches!(
            err,
            SphError::Unstable {
                quantity: "energy balance rise / initial kinetic energy",
                ..
            }
        ),
        "{err}"
    );
}

#[derive(Resource, Default)]
struct Kicked(u32);

/// From the fifth call on, a sudden force of 1e6 m/s^2 on every particle.
fn sudden_force(mut calls: ResMut<Kicked>, mut q: Query<(&Mass, &mut Force<D2>), With<Fluid>>) {
    calls.0 += 1;
    if calls.0 >= 5 {
        for (m, mut f) in &mut q {
            f.0.x += 1e6 * m.0;
        }
    }
}

#[test]
fn a_collapsing_time_step_is_caught() {
    let mut sim = tg(
        TimeStepping::default(),
        StabilityChecks {
            dt_floor: 0.1,
            energy_rise: None,
            ..Default::default()
        },
        None,
    );
    sim.world_mut().init_resource::<Kicked>();
    sim.add_systems(SphSystems::BodyForces, sudden_force);
    let err = sim.run_steps(20).unwrap_err();
    let SphError::Unstable {
        quantity: "dt",
        cause,
        ..
    } = &err
    else {
        panic!("{err}")
    };
    assert!(
        cause.contains("limit collapsed") && cause.contains("|a|max = 1.000e6"),
        "{cause}"
    );
}

fn poison(mut q: Query<&mut Force<D2>, With<Fluid>>) {
    if let Some(mut f) = q.iter_mut().nth(7) {
        f.0.y = f64::NAN;
    }
}

/// With the debug invariants on, the first set that produced a non-finite value is named.
#[test]
fn debug_invariants_name_the_set_that_broke_the_state() {
    let mut sim = tg(TimeStepping::default(), debug_invariants(), None);
    sim.add_systems(SphSystems::BodyForces, poison);
    let err = sim.step().unwrap_err();
    let SphError::NonFinite {
        stage, quantity, ..
    } = &err
    else {
        panic!("{err}")
    };
    assert_eq!((*stage, *quantity), ("BodyForces", "force"), "{err}");
}

#[test]
fn a_particle_outside_a_bounded_box_at_start_is_rejected() {
    let mut sim = Simulation::<D2>::builder()
        .domain(Domain::bounded(DVec2::ZERO, DVec2::ONE))
        .kernel(KernelKind::WendlandC2, 0.05)
        .eos(WeaklyCompressible::linear(1.0, 10.0))
        .build()
        .unwrap();
    spawn_two_particles(&mut sim, DVec2::new(1.5, 0.5), DVec2::ZERO);
    let err = sim.initialize().unwrap_err();
    assert!(
        matches!(err, SphError::OutsideDomain { id: 1, step: 0, .. }),
        "{err}"
    );
}

/// Particles placed outside a periodic box are wrapped into it before the first force
/// evaluation: a lattice shifted by a whole box length (+1 m in x, -2 m in y) is the same scene
/// as the unshifted one, so its density starts at the unshifted value (not 0.62 rho0, as
/// when the far images were clamped into the last cell) and the runs agree to the rounding
/// of the shifted coordinates.
#[test]
fn particles_outside_a_periodic_box_are_wrapped_at_the_start() {
    let run = |shift: DVec2| {
        let n = 16;
        let dx = 1.0 / n as f64;
        let mut sim = Simulation::<D2>::builder()
            .domain(Domain::periodic(DVec2::ZERO, DVec2::ONE))
            .kernel(KernelKind::WendlandC2, 1.5 * dx)
            .scheme(Colagrossi2017::new(
                WeaklyCompressible::linear(1.0, 10.0),
                1e-2,
            ))
            .build()
            .unwrap();
        let pts: Vec<DVec2> = ecsph::scene::lattice::<D2>([n, n, 1], dx)
            .into_iter()
            .map(|r| r + shift)
            .collect();
        sim.spawn_fluid(&pts, dx, |r| {
            DVec2::new((2.0 * std::f64::consts::PI * r.y).sin(), 0.0) * 0.1
        });
        sim.initialize().unwrap();
        let rho_min = sim.diagnostics().min_density;
        sim.run_steps(5).unwrap();
        (rho_min, state(&mut sim), sim.diagnostics().kinetic)
    };
    let (rho0, a, k0) = run(DVec2::ZERO);
    let (rho1, b, k1) = run(DVec2::new(1.0, -2.0));
    assert!((rho1 - rho0).abs() < 1e-12 * rho0, "{rho1} vs {rho0}");
    assert!((k1 - k0).abs() < 1e-9 * k0, "{k1} vs {k0}");
    for (x, y) in a.iter().zip(&b) {
        assert_eq!(x.0, y.0);
        assert!((x.1 - y.1).length() < 1e-12, "{} vs {}", x.1, y.1);
    }
}
