//! The systems: one folder per model family, one file per method, each system a plain bevy
//! system whose parameters declare exactly the data it reads and writes. Each family also
//! holds its plugin ([`crate::plugin::SphPlugin`]), which adds its systems to their sets.
//!
//! | set ([`SphSystems`](crate::schedule::SphSystems)) | system | plugin | paper |
//! |---|---|---|---|
//! | `Drift` | [`integrate::kick_drift`]; [`walls::adami2012::move_walls`], [`density::molteni_colagrossi2009::continuity_predict`] | [`core::Core`]; walls, continuity | first half kick, drift, velocity/entropy prediction |
//! | `Kinematics` | [`walls::motion::prescribe_wall_motion`] | [`walls::motion::PrescribedMotion`] | rigid wall motion, `a_w` of Adami et al. 2012 eq. 27 |
//! | `Exchange` | [`decomposition::exchange`] (and the halo refreshes between the sets, [`decomposition::HaloRefresh`]) | [`decomposition::DomainDecomposition`] | distributed runs: migration and halo |
//! | `Neighbours` | [`find_neighbours`](crate::neighbours::find_neighbours) | [`core::Core`] (each pair once: [`HalfPairLoops`](crate::neighbours::HalfPairLoops); a Verlet skin: [`NeighbourSkin`](crate::neighbours::NeighbourSkin)) | cell list, CSR pairs |
//! | `Density` | [`density::summation_density`] or [`density::molteni_colagrossi2009::continuity_density`] | [`density::SummationDensity`] (default), [`density::molteni_colagrossi2009::ContinuityDensity`] | II.13, II.16; d/dt of II.13 |
//! | `Eos` | [`eos::equation_of_state`] | [`eos::EosPlugin`] | II.3, II.4 |
//! | `Walls` | [`walls::adami2012::extrapolate_walls`], [`walls::work::wall_pressure_power`] | [`WallBoundary`](crate::systems::walls::WallBoundary) | Adami et al. 2012; the walls' work |
//! | `Pressure` | [`pressure::clear_forces`], [`pressure::pressure_force`] (or [`pressure::corrected_pressure_force`]); [`shifting::transport_velocity`] or [`shifting::consistent_shift_velocity`] | [`core::Core`], [`pressure::PressureForce`] (or [`pressure::BonetLok1999`]); [`shifting::TransportVelocity`] or [`shifting::ConsistentShifting`] | II.19 (Bonet & Lok 1999); Adami et al. 2013 extra stress; Sun et al. 2019 convective terms |
//! | `Dissipation` | [`dissipation::dissipation`] | [`dissipation::DissipationPlugin`] | II.43, II.46, III.55 |
//! | `BodyForces` | [`body_force::body_force`] and user forces | [`BodyForce`](crate::systems::body_force::BodyForce) | `m_i f_i` of II.19 |
//! | `Entropy` | [`entropy::entropy_rate`] | [`EntropyForm`](crate::systems::entropy::EntropyForm) | II.12 |
//! | `Kick` | [`integrate::kick`]; [`walls::work::accumulate_wall_work`] | [`core::Core`]; walls | closing half kick |
//! | `Shifting` | [`shifting::shift_particles`] (or [`shifting::transport_shift`]) | [`shifting::ParticleShifting`] (or [`shifting::TransportVelocity`], [`shifting::ConsistentShifting`]) | Lind et al. 2012 (Adami et al. 2013, Sun et al. 2019) |
//! | `Timestep` | [`timestep::time_step`] | [`core::Core`] | CFL, viscous and force limits |
//! | `Diagnostics` | [`diagnostics::diagnostics`], [`checks::energy_check`] | [`core::Core`], [`checks::StabilityChecks`] | II.7, A.2, momenta |
//! | `Output` | [`write_output`](crate::output::write_output) | [`OutputConfig`](crate::output::OutputConfig) | Parquet tables |

pub mod body_force;
pub mod checks;
pub mod core;
pub mod decomposition;
pub mod density;
pub mod diagnostics;
pub mod dissipation;
pub mod entropy;
pub mod eos;
pub mod integrate;
pub mod pressure;
pub mod shifting;
pub mod stop;
pub mod timestep;
pub mod walls;

/// Writes `value` at slot `dense` of `out` (resized to `n`) for every item: how a pair system
/// gathers a component into the cell-ordered arrays of this step's
/// [`NeighbourList`](crate::neighbours::NeighbourList).
#[inline]
pub fn gather<T: Copy + Default>(
    out: &mut Vec<T>,
    n: usize,
    items: impl Iterator<Item = (u32, T)>,
) {
    out.clear();
    out.resize(n, T::default());
    for (dense, value) in items {
        out[dense as usize] = value;
    }
}
