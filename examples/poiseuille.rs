//! Plane Poiseuille flow from rest between no-slip walls (Adami et al. 2012 wall condition),
//! with the parameters of Morris, Fox & Zhu (1997), against the series solution at several
//! times and resolutions (see `ecsph::validation::channel`).
//!
//! Writes the finest run's `particles/` and `diagnostics/` tables, `profiles.parquet`
//! (SPH and series velocity by height and time) and `profiles.png` into `--out`
//! (default `out/poiseuille`).
//!
//! ```text
//! cargo run --release --features studies --example poiseuille -- --ny 10,20,40
//! ```

mod common;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    common::init_logging();
    common::channel::run(ecsph::validation::channel::ChannelFlow::Poiseuille)
}
