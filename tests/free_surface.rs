//! Free surfaces: Monaghan's elliptical drop with each density treatment.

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
    assert!(err > 0.05, "plain summation is expected to fail at a free surface: {err}");
}
