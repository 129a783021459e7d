//! Free surfaces: Monaghan's elliptical drop with each density treatment.

use ecsph::prelude::{PaperDissipation, SceneBuild};
use ecsph::validation::elliptical_drop::{DropDensity, EllipticalDrop, exact_axes};

/// `(worst semi-major-axis error, |E - E0| / E_k0)` over the run to `t_end`.
fn drop_errors(density: DropDensity, n_radius: usize, t_end: f64) -> (f64, f64) {
    let scene = EllipticalDrop {
        n_radius,
        density,
        ..Default::default()
    };
    let mut sim = scene.build(None).unwrap();
    let (_, my0) = EllipticalDrop::moments(&mut sim);
    let (e0, ek0) = (sim.diagnostics().total, sim.diagnostics().kinetic);
    let (mut worst, mut energy) = (0.0f64, 0.0f64);
    for k in 1..=4 {
        let t = t_end * k as f64 / 4.0;
        sim.run_until(t).unwrap();
        let (_, my) = EllipticalDrop::moments(&mut sim);
        worst = worst.max((my / my0 * exact_axes(scene.a0, t).0 - 1.0).abs());
        energy = energy.max((sim.diagnostics().total - e0).abs() / ek0);
    }
    (worst, energy)
}

/// The drop to t = 0.0076 (semi-major axis 1.94 R) at 20 particles per radius. The
/// continuity form (the time derivative of II.13) keeps rho0 at the surface: the semi-axis
/// follows the analytic one within 1% (measured 0.73%) and the energy budget closes like the
/// summation's (measured 2e-7 of E_k0; bound 1e-5, the KDK error at this dt). Plain
/// summation with equal masses feels the surface's density deficit as a tension and the drop
/// overshoots (measured 10.8%): the failure the free-surface options exist for.
#[test]
fn elliptical_drop_follows_the_analytic_axes_with_the_continuity_form() {
    let (err, energy) = drop_errors(DropDensity::Continuity(0.0), 20, 0.0076);
    eprintln!("continuity: semi-axis {err:.3e}, energy {energy:.3e}");
    assert!(err < 0.01, "{err}");
    assert!(energy < 1e-5, "{energy}");
    // Density diffusion costs a little energy (it is a dissipation) but not accuracy.
    let (err, energy) = drop_errors(DropDensity::Continuity(0.1), 20, 0.0076);
    eprintln!("continuity, delta 0.1: semi-axis {err:.3e}, energy {energy:.3e}");
    assert!(err < 0.015, "{err}");
    assert!(energy > 1e-5 && energy < 1e-2, "{energy}");
    let (err, _) = drop_errors(DropDensity::Summation, 20, 0.0076);
    eprintln!("plain summation: semi-axis {err:.3e}");
    assert!(
        err > 0.05,
        "plain summation is expected to fail at a free surface: {err}"
    );
}

