//! The energy balance with walls (`systems::walls::work`): `E(t) - E(0) = W_walls(t)` for
//! shaken and sliding walls, to the integration error, which falls at second order with
//! `dt`; and the balance continues across a restart bit for bit.

use bevy_ecs::prelude::With;
use ecsph::prelude::*;
use ecsph::scene::{CLOSED, fluid_block, wall_layers, wall_layers_for};
use ecsph::systems::walls::motion::{HarmonicTranslation, PrescribedMotion};
use ecsph::systems::walls::work::WallWork;
use std::path::PathBuf;

/// How the box's walls move.
#[derive(Copy, Clone, Debug, PartialEq)]
enum Drive {
    /// All walls one body, shaken along `x` (`A = 0.02 m`, period 1 s).
    Shaken,
    /// Fixed walls, the lid's surface sliding at 0.5 m/s (`SurfaceVelocity`).
    Lid,
}

/// A closed unit box full of water (summation density, MCG `mu = 1 Pa s` with heating in
/// `form`, no-slip walls, no gravity (the settling under gravity makes the fixed walls'
/// pressure do work of its own), a background pressure of 1 kPa that keeps the fluid out of
/// tension (the shake's pressure swing is `rho0 a L / 2` = 0.4 kPa), `n` particles across, fixed `dt` if given, empty (for a restart) if `empty`.
fn water_box(
    n: usize,
    drive: Drive,
    form: EntropyForm,
    dt: Option<f64>,
    output: Option<OutputConfig>,
    empty: bool,
) -> Simulation<D2> {
    let (amp, omega) = (0.02, 2.0 * std::f64::consts::PI);
    let dx = 1.0 / n as f64;
    let h = 1.3 * dx;
    let layers = wall_layers_for(&SmoothingKernel::new(KernelKind::WendlandC2, h), dx);
    let pad = (layers as f64 + 1.0) * dx + 2.0 * amp;
    let mut b = Simulation::<D2>::builder()
        .name("water_box")
        .domain(Domain::bounded(DVec2::splat(-pad), DVec2::splat(1.0 + pad)))
        .kernel(KernelKind::WendlandC2, h)
        .eos(WeaklyCompressible::linear(1000.0, 20.0).with_background_pressure(1.0e3))
        .dissipation(MonaghanClearyGingold::new(1.0))
        .entropy(form)
        .walls(WallBoundary::default())
        .time_stepping(TimeStepping {
            fixed: dt,
            ..Default::default()
        });
    if drive == Drive::Shaken {
        b = b.add_plugin(PrescribedMotion::<D2>::new(
            0,
            HarmonicTranslation::<D2> {
                amplitude: DVec2::new(amp, 0.0),
                omega,
            },
        ));
    }
    if let Some(o) = output {
        b = b.output(o);
    }
    let mut sim = b.build().unwrap();
    if empty {
        return sim;
    }
    let (lo, hi) = (DVec2::ZERO, DVec2::ONE);
    sim.spawn_fluid(&fluid_block::<D2>(lo, hi, dx), dx, |_| DVec2::ZERO);
    let walls = wall_layers::<D2>(lo, hi, dx, layers, CLOSED);
    match drive {
        Drive::Shaken => {
            sim.spawn_wall_body(&walls, dx, 0);
        }
        Drive::Lid => {
            let entities = sim.spawn_walls(&walls, dx, |_| DVec2::ZERO);
            for (e, r) in entities.into_iter().zip(&walls) {
                if r.y > 1.0 && r.x > 0.0 && r.x < 1.0 {
                    sim.world_mut()
                        .entity_mut(e)
                        .insert(SurfaceVelocity::<D2>(DVec2::new(0.5, 0.0)));
                }
            }
        }
    }
    sim.calibrate_masses(1000.0).unwrap();
    sim.initialize().unwrap();
    sim
}

/// `(max |E - E0 - W|, max |W|)` over the steps to `t_end`.
fn balance(sim: &mut Simulation<D2>, t_end: f64) -> (f64, f64) {
    let first = sim.diagnostics().clone();
    assert_eq!(first.wall_work, 0.0);
    let (mut err, mut wmax) = (0.0f64, 0.0f64);
    while sim.clock().time < t_end - 1e-12 {
        sim.step().unwrap();
        let d = sim.diagnostics();
        assert_eq!(d.wall_work, sim.world().resource::<WallWork>().work);
        err = err.max((d.total - first.total - d.wall_work).abs());
        wmax = wmax.max(d.wall_work.abs());
    }
    (err, wmax)
}

