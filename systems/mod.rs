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

/// Particles per parallel chunk of [`for_each_particle!`](crate::for_each_particle): large
/// enough to amortise rayon's task, small enough to balance 16 threads on 10^5 particles.
pub const PARTICLE_CHUNK: usize = 2048;

/// Runs a body once for every particle of a query, in parallel chunks of [`PARTICLE_CHUNK`]
/// over bevy's table slices: the scatter beside [`gather`], and the loop of every
/// per-particle system.
///
/// `for_each_particle!(query, |a, mut b, _| body)` names the query's columns in order: `a` is
/// bound to `&A` of a `&A` column, `mut b` to `&mut B` of a `&mut B` column, `_` skips one.
/// Each particle is on its own, so any split of the chunks, on any number of threads, gives
/// the same bits. A query that is not dense (a sparse-set component) runs the same body
/// serially. The columns are components (`&T`, `&mut T`); the filter is free.
///
/// ```
/// use ecsph::bevy_ecs::system::RunSystemOnce;
/// use ecsph::prelude::*;
///
/// /// `F_i += m_i g` (N) with `g = (0, -9.81)` m/s^2, `m_i` in kg.
/// fn gravity(mut particles: Query<(&Mass, &mut Force<D2>), With<Fluid>>) {
///     let g = DVec2::new(0.0, -9.81);
///     ecsph::for_each_particle!(particles, |m, mut f| f.0 += g * m.0);
/// }
///
/// let mut world = World::new();
/// world.spawn((Fluid, Mass(2.0), Force::<D2>(DVec2::ZERO)));
/// world.run_system_once(gravity).unwrap();
/// let f = world.query::<&Force<D2>>().single(&world).unwrap().0;
/// assert_eq!(f, DVec2::new(0.0, -19.62));
/// ```
#[macro_export]
macro_rules! for_each_particle {
    ($query:expr, |$($rest:tt)*) => {
        $crate::for_each_particle!(@munch ($query) [] [] $($rest)*)
    };
    // Sorts the columns, up to the closing `|`: every one into the table's pattern, the named
    // ones into the chunks.
    (@munch $q:tt [$($pat:tt)*] [$($named:tt)*] mut $n:ident, $($rest:tt)*) => {
        $crate::for_each_particle!(@munch $q [$($pat)* (mut $n)] [$($named)* (mut $n)] $($rest)*)
    };
    (@munch $q:tt [$($pat:tt)*] [$($named:tt)*] mut $n:ident | $($body:tt)*) => {
        $crate::for_each_particle!(@loop $q [$($pat)* (mut $n)] [$($named)* (mut $n)] $($body)*)
    };
    (@munch $q:tt [$($pat:tt)*] [$($named:tt)*] _, $($rest:tt)*) => {
        $crate::for_each_particle!(@munch $q [$($pat)* (_)] [$($named)*] $($rest)*)
    };
    (@munch $q:tt [$($pat:tt)*] [$($named:tt)*] _ | $($body:tt)*) => {
        $crate::for_each_particle!(@loop $q [$($pat)* (_)] [$($named)*] $($body)*)
    };
    (@munch $q:tt [$($pat:tt)*] [$($named:tt)*] $n:ident, $($rest:tt)*) => {
        $crate::for_each_particle!(@munch $q [$($pat)* ($n)] [$($named)* (ref $n)] $($rest)*)
    };
    (@munch $q:tt [$($pat:tt)*] [$($named:tt)*] $n:ident | $($body:tt)*) => {
        $crate::for_each_particle!(@loop $q [$($pat)* ($n)] [$($named)* (ref $n)] $($body)*)
    };
    (@loop ($q:expr) [$($pat:tt)*] [$(($kind:ident $n:ident))*] $($body:tt)*) => {{
        use $crate::__private::rayon::prelude::*;
        // One column makes the patterns' parentheses redundant.
        match $q.contiguous_iter_mut() {
            Ok(tables) => {
                #[allow(unused_parens)]
                for ($($pat),*) in tables {
                    ($($crate::for_each_particle!(@chunks $kind $n)),*)
                        .into_par_iter()
                        .for_each(|($($n),*)| {
                            let len = [$($n.len()),*][0];
                            for k in 0..len {
                                $(let $n = $crate::for_each_particle!(@row $kind $n k);)*
                                $($body)*;
                            }
                        });
                }
            }
            Err(_) => {
                #[allow(unused_parens)]
                for ($($pat),*) in $q.iter_mut() {
                    $(let $n = $crate::for_each_particle!(@item $kind $n);)*
                    $($body)*;
                }
            }
        }
    }};
    (@chunks mut $n:ident) => { $n.par_chunks_mut($crate::systems::PARTICLE_CHUNK) };
    (@chunks ref $n:ident) => { $n.par_chunks($crate::systems::PARTICLE_CHUNK) };
    (@row mut $n:ident $k:ident) => { &mut $n[$k] };
    (@row ref $n:ident $k:ident) => { &$n[$k] };
    (@item mut $n:ident) => { &mut *$n };
    (@item ref $n:ident) => { $n };
}
