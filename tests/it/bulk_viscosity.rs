//! The paper's central claim (II.42): the MCG term carries a bulk viscosity
//! `kappa = mu (1 + 2/n)`, i.e. `kappa/mu = 2` in 2D and `5/3` in 3D; Morris carries
//! `kappa/mu = 2/n - 1` (0 and -1/3); the general form `lambda/mu + 2/n`. Measured at coarse
//! resolution by both methods of `ecsph::validation::bulk_viscosity`, averaged over the wave
//! directions that cancel the lattice anisotropy.
//!
//! Tolerances: 3% for MCG and 0.05 absolute for Morris (the targets of the validation plan).
//! The remaining error is the resolution error of the wave (about -0.05 (k h)^2 relative)
//! plus the lattice anisotropy of higher degree; measured: -0.7% (2D static), -1.1% (3D
//! static), -0.2% (2D dynamic), -0.6% (3D dynamic).

use ecsph::prelude::*;
use ecsph::validation::bulk_viscosity::*;

const MU: f64 = 2e-3;

fn setup(n: usize, h_over_dx: f64, model: PaperDissipation) -> WaveSetup {
    WaveSetup {
        n,
        h_over_dx,
        kernel: KernelKind::WendlandC2,
        model,
        mu: MU,
        fourth_moment: false,
    }
}

fn check(measured: f64, expected: f64, what: &str) {
    let ok = if expected.abs() > 0.5 {
        (measured / expected - 1.0).abs() < 0.03
    } else {
        (measured - expected).abs() < 0.05
    };
    eprintln!("{what}: kappa/mu = {measured:.4} (theory {expected:.4})");
    assert!(ok, "{what}: kappa/mu = {measured:.4}, theory {expected:.4}");
}

#[test]
fn static_2d_every_model() {
    for model in paper_models(MU) {
        let (al, at) = static_coefficients::<D2>(&setup(30, 1.5, model));
        check(
            kappa_over_mu::<D2>(al, at),
            expected_kappa_over_mu::<D2>(model, MU),
            &format!("static 2D {model:?}"),
        );
    }
}

#[test]
fn static_3d_mcg_and_morris() {
    for model in [
        PaperDissipation::MonaghanClearyGingold,
        PaperDissipation::Morris,
    ] {
        let (al, at) = static_coefficients::<D3>(&setup(32, 1.5, model));
        check(
            kappa_over_mu::<D3>(al, at),
            expected_kappa_over_mu::<D3>(model, MU),
            &format!("static 3D {model:?}"),
        );
    }
}

/// Along a lattice axis alone the MCG value is far off (+25% in 2D at h/dx = 1.5: the lattice quadrature of the operator):
/// the anisotropy is real, and the direction average above is what removes it.
#[test]
fn single_direction_shows_the_lattice_anisotropy() {
    let s = setup(30, 1.5, PaperDissipation::MonaghanClearyGingold);
    let al = static_coefficient::<D2>(&s, [1, 0, 0], Polarization::Longitudinal);
    let at = static_coefficient::<D2>(&s, [1, 0, 0], Polarization::Transverse);
    let along_x = kappa_over_mu::<D2>(al, at);
    let al = static_coefficient::<D2>(&s, [1, 1, 0], Polarization::Longitudinal);
    let at = static_coefficient::<D2>(&s, [1, 1, 0], Polarization::Transverse);
    let diagonal = kappa_over_mu::<D2>(al, at);
    eprintln!("MCG 2D h/dx 1.5: kappa/mu {along_x:.3} along x, {diagonal:.3} along the diagonal");
    assert!(along_x > 2.3 && diagonal < 1.7, "{along_x} {diagonal}");
}

#[test]
fn dynamic_2d_mcg_and_morris() {
    for model in [
        PaperDissipation::MonaghanClearyGingold,
        PaperDissipation::Morris,
    ] {
        let d = DynamicSetup {
            wave: setup(30, 1.5, model),
            c0: 5.0,
            amplitude: 5e-3,
            decay_times: 0.3,
        };
        let (al, at) = dynamic_coefficients::<D2>(&d).unwrap();
        check(
            kappa_over_mu::<D2>(al, at),
            expected_kappa_over_mu::<D2>(model, MU),
            &format!("dynamic 2D {model:?}"),
        );
    }
}