/// The residual of the balance at the run's own `dt` and at a fixed `dt` and `dt/2`: under
/// 1% of the walls' work (which is the whole change of `E`: without it the residual would be
/// 100%), and second order in `dt` (ratio 4; > 3 asserted).
fn check_balance(drive: Drive, form: EntropyForm, t_end: f64) -> (f64, f64, f64) {
    let mut sim = water_box(20, drive, form, None, None, false);
    let (err, w) = balance(&mut sim, t_end);
    let dt = sim.clock().dt;
    let (err1, _) = balance(
        &mut water_box(20, drive, form, Some(dt), None, false),
        t_end,
    );
    let (err2, _) = balance(
        &mut water_box(20, drive, form, Some(0.5 * dt), None, false),
        t_end,
    );
    eprintln!(
        "{drive:?} {form:?}: max|W| {w:.4e} J; max|E - E0 - W| {err:.3e} (adaptive), \
         {err1:.3e} (dt {dt:.3e}), {err2:.3e} (dt/2): ratio {:.2}",
        err1 / err2
    );
    assert!(w > 1.0, "the walls did no work: {w}");
    assert!(err < 0.01 * w, "residual {err} against work {w}");
    assert!(err1 / err2 > 3.0, "not second order: {err1} -> {err2}");
    (err, err1, err2)
}

/// A box shaken along x: the walls' pressure does work on the fluid (E changes by ~19 J over
/// a period); `E - E0 - W_walls` is the integration error.
#[test]
fn a_shaken_box_gains_the_walls_work_and_nothing_else() {
    check_balance(Drive::Shaken, EntropyForm::PairwiseSplit, 1.0);
}

/// A lid sliding over the box: friction does work, which the fluid keeps as kinetic energy
/// and heat; with the paper's heating (II.12 as printed) the wall pairs return their kinetic
/// change as heat and do no net friction work.
#[test]
fn a_sliding_lid_s_friction_work_is_kinetic_energy_and_heat() {
    check_balance(Drive::Lid, EntropyForm::PairwiseSplit, 0.5);
    // The paper's form (II.12 as printed): the wall pairs return their kinetic change as
    // heat, so the friction does no net work; the walls' pressure still does (the
    // extrapolated wall pressure is not derived from an energy: 0.33 J here, more than the
    // 0.29 J of kinetic energy the lid drives), and `E - E0 - W` is the integration error:
    // under 1% of W, and second order in dt.
    let paper = |dt: Option<f64>| {
        let mut sim = water_box(20, Drive::Lid, EntropyForm::Paper, dt, None, false);
        let (err, w) = balance(&mut sim, 0.5);
        (err, w, sim.clock().dt)
    };
    let (err, w, dt) = paper(None);
    let (err1, ..) = paper(Some(dt));
    let (err2, ..) = paper(Some(0.5 * dt));
    eprintln!(
        "Lid Paper: max|W| {w:.4e} J; max|E - E0 - W| {err:.3e} (adaptive), {err1:.3e} (dt \
         {dt:.3e}), {err2:.3e} (dt/2): ratio {:.2}",
        err1 / err2
    );
    assert!(w > 0.1, "the walls did no work: {w}");
    assert!(err < 0.01 * w, "residual {err} against work {w}");
    assert!(err1 / err2 > 3.0, "not second order: {err1} -> {err2}");
}

fn temp_dir(name: &str) -> PathBuf {
    crate::common::scratch_dir(&format!("wallwork-{name}"))
}

