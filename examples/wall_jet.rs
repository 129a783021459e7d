//! A jet hitting the top of a wall (`ecsph::validation::wall_jet`): fluid particles inside
//! walls, counted.
//!
//! Each configuration runs twice: with the default `WallPenetration::Error` (a particle
//! inside a wall stops the run, the error naming it) and with `WallPenetration::PushOut`
//! (put back on the surface, counted), and prints the particles found inside walls over the
//! run and the deepest of them.
//!
//! ```text
//! cargo run --release --features studies --example wall_jet
//! cargo run --release --features studies --example wall_jet -- --dx 0.02 0.01 0.005 --c0-factor 10 5
//! ```

use clap::Parser;
use ecsph::prelude::*;
use ecsph::validation::wall_jet::WallJet;

#[derive(Parser, Debug)]
struct Args {
    /// Jet speed U (m/s), downwards.
    #[arg(long, num_args = 1.., default_value = "2")]
    speed: Vec<f64>,
    /// Sound speed over the largest speed expected, U + sqrt(2 g h_j).
    #[arg(long, num_args = 1.., default_value = "10")]
    c0_factor: Vec<f64>,
    /// Particle spacings (m).
    #[arg(long, num_args = 1.., default_value = "0.02 0.01 0.005", value_delimiter = ' ')]
    dx: Vec<f64>,
    /// Simulated time (s).
    #[arg(long, default_value_t = 0.25)]
    t_end: f64,
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args = Args::parse();
    let mut results = Vec::new();
    for &dx in &args.dx {
        for &speed in &args.speed {
            for &c0_factor in &args.c0_factor {
                for (name, penetration) in [
                    ("error", WallPenetration::Error),
                    ("push_out", WallPenetration::PushOut),
                ] {
                    let scene = WallJet {
                        speed,
                        c0_factor,
                        dx,
                        penetration,
                    };
                    let mut sim = scene.build()?;
                    let outcome = sim.run_until(args.t_end);
                    let stopped = match outcome {
                        Ok(()) => None,
                        Err(e @ SphError::WallPenetration { .. }) => Some(e.to_string()),
                        Err(e) => return Err(e.into()),
                    };
                    let column = |name| {
                        let k = sim.diagnostics_column_index(name).expect("a walls column");
                        let log = sim.diagnostics_log().iter();
                        log.map(move |d| d.columns[k]).collect::<Vec<f64>>()
                    };
                    let inside: u64 = column("inside_walls").iter().map(|&c| c as u64).sum();
                    let corrected: u64 = column("wall_corrections").iter().map(|&c| c as u64).sum();
                    let max_inside = column("inside_walls")
                        .iter()
                        .fold(0.0, |a: f64, &b| a.max(b))
                        as u64;
                    let deepest = column("wall_depth_max")
                        .iter()
                        .fold(0.0, |a: f64, &b| a.max(b));
                    let steps = sim.clock().step;
                    let left_inside = scene.inside_plate(&mut sim);
                    println!(
                        "dx = {dx} m, U = {speed} m/s, c0 = {:.1} m/s, {name}: {steps} steps, \
                         {inside} found inside walls (at most {max_inside} in one step, deepest \
                         {:.2e} dx), {corrected} pushed out, {left_inside} inside at the end{}",
                        scene.c0(),
                        deepest / dx,
                        stopped
                            .as_ref()
                            .map_or(String::new(), |e| format!("; stopped: {e}"))
                    );
                    results.push(format!(
                        "RESULT case=wall_jet dx={dx} speed={speed} c0_factor={c0_factor} \
                         policy={name} steps={steps} t={:.4} inside={inside} max_inside={max_inside} \
                         depth_max_over_dx={:.3e} corrected={corrected} left_inside={left_inside} \
                         stopped={}",
                        sim.clock().time,
                        deepest / dx,
                        stopped.is_some()
                    ));
                }
            }
        }
    }
    for r in results {
        println!("{r}");
    }
    Ok(())
}
