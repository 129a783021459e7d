//! The systems: one file per equation of the model, each a plain bevy system whose
//! parameters declare exactly the data it reads and writes.
//!
//! | set ([`SphSystems`](crate::schedule::SphSystems)) | system | paper |
//! |---|---|---|
//! | `Drift` | [`integrate::kick_drift`], [`walls::adami2012::move_walls`] | first half kick, drift, velocity/entropy prediction |
//! | `Neighbours` | [`neighbours::find_neighbours`] | cell list, CSR pairs |
//! | `Density` | [`density::summation_density`], or [`density::molteni_colagrossi2009`] (opt-in, with its predictor in `Drift`) | II.13, II.16; d/dt of II.13 |
//! | `Eos` | [`eos::equation_of_state`] | II.3, II.4 |
//! | `Walls` | [`walls::adami2012::extrapolate_walls`] (scenes with walls) | Adami et al. 2012 |
//! | `Pressure` | [`pressure::pressure_force`] | II.19 |
//! | `Dissipation` | [`dissipation`] | II.43, II.46, III.55 |
//! | `BodyForces` | [`body_force::body_force`] | `m_i f_i` of II.19 |
//! | `Entropy` | [`entropy::entropy_rate`] | II.12 |
//! | `Kick` | [`integrate::kick`] | closing half kick |
//! | `Shifting` | [`shifting::shift_particles`] (opt-in) | particle shifting |
//! | `Timestep` | [`timestep::time_step`] | CFL, viscous and force limits |
//! | `Diagnostics` | [`diagnostics::diagnostics`] | II.7, A.7, momenta |
//! | `Output` | [`output::write_output`] | Parquet tables |

pub mod body_force;
pub mod density;
pub mod diagnostics;
pub mod dissipation;
pub mod entropy;
pub mod eos;
pub mod integrate;
pub mod neighbours;
pub mod output;
pub mod pressure;
pub mod shifting;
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
