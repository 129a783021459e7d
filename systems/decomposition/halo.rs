//! The halo of a rank: which of its particles other ranks hold as ghosts, which ghosts it holds
//! of theirs, and the refreshes that overwrite a ghost's fields with its owner's values
//! between the stages of a step.
//!
//! A ghost has no neighbour list of its own
//! ([`NeighbourList::rebuild_with_ghosts`](crate::neighbours::NeighbourList::rebuild_with_ghosts)):
//! every value an owned particle reads of it must come from its owner, which computed it from
//! the complete neighbourhood. The exchange sends the integrator state; after that, a system
//! that computes a per-particle value from neighbour sums, which a later pair sum reads of its
//! neighbours, refreshes it on the ghosts before that sum:
//! - a component: [`refresh_ghosts::<C>`](refresh_ghosts), added right after the system that
//!   computes it, in the same set (`sim.add_system(SphSystems::Density, my_value)
//!   .add_system(SphSystems::Density, refresh_ghosts::<MyValue>)`; the decomposition plugin
//!   does so for the density and volume), or in a [`HaloRefresh`] set, which follows a whole set (the
//!   decomposition plugin's: force and entropy rate before the kick, position and velocity
//!   after the shifting);
//! - a per-particle array in dense order, from inside the system that computed it:
//!   [`Halo::refresh`] or [`Halo::refresh_rows`] (the fourth-moment coefficients, the
//!   kernel-gradient correction matrices).
//!
//! Without a decomposition the refreshes do nothing and cost nothing. A user's pair system
//! that reads a neighbour value another system computed in the same step does the same: it
//! refreshes the value, or declares a deeper halo ([`require_halo_supports`]).

use crate::components::{
    DenseIndex, Density, Entropy, EntropyRate, Fluid, Force, Ghost, HalfStep, Position, Pressure,
    SurfaceVelocity, Velocity, Volume, Wall, WallAcceleration, WallBody, WallSlipVelocity,
};
use crate::dim::{Dim, Vector};
use crate::distributed::{Ranks, from_bytes, to_bytes};
use crate::error::{SphError, SphResult};
use crate::schedule::RunStatus;
use crate::schedule::SphSystems;
use bevy_ecs::prelude::*;
use glam::{DMat3, DVec2, DVec3};
use std::sync::atomic::{AtomicUsize, Ordering};

/// A particle component that a distributed run moves with its particle to another rank and
/// copies onto the particle's ghosts, as `VALUES` numbers (register it with
/// [`DomainDecomposition::carry`](super::DomainDecomposition::carry)); the same encoding
/// refreshes it on ghosts ([`refresh_ghosts`]).
///
/// ```
/// use ecsph::prelude::*;
/// use ecsph::systems::decomposition::Carried;
///
/// /// A passive tracer concentration (kg/kg).
/// #[derive(Component, Clone, Copy, Debug, PartialEq)]
/// struct Tracer(f64);
///
/// impl Carried for Tracer {
///     const VALUES: usize = 1;
///     fn write(&self, out: &mut Vec<f64>) {
///         out.push(self.0);
///     }
///     fn read(values: &[f64]) -> Self {
///         Tracer(values[0])
///     }
/// }
/// ```
pub trait Carried: Component + Sized {
    /// How many `f64` values [`write`](Self::write) pushes.
    const VALUES: usize;
    /// Pushes exactly [`VALUES`](Self::VALUES) values (an integer travels as its `f64`
    /// value or as `f64::from_bits`, which keeps all 64 bits).
    fn write(&self, out: &mut Vec<f64>);
    /// The component from the [`VALUES`](Self::VALUES) values `write` pushed.
    fn read(values: &[f64]) -> Self;
}

macro_rules! carried_scalar {
    ($($c:ident),*) => {$(
        impl Carried for $c {
            const VALUES: usize = 1;
            fn write(&self, out: &mut Vec<f64>) {
                out.push(self.0);
            }
            fn read(values: &[f64]) -> Self {
                $c(values[0])
            }
        }
    )*};
}
carried_scalar!(Density, Volume, Pressure, Entropy, EntropyRate);

macro_rules! carried_vector {
    ($($c:ident),*) => {$(
        impl<D: Dim> Carried for $c<D> {
            const VALUES: usize = D::N;
            fn write(&self, out: &mut Vec<f64>) {
                out.extend((0..D::N).map(|k| self.0.get(k)));
            }
            fn read(values: &[f64]) -> Self {
                let mut v = D::Vector::ZERO;
                for (k, &x) in values.iter().enumerate().take(D::N) {
                    v.set(k, x);
                }
                $c(v)
            }
        }
    )*};
}
carried_vector!(
    Position,
    Velocity,
    Force,
    WallSlipVelocity,
    SurfaceVelocity,
    WallAcceleration
);