/// A restart from a snapshot of the shaken box continues it bit for bit: the wall body's
/// membership and reference positions come back from the table (`body, x0, y0`), the walls'
/// work and last power from the snapshot's metadata.
#[test]
fn a_shaken_box_restarts_bit_for_bit() {
    let dir = temp_dir("restart");
    let form = EntropyForm::PairwiseSplit;
    let out = OutputConfig::new(&dir).every_steps(30);
    let mut full = water_box(20, Drive::Shaken, form, None, Some(out), false);
    full.run_steps(60).unwrap();
    full.finish().unwrap();
    let snap = dir.join("particles/step-000000000030.r0000.parquet");
    let mut fresh = water_box(20, Drive::Shaken, form, None, None, true);
    fresh.restart_from(&snap).unwrap();
    fresh.run_steps(30).unwrap();
    let state = |sim: &mut Simulation<D2>| {
        let world = sim.world_mut();
        let mut v: Vec<(u64, [f64; 5])> = world
            .query::<(&ParticleId, &Position<D2>, &Velocity<D2>, &Entropy)>()
            .iter(world)
            .map(|(id, r, u, s)| (id.0, [r.0.x, r.0.y, u.0.x, u.0.y, s.0]))
            .collect();
        v.sort_by_key(|p| p.0);
        v
    };
    let walls = fresh
        .world_mut()
        .query_filtered::<(), With<WallBody<D2>>>()
        .iter(fresh.world())
        .count();
    assert!(walls > 0, "the wall body came back");
    assert_eq!(state(&mut fresh), state(&mut full));
    assert_eq!(
        fresh.world().resource::<WallWork>().work,
        full.world().resource::<WallWork>().work
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// A closed square box of water turned about its centre at a steady `omega` (a
/// `SteadyRotation` wall body, no-slip, `nu = 0.05 m^2/s`): the walls spin the fluid up towards
/// solid-body rotation. The rotating walls' pressure and friction do all the work
/// (`E - E0 - W_walls` at the integration error), and the fluid's angular momentum about the
/// centre approaches `I omega`. Measured at t = 4 s (8 spin-up times `L^2 / (2 pi^2 nu)`):
/// `L / (I omega)` = 1.031 at 20 across, 1.017 at 40: the no-slip mirror `2 u_w - u~_w` of
/// Adami et al. (2012) is exact for a uniform wall velocity, but for a rotating wall `u~_w`
/// is the fluid's velocity at its kernel centroid, a smoothing length inside, so the mirror
/// leads the wall by `Omega x (r_w - r~)`, a first-order excess (VALIDATION.md); 5% asserted.
#[test]
fn a_rotating_box_spins_its_water_up_with_the_work_it_does() {
    use ecsph::systems::walls::motion::SteadyRotation;
    let (n, omega, mu) = (20, 1.0, 50.0);
    let dx = 1.0 / n as f64;
    let h = 1.3 * dx;
    let layers = wall_layers_for(&SmoothingKernel::new(KernelKind::WendlandC2, h), dx);
    let centre = DVec2::splat(0.5);
    let mut sim = Simulation::<D2>::builder()
        .name("rotating_box")
        .domain(Domain::bounded(DVec2::splat(-1.0), DVec2::splat(2.0)))
        .kernel(KernelKind::WendlandC2, h)
        .eos(WeaklyCompressible::linear(1000.0, 20.0).with_background_pressure(1.0e3))
        .dissipation(MonaghanClearyGingold::new(mu))
        .entropy(EntropyForm::PairwiseSplit)
        .walls(WallBoundary::default())
        .add_plugin(PrescribedMotion::<D2>::new(
            0,
            SteadyRotation::<D2> {
                omega,
                centre,
                axis: DVec3::Z,
            },
        ))
        .build()
        .unwrap();
    let (lo, hi) = (DVec2::ZERO, DVec2::ONE);
    sim.spawn_fluid(&fluid_block::<D2>(lo, hi, dx), dx, |_| DVec2::ZERO);
    sim.spawn_wall_body(&wall_layers::<D2>(lo, hi, dx, layers, CLOSED), dx, 0);
    sim.calibrate_masses(1000.0).unwrap();
    sim.initialize().unwrap();
    let (err, w) = balance(&mut sim, 4.0);
    let world = sim.world_mut();
    let (mut l, mut inertia) = (0.0, 0.0);
    for (m, r, u) in world
        .query_filtered::<(&Mass, &Position<D2>, &Velocity<D2>), With<Fluid>>()
        .iter(world)
    {
        let rho = r.0 - centre;
        l += m.0 * (rho.x * u.0.y - rho.y * u.0.x);
        inertia += m.0 * rho.length_squared();
    }
    let spun = l / (inertia * omega);
    eprintln!(
        "rotating box: max|W| {w:.4e} J, max|E - E0 - W| {err:.3e}, L / (I omega) = {spun:.4}"
    );
    assert!(w > 1.0, "{w}");
    assert!(err < 0.01 * w, "residual {err} against work {w}");
    assert!((spun - 1.0).abs() < 0.05, "L / (I omega) = {spun}");
}

/// Wall particles of a body that no `PrescribedMotion` moves are refused before the first
/// step, naming the particle and the body.
#[test]
fn a_wall_body_without_its_motion_is_refused() {
    let dx = 0.1;
    let mut sim = Simulation::<D2>::builder()
        .domain(Domain::bounded(DVec2::splat(-1.0), DVec2::splat(2.0)))
        .kernel(KernelKind::WendlandC2, 1.3 * dx)
        .eos(WeaklyCompressible::linear(1000.0, 20.0))
        .walls(WallBoundary::default())
        .add_plugin(PrescribedMotion::<D2>::new(
            0,
            HarmonicTranslation::<D2> {
                amplitude: DVec2::new(0.01, 0.0),
                omega: 1.0,
            },
        ))
        .build()
        .unwrap();
    let (lo, hi) = (DVec2::ZERO, DVec2::ONE);
    sim.spawn_fluid(&fluid_block::<D2>(lo, hi, dx), dx, |_| DVec2::ZERO);
    sim.spawn_wall_body(&wall_layers::<D2>(lo, hi, dx, 2, CLOSED), dx, 3);
    let err = sim.initialize().unwrap_err();
    assert!(
        matches!(
            err,
            SphError::InvalidParticle {
                quantity: "wall body",
                value: 3.0,
                ..
            }
        ),
        "{err}"
    );
}
