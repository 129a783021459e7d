//! The cross-system tests, in one binary (one link instead of one per file): conservation
//! (momenta, energy order), composition (user systems beside built-ins, replace, remove, user
//! plugins, the scheme), schedule and thread independence, Parquet and VTK output (tables,
//! restart bit for bit, SIGKILL, schema versions), bulk viscosity, Taylor-Green, stability and
//! bad input, property tests over random particle sets, walls (channel flows, free-slip,
//! restart with walls) and free surfaces (drop, standing wave, dam break, hydrostatic tank).
//!
//! `cargo test --release --test it <filter>` runs a part, e.g. `parquet::` or `walls::`.

mod common;

mod bulk_viscosity;
mod composition;
mod conservation;
mod distributed;
mod free_surface;
mod hostile;
mod parquet;
mod properties;
mod schedule;
mod stability;
mod taylor_green;
mod wall_energy;
mod walls;