/// The body's number (as an `f64`, exact below 2^53), then the reference position.
impl<D: Dim> Carried for WallBody<D> {
    const VALUES: usize = 1 + D::N;
    fn write(&self, out: &mut Vec<f64>) {
        out.push(self.body as f64);
        out.extend((0..D::N).map(|k| self.reference.get(k)));
    }
    fn read(values: &[f64]) -> Self {
        let mut reference = D::Vector::ZERO;
        for (k, &x) in values[1..].iter().enumerate().take(D::N) {
            reference.set(k, x);
        }
        WallBody {
            body: values[0] as u32,
            reference,
        }
    }
}

impl<D: Dim> Carried for HalfStep<D> {
    const VALUES: usize = D::N + 1;
    fn write(&self, out: &mut Vec<f64>) {
        out.extend((0..D::N).map(|k| self.velocity.get(k)));
        out.push(self.entropy);
    }
    fn read(values: &[f64]) -> Self {
        let mut velocity = D::Vector::ZERO;
        for (k, &x) in values.iter().enumerate().take(D::N) {
            velocity.set(k, x);
        }
        HalfStep {
            velocity,
            entropy: values[D::N],
        }
    }
}

/// A per-particle value that [`Halo::refresh`] copies from owners to ghosts: `VALUES`
/// numbers, bit for bit.
pub trait HaloValue: Copy {
    /// Numbers per value.
    const VALUES: usize;
    /// Pushes the value's numbers.
    fn write(&self, out: &mut Vec<f64>);
    /// The value from its numbers.
    fn read(values: &[f64]) -> Self;
}

impl HaloValue for f64 {
    const VALUES: usize = 1;
    fn write(&self, out: &mut Vec<f64>) {
        out.push(*self);
    }
    fn read(values: &[f64]) -> Self {
        values[0]
    }
}

impl HaloValue for DVec2 {
    const VALUES: usize = 2;
    fn write(&self, out: &mut Vec<f64>) {
        out.extend([self.x, self.y]);
    }
    fn read(v: &[f64]) -> Self {
        DVec2::new(v[0], v[1])
    }
}

impl HaloValue for DVec3 {
    const VALUES: usize = 3;
    fn write(&self, out: &mut Vec<f64>) {
        out.extend([self.x, self.y, self.z]);
    }
    fn read(v: &[f64]) -> Self {
        DVec3::new(v[0], v[1], v[2])
    }
}

impl HaloValue for DMat3 {
    const VALUES: usize = 9;
    fn write(&self, out: &mut Vec<f64>) {
        out.extend(self.to_cols_array());
    }
    fn read(v: &[f64]) -> Self {
        DMat3::from_cols_slice(&v[..9])
    }
}

impl<const N: usize> HaloValue for [f64; N] {
    const VALUES: usize = N;
    fn write(&self, out: &mut Vec<f64>) {
        out.extend_from_slice(self);
    }
    fn read(v: &[f64]) -> Self {
        std::array::from_fn(|k| v[k])
    }
}

/// The halo of this rank after the step's exchange (a resource of a distributed run): the
/// owned particles each other rank holds as ghosts, the ghosts this rank holds of each, in
/// the same order on both sides, and their dense indices once the neighbour search has run.
#[derive(Resource, Debug, Default)]
pub struct Halo {
    ranks: Option<Ranks>,
    /// `send[q]`: this rank's particles that rank `q` holds as ghosts, in the order sent.
    pub(super) send: Vec<Vec<Entity>>,
    /// `recv[q]`: the ghosts of rank `q`'s particles, in the order `q` sent them.
    pub(super) recv: Vec<Vec<Entity>>,
    /// The same two lists for wall particles: this rank's walls that rank `q` holds as
    /// ghosts, and the ghosts of rank `q`'s walls.
    pub(super) wall_send: Vec<Vec<Entity>>,
    /// See [`wall_send`](Self::wall_send).
    pub(super) wall_recv: Vec<Vec<Entity>>,
    send_dense: Vec<Vec<u32>>,
    recv_dense: Vec<Vec<u32>>,
    /// Whether the dense indices are this step's (set by [`index_halo`]).
    indexed: bool,
    bytes: AtomicUsize,
    count: AtomicUsize,
    nanos: AtomicUsize,
}

impl Halo {
    pub(super) fn new(ranks: Ranks) -> Self {
        Self {
            ranks: Some(ranks),
            ..Default::default()
        }
    }