/// The viscous standing wave's amplitude decays at `2 nu_eff k^2`; linear theory gives
/// `nu_eff = nu`. With the continuity form (h/dx = 2), MCG reads 1.077, 0.938, 0.913 at 20,
/// 40, 80 particles per wavelength and Morris 0.725, 0.514, 0.457 (VALIDATION.md, fitted over
/// 4 periods; this test's 3 periods read 1.12 and 0.77 at 20). The bound for MCG at 20 is its
/// resolution error there, estimated by its change from 20 to 80 (0.16), plus the ~4% the
/// leading-order theory itself leaves out: 20%. Morris falls clearly below both it and 1:
/// its free-surface error grows with resolution.
#[test]
fn standing_wave_decay_mcg_is_right_at_a_free_surface_morris_is_not() {
    use ecsph::validation::standing_wave::{StandingWave, fit_rate};
    let ratio = |model| {
        let scene = StandingWave {
            n_wavelength: 20,
            model,
            density: DropDensity::Continuity(0.1),
            ..Default::default()
        };
        let mut sim = scene.build(None).unwrap();
        let period = 2.0 * std::f64::consts::PI / scene.omega();
        // Maxima of |amplitude| about every half period, refined on 32 samples per period.
        let mut samples = vec![(0.0, 1.0)];
        for s in 1..=96 {
            let t = period * s as f64 / 32.0;
            sim.run_until(t).unwrap();
            samples.push((t, scene.mode_amplitude(&mut sim).abs()));
        }
        let peaks: Vec<(f64, f64)> = std::iter::once(samples[0])
            .chain(
                samples
                    .windows(3)
                    .filter(|w| w[1].1 > w[0].1 && w[1].1 >= w[2].1)
                    .map(|w| w[1]),
            )
            .collect();
        assert!(peaks.len() >= 5, "{peaks:?}");
        -2.0 * fit_rate(&peaks) / scene.energy_decay()
    };
    let mcg = ratio(PaperDissipation::MonaghanClearyGingold);
    let morris = ratio(PaperDissipation::Morris);
    eprintln!("nu_eff / nu at 20 per wavelength: MCG {mcg:.3}, Morris {morris:.3}");
    assert!((mcg - 1.0).abs() < 0.2, "MCG {mcg}");
    assert!(
        morris < 0.85 && morris < mcg - 0.2,
        "Morris {morris} vs MCG {mcg}"
    );
}

/// The dam break has no physical length scale (artificial viscosity `alpha h c0`): in
/// `T = t sqrt(2 g / a)` the surge front is the same for every column size, to round-off.
/// The front lies between Martin & Moyce's experiment (slowed by friction and the gate) and
/// Ritter's inviscid shallow-water front `1 + 2T`, an upper bound for a dry bed.
#[test]
fn dam_break_is_self_similar_and_between_experiment_and_ritter() {
    use ecsph::validation::dam_break::{DamBreak, MARTIN_MOYCE_1952};
    let fronts = |a: f64| {
        let scene = DamBreak {
            a,
            n: 12,
            ..Default::default()
        };
        let mut sim = scene.build(None).unwrap();
        let n0 = sim.particle_count();
        let out: Vec<f64> = [0.832, 1.219, 1.997, 2.547]
            .iter()
            .map(|&big_t| {
                sim.run_until(scene.time_of(big_t)).unwrap();
                scene.front(&mut sim).unwrap()
            })
            .collect();
        assert_eq!(sim.particle_count(), n0);
        out
    };
    let (large, small) = (fronts(1.0), fronts(0.05715));
    eprintln!("front/a at Martin & Moyce's times: a = 1 {large:?}, a = 0.05715 {small:?}");
    for ((l, s), (big_t, z)) in large.iter().zip(&small).zip(MARTIN_MOYCE_1952) {
        assert!((l - s).abs() < 1e-6, "not self-similar: {l} vs {s}");
        assert!(
            *l > z && *l < 1.0 + 2.0 * big_t,
            "T = {big_t}: {l} outside ({z}, {})",
            1.0 + 2.0 * big_t
        );
    }
}

