#![doc = include_str!("../README.md")]

pub mod components;
pub mod dim;
pub mod eos;
pub mod error;
pub mod kernel;
pub mod neighbours;
pub mod output;
pub mod plain;
pub mod resources;
pub mod scene;
pub mod schedule;
pub mod testing;
pub mod validation;

#[path = "../systems/mod.rs"]
pub mod systems;

/// Everything a scene or a user system usually needs.
pub mod prelude {
    pub use crate::components::*;
    pub use crate::dim::{D2, D3, Dim, Vector};
    pub use crate::eos::{
        Eos, EquationOfState, IdealGas, Mechanical, ThermoState, WeaklyCompressible,
    };
    pub use crate::error::{SphError, SphResult};
    pub use crate::kernel::{Kernel, KernelEval, KernelKind, SmoothingKernel};
    pub use crate::neighbours::NeighbourList;
    pub use crate::output::{Codec, Every, OnExisting, OutputConfig, ParticleColumns, RunMetadata};
    pub use crate::resources::*;
    pub use crate::schedule::{Simulation, SimulationBuilder, SphStep, SphSystems};
    pub use crate::systems::body_force::body_force;
    pub use crate::systems::density::summation_density;
    pub use crate::systems::diagnostics::diagnostics;
    pub use crate::systems::dissipation::espanol_revenga2003::newtonian_dissipation;
    pub use crate::systems::dissipation::monaghan_cleary_gingold::mcg_dissipation;
    pub use crate::systems::dissipation::morris1997::morris_dissipation;
    pub use crate::systems::entropy::entropy_rate;
    pub use crate::systems::eos::{EosSummary, equation_of_state};
    pub use crate::systems::integrate::{kick, kick_drift};
    pub use crate::systems::neighbours::find_neighbours;
    pub use crate::systems::output::write_output;
    pub use crate::systems::pressure::pressure_force;
    pub use crate::systems::timestep::time_step;
    pub use glam::{DVec2, DVec3};
}