    /// The ranks, when the run has more than one.
    fn active(&self) -> Option<&Ranks> {
        self.ranks.as_ref().filter(|r| r.size() > 1)
    }

    /// Fluid ghosts this rank holds.
    pub fn ghosts(&self) -> usize {
        self.recv.iter().map(Vec::len).sum()
    }

    /// Wall ghosts this rank holds.
    pub fn wall_ghosts(&self) -> usize {
        self.wall_recv.iter().map(Vec::len).sum()
    }

    /// Copies of this rank's particles that other ranks hold.
    pub fn sent(&self) -> usize {
        self.send.iter().map(Vec::len).sum()
    }

    /// Copies of this rank's fluid particles that rank `q` holds, by `q` (0 for this rank).
    pub fn sent_to(&self) -> Vec<usize> {
        self.send.iter().map(Vec::len).collect()
    }

    /// Bytes this rank sent in refreshes, and the number of refreshes, since the last
    /// exchange.
    pub fn refreshed(&self) -> (usize, usize) {
        (
            self.bytes.load(Ordering::Relaxed),
            self.count.load(Ordering::Relaxed),
        )
    }

    /// Wall time this rank spent in refreshes since the last exchange (s): packing, the
    /// all-to-all (waiting for the other ranks included) and decoding the messages.
    pub fn refresh_seconds(&self) -> f64 {
        self.nanos.load(Ordering::Relaxed) as f64 * 1e-9
    }

    pub(super) fn reset(
        &mut self,
        (send, recv): (Vec<Vec<Entity>>, Vec<Vec<Entity>>),
        (wall_send, wall_recv): (Vec<Vec<Entity>>, Vec<Vec<Entity>>),
    ) {
        self.send = send;
        self.recv = recv;
        self.wall_send = wall_send;
        self.wall_recv = wall_recv;
        self.indexed = false;
        self.bytes.store(0, Ordering::Relaxed);
        self.count.store(0, Ordering::Relaxed);
        self.nanos.store(0, Ordering::Relaxed);
    }

    /// One collective exchange: `pack(q, out)` writes what rank `q` gets; returns what each
    /// rank sent here, by source (empty for this rank).
    fn swap(
        &self,
        ranks: &Ranks,
        mut pack: impl FnMut(usize, &mut Vec<f64>) -> SphResult<()>,
    ) -> SphResult<Vec<Vec<f64>>> {
        let t0 = std::time::Instant::now();
        let mut send = Vec::with_capacity(ranks.size());
        let mut failed = Ok(());
        let mut out = Vec::new();
        for q in 0..ranks.size() {
            out.clear();
            if q != ranks.rank() && failed.is_ok() {
                failed = pack(q, &mut out);
            }
            send.push(to_bytes(&out));
        }
        // A packing error is this rank's failure: the others learn it at the agreement.
        failed?;
        self.bytes
            .fetch_add(send.iter().map(Vec::len).sum(), Ordering::Relaxed);
        self.count.fetch_add(1, Ordering::Relaxed);
        let got = ranks.all_to_all(send)?;
        let got = got
            .iter()
            .enumerate()
            .map(|(q, b)| {
                if q == ranks.rank() {
                    Vec::new()
                } else {
                    from_bytes(b).collect()
                }
            })
            .collect();
        let nanos = usize::try_from(t0.elapsed().as_nanos()).unwrap_or(usize::MAX);
        self.nanos.fetch_add(nanos, Ordering::Relaxed);
        Ok(got)
    }

    fn dense(&self) -> SphResult<(&[Vec<u32>], &[Vec<u32>])> {
        if !self.indexed {
            return Err(SphError::Schedule(
                "a halo refresh of dense-order values ran before this step's neighbour search"
                    .into(),
            ));
        }
        Ok((&self.send_dense, &self.recv_dense))
    }

    /// Overwrites the ghosts' entries of `values` (one per particle, in this step's dense
    /// order) with their owners' entries, bit for bit. A collective: every rank calls it at
    /// the same point of the step. Does nothing without a decomposition.
    pub fn refresh<T: HaloValue>(&self, values: &mut [T]) -> SphResult<()> {
        let Some(ranks) = self.active() else {
            return Ok(());
        };
        let (send, recv) = self.dense()?;
        let n = values.len();
        let short = |d: u32| {
            SphError::Schedule(format!(
                "a halo refresh of {n} values met dense index {d}: the values are not in this step's dense order"
            ))
        };
        let got = self.swap(ranks, |q, out| {
            out.reserve(send[q].len() * T::VALUES);
            for &d in &send[q] {
                values.get(d as usize).ok_or_else(|| short(d))?.write(out);
            }
            Ok(())
        })?;
        for (q, got) in got.iter().enumerate() {
            check_count(q, got.len(), recv[q].len(), T::VALUES)?;
            for (&d, v) in recv[q].iter().zip(got.chunks_exact(T::VALUES)) {
                *values.get_mut(d as usize).ok_or_else(|| short(d))? = T::read(v);
            }
        }
        Ok(())
    }