/// The wall-impact dam break (the tank of Buchner 2002 and Lobovsky et al. 2014, `H / dx =
/// 14`): in `T = t sqrt(g / H)` and `p / (rho g H)` the probes read the same for two column
/// heights to round-off (no physical length scale); the water reaches the lowest sensor (3 mm of
/// H = 0.3 m) when Lobovsky et al. measured it, T = 2.43, within 0.1 (three spacings of travel
/// at the front's speed, ~2 sqrt(g H); measured 2.47 here, 2.44 at H / dx = 20); it reaches the
/// higher probes later, as the water climbs the wall; and every probe then stays loaded.
#[test]
fn wall_impact_reaches_lobovskys_sensor_on_time_and_is_self_similar() {
    use ecsph::validation::dam_break::DamBreak;
    let run = |h: f64| {
        let scene = DamBreak::wall_impact(h, 14);
        let mut sim = scene.build(None).unwrap();
        let unit = scene.time_of(1.0);
        let mut trace: Vec<(f64, Vec<f64>)> = vec![];
        while sim.clock().time < scene.time_of(4.0) {
            sim.step().unwrap();
            trace.push((sim.clock().time / unit, scene.pressures(&mut sim).unwrap()));
        }
        (scene.probes.clone(), trace)
    };
    let (probes, a) = run(0.3);
    let (_, b) = run(0.6);
    assert_eq!(a.len(), b.len(), "step counts differ");
    for ((ta, pa), (tb, pb)) in a.iter().zip(&b) {
        assert!((ta - tb).abs() < 1e-9, "T {ta} vs {tb}");
        for (x, y) in pa.iter().zip(pb) {
            assert!(
                (x - y).abs() < 1e-6 * (1.0 + x.abs()),
                "p {x} vs {y} at T {ta}"
            );
        }
    }
    let arrival: Vec<f64> = (0..probes.len())
        .map(|k| a.iter().find(|s| s.1[k] > 0.1).map_or(f64::NAN, |s| s.0))
        .collect();
    eprintln!("arrival at {probes:?} H: {arrival:?}");
    assert!(
        (arrival[0] - 2.43).abs() < 0.1,
        "first arrival {}",
        arrival[0]
    );
    for w in arrival.windows(2) {
        assert!(
            w[1] >= w[0],
            "the water reached a higher probe first: {arrival:?}"
        );
    }
    for (k, y) in probes.iter().enumerate() {
        let late: Vec<f64> = a.iter().filter(|s| s.0 > 3.0).map(|s| s.1[k]).collect();
        let mean = late.iter().sum::<f64>() / late.len() as f64;
        assert!(mean > 0.1, "probe {y} H unloaded after the impact: {mean}");
    }
}

/// A hydrostatic tank stays at rest with Antuono et al.'s (2010) renormalised diffusion: the
/// pressure next to the bottom within `g H / c0^2` (1%, the size of the first compressibility
/// correction; measured 0.58% at 10 particles over the depth, 0.22% at 20), no particle in a
/// wall. Molteni & Colagrossi's (2009) term drives the same tank away from equilibrium (the
/// bottom pressure falls by 12% in 3 s; VALIDATION.md).
#[test]
fn hydrostatic_tank_stays_at_rest_with_the_renormalised_diffusion() {
    use ecsph::validation::hydrostatic::{Diffusion, HydrostaticTank};
    let run = |diffusion| {
        let scene = HydrostaticTank {
            n: 10,
            diffusion,
            ..Default::default()
        };
        let mut sim = scene.build(None).unwrap();
        let mut late_speed: f64 = 0.0;
        let mut in_walls = 0;
        for k in 1..=6 {
            sim.run_until(0.5 * k as f64).unwrap();
            let s = scene.state(&mut sim);
            if s.time > 1.0 {
                late_speed = late_speed.max(s.max_speed);
            }
            in_walls = in_walls.max(s.in_walls);
        }
        let s = scene.state(&mut sim);
        let mach2 = scene.g * scene.depth / (scene.c0() * scene.c0());
        (s.bottom_pressure_bias, late_speed, in_walls, mach2)
    };
    let (bias, speed, in_walls, mach2) = run(Diffusion::Antuono2010);
    let (mc_bias, ..) = run(Diffusion::MolteniColagrossi2009);
    eprintln!(
        "bottom pressure bias: Antuono {bias:.3e}, Molteni-Colagrossi {mc_bias:.3e}; max speed after 1 s {speed:.3e} sqrt(gH); {in_walls} in walls"
    );
    assert!(bias.abs() < mach2, "bias {bias} vs g H / c0^2 = {mach2}");
    // README.md: below 1e-3 sqrt(gH) at 20 particles over the depth; the spurious speed
    // falls at first order in dx (7.98e-4 at 20 against 1.47e-3 at 10 here), so 2e-3 at 10.
    assert!(speed < 2e-3, "spurious speed {speed} sqrt(gH)");
    assert_eq!(in_walls, 0);
    assert!(mc_bias < -5.0 * mach2, "Molteni-Colagrossi bias {mc_bias}");
}