#[test]
fn dynamic_3d_mcg_and_morris() {
    let d = DynamicSetup {
        wave: setup(24, 1.3, PaperDissipation::MonaghanClearyGingold),
        c0: 2.0,
        amplitude: 2e-3,
        decay_times: 0.3,
    };
    let (al, at) = dynamic_coefficients::<D3>(&d).unwrap();
    check(kappa_over_mu::<D3>(al, at), 5.0 / 3.0, "dynamic 3D MCG");
    // Morris's discrete operator is isotropic (a_L = a_T on any lattice), so one direction
    // measures it.
    let d = DynamicSetup {
        wave: setup(24, 1.3, PaperDissipation::Morris),
        ..d
    };
    let l = dynamic_coefficient::<D3>(&d, [1, 0, 0], Polarization::Longitudinal).unwrap();
    let t = dynamic_coefficient::<D3>(&d, [1, 0, 0], Polarization::Transverse).unwrap();
    check(
        kappa_over_mu::<D3>(l.coefficient, t.coefficient),
        -1.0 / 3.0,
        "dynamic 3D Morris",
    );
}

/// MCG's shear viscosity along a lattice axis does not converge to `mu` at fixed h/dx: it
/// converges to the lattice quadrature of the fourth moment of `F` (`lattice_shear_factor`,
/// 0.800 at h/dx 1.3, 0.959 at 2 for Wendland C2 in 2D): the extrapolation in n (error ~
/// n^-2) from 40 and 80 per side lands on it to 1e-3, far from 1. On the hexagonal lattice,
/// whose fourth moments are isotropic, the same operator is within 1.5% of `mu` at n = 80
/// (the resolution and kernel-sum errors; measured 0.9906 and 0.9959).
#[test]
fn axis_shear_viscosity_is_the_lattice_fourth_moment() {
    for (h_over_dx, hex_floor) in [(1.3, 0.985), (2.0, 0.985)] {
        let at = |n| {
            static_coefficient::<D2>(
                &setup(n, h_over_dx, PaperDissipation::MonaghanClearyGingold),
                [1, 0, 0],
                Polarization::Transverse,
            ) / MU
        };
        let (a40, a80) = (at(40), at(80));
        let extrapolated = (4.0 * a80 - a40) / 3.0;
        let factor = lattice_shear_factor::<D2>(KernelKind::WendlandC2, h_over_dx);
        let hex = static_coefficient_on::<D2>(
            &setup(80, h_over_dx, PaperDissipation::MonaghanClearyGingold),
            Arrangement::Hexagonal,
            [1, 0, 0],
            Polarization::Transverse,
        ) / MU;
        eprintln!(
            "h/dx {h_over_dx}: axis {a40:.4} (n 40), {a80:.4} (80), extrapolated {extrapolated:.4}; lattice factor {factor:.4}; hexagonal {hex:.4}"
        );
        assert!(
            (extrapolated - factor).abs() < 1e-3,
            "{extrapolated} vs {factor}"
        );
        assert!(factor < 0.97, "the square lattice's factor {factor}");
        assert!(hex > hex_floor && hex < 1.005, "hexagonal {hex}");
    }
}

/// A user's periodic shear check along a lattice axis, decaying in a simulation (h/dx = 1.3,
/// the worst lattice quadrature): the literal MCG carries the lattice's 0.80 of `mu`, the
/// fourth-moment-corrected pairs carry `mu` up to the resolution error, which at n = 24 is
/// `~0.1 (k h)^2 ~ 0.01` (static: 0.996 at n = 32): the correction's system runs before the
/// pair system in the schedule, every step.
#[test]
fn the_corrected_shear_wave_decays_at_the_viscosity_set() {
    let measure = |fourth_moment| {
        let d = DynamicSetup {
            wave: WaveSetup {
                fourth_moment,
                ..setup(24, 1.3, PaperDissipation::MonaghanClearyGingold)
            },
            c0: 2.0,
            amplitude: 2e-3,
            decay_times: 0.3,
        };
        dynamic_coefficient::<D2>(&d, [1, 0, 0], Polarization::Transverse)
            .unwrap()
            .coefficient
            / MU
    };
    let (literal, corrected) = (measure(false), measure(true));
    eprintln!("shear wave along x, h/dx 1.3, n 24: literal {literal:.4}, corrected {corrected:.4}");
    assert!((literal - 0.80).abs() < 0.01, "{literal}");
    assert!((corrected - 1.0).abs() < 0.01, "{corrected}");
}