    /// [`refresh`](Self::refresh) of vectors of a dimension-generic system (`D::Vector`).
    pub fn refresh_vectors<V: Vector>(&self, values: &mut [V]) -> SphResult<()> {
        if self.active().is_none() {
            return Ok(());
        }
        let mut flat: Vec<f64> = values
            .iter()
            .flat_map(|v| (0..V::DIM).map(move |k| v.get(k)))
            .collect();
        self.refresh_rows(&mut flat, V::DIM)?;
        for (v, row) in values.iter_mut().zip(flat.chunks_exact(V::DIM)) {
            for (k, &x) in row.iter().enumerate() {
                v.set(k, x);
            }
        }
        Ok(())
    }

    /// [`refresh`](Self::refresh) of rows of `width` numbers per particle stored flat
    /// (`values.len() = width * particles`).
    pub fn refresh_rows(&self, values: &mut [f64], width: usize) -> SphResult<()> {
        let Some(ranks) = self.active() else {
            return Ok(());
        };
        let (send, recv) = self.dense()?;
        let rows = values.len() / width.max(1);
        let short = |d: u32| {
            SphError::Schedule(format!(
                "a halo refresh of {rows} rows met dense index {d}: the rows are not in this step's dense order"
            ))
        };
        let got = self.swap(ranks, |q, out| {
            out.reserve(send[q].len() * width);
            for &d in &send[q] {
                let d = d as usize;
                out.extend_from_slice(
                    values
                        .get(d * width..(d + 1) * width)
                        .ok_or_else(|| short(d as u32))?,
                );
            }
            Ok(())
        })?;
        for (q, got) in got.iter().enumerate() {
            check_count(q, got.len(), recv[q].len(), width)?;
            for (&d, v) in recv[q].iter().zip(got.chunks_exact(width.max(1))) {
                let d = d as usize;
                values
                    .get_mut(d * width..(d + 1) * width)
                    .ok_or_else(|| short(d as u32))?
                    .copy_from_slice(v);
            }
        }
        Ok(())
    }
}

/// The refreshes that follow the set `S` of a step: after every system of `S`, before the
/// next set. Each runs only when the step is healthy.
#[derive(SystemSet, Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct HaloRefresh(pub SphSystems);

/// After the neighbour search: the dense indices of the halo's particles on both sides.
pub fn index_halo(
    mut halo: ResMut<Halo>,
    mut status: ResMut<RunStatus>,
    dense: Query<&DenseIndex, With<Fluid>>,
) {
    if halo.active().is_none() {
        return;
    }
    let halo = &mut *halo;
    let lookup = |lists: &[Vec<Entity>], out: &mut Vec<Vec<u32>>| -> SphResult<()> {
        out.resize_with(lists.len(), Vec::new);
        for (list, out) in lists.iter().zip(out.iter_mut()) {
            out.clear();
            for &e in list {
                out.push(dense.get(e).map_err(|_| stale(e))?.0);
            }
        }
        Ok(())
    };
    let result = lookup(&halo.send, &mut halo.send_dense)
        .and_then(|_| lookup(&halo.recv, &mut halo.recv_dense));
    match result {
        Ok(()) => halo.indexed = true,
        Err(e) => status.fail(e),
    }
}

/// A refresh from rank `q` must bring `width` numbers for each of its ghosts here.
fn check_count(q: usize, got: usize, ghosts: usize, width: usize) -> SphResult<()> {
    if got == ghosts * width {
        return Ok(());
    }
    Err(SphError::System(format!(
        "a halo refresh brought {got} numbers from rank {q} for {ghosts} ghosts of {width}: \
         the ranks' halo refreshes are not the same (every rank must run the same systems)"
    )))
}

fn stale(e: Entity) -> SphError {
    SphError::System(format!(
        "the halo lists entity {e}, which is no longer a fluid particle: a system despawned \
         particles between the exchange and the end of the step"
    ))
}

/// Overwrites component `C` of every fluid ghost with its owner's value (a collective; see
/// the [module docs](self)). Does nothing without a decomposition.
pub fn refresh_ghosts<C: Carried + Component<Mutability = bevy_ecs::component::Mutable>>(
    halo: Option<Res<Halo>>,
    mut status: ResMut<RunStatus>,
    owned: Query<&C, (With<Fluid>, Without<Ghost>)>,
    mut ghosts: Query<&mut C, (With<Fluid>, With<Ghost>)>,
) {
    let Some(halo) = halo else { return };
    let result = refresh_lists::<C>(
        &halo,
        &status,
        (&halo.send, &halo.recv),
        |e, out| owned.get(e).map(|c| c.write(out)).is_ok(),
        |e, c| ghosts.get_mut(e).map(|mut g| *g = c).is_ok(),
    );
    if let Err(e) = result {
        status.fail(e);
    }
}

/// [`refresh_ghosts`] for wall particles: overwrites component `C` of every wall ghost with
/// its owner's value (the walls plugin refreshes the extrapolated pressure and no-slip
/// velocity this way, after computing them on the walls each rank owns).
pub fn refresh_wall_ghosts<C: Carried + Component<Mutability = bevy_ecs::component::Mutable>>(
    halo: Option<Res<Halo>>,
    mut status: ResMut<RunStatus>,
    owned: Query<&C, (With<Wall>, Without<Ghost>)>,
    mut ghosts: Query<&mut C, (With<Wall>, With<Ghost>)>,
) {
    let Some(halo) = halo else { return };
    let result = refresh_lists::<C>(
        &halo,
        &status,
        (&halo.wall_send, &halo.wall_recv),
        |e, out| owned.get(e).map(|c| c.write(out)).is_ok(),
        |e, c| ghosts.get_mut(e).map(|mut g| *g = c).is_ok(),
    );
    if let Err(e) = result {
        status.fail(e);
    }
}

/// One refresh of `C` over the lists `(send, recv)`: this rank's particles by the rank that
/// holds them as ghosts, and its ghosts by owner. `write(e, out)` pushes the owned `e`'s
/// values, `set(e, c)` overwrites the ghost `e`; each is false for an entity without `C`.
fn refresh_lists<C: Carried>(
    halo: &Halo,
    status: &RunStatus,
    (send, recv): (&[Vec<Entity>], &[Vec<Entity>]),
    write: impl Fn(Entity, &mut Vec<f64>) -> bool,
    mut set: impl FnMut(Entity, C) -> bool,
) -> SphResult<()> {
    // A failed rank makes no more collectives this step (see `crate::distributed`); the
    // refreshes chained after a failure in this set would otherwise meet nobody.
    if status.error.is_some() {
        return Ok(());
    }
    let Some(ranks) = halo.active() else {
        return Ok(());
    };
    let missing = |e: Entity| {
        SphError::System(format!(
            "a halo refresh of {} met particle {e} without it",
            std::any::type_name::<C>()
        ))
    };
    let got = halo.swap(ranks, |q, out| {
        out.reserve(send[q].len() * C::VALUES);
        for &e in &send[q] {
            if !write(e, out) {
                return Err(missing(e));
            }
        }
        Ok(())
    })?;
    for (q, got) in got.iter().enumerate() {
        check_count(q, got.len(), recv[q].len(), C::VALUES)?;
        for (&e, v) in recv[q].iter().zip(got.chunks_exact(C::VALUES.max(1))) {
            if !set(e, C::read(v)) {
                return Err(missing(e));
            }
        }
    }
    Ok(())
}

/// The halo depth the scene's systems need, in kernel support radii (a resource; at least
/// 1): a system whose pair sums read a value that another pair sum of the same step computed,
/// without a refresh between them, adds one support per such link.
#[derive(Resource, Clone, Debug, PartialEq)]
pub struct HaloDepth {
    /// The depth (kernel support radii).
    pub supports: f64,
    /// Who asked for more than one support, and how much.
    pub reasons: Vec<(&'static str, f64)>,
}

impl Default for HaloDepth {
    fn default() -> Self {
        Self {
            supports: 1.0,
            reasons: Vec::new(),
        }
    }
}

/// Declares that the scene's step needs a halo at least `supports` kernel supports deep, for
/// the reason `why` (a plugin's build calls it; it acts only in a distributed run).
pub fn require_halo_supports(world: &mut World, supports: f64, why: &'static str) {
    let mut depth = world.get_resource_or_insert_with(HaloDepth::default);
    if !depth.reasons.iter().any(|r| r.0 == why) {
        depth.reasons.push((why, supports));
    }
    depth.supports = depth.supports.max(supports);
}
