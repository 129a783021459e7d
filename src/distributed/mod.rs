//! Runs split over several processes (MPI ranks) or, for tests and experiments, over threads
//! of one process standing in for them.
//!
//! A distributed run is an ordinary [`Simulation`](crate::simulation::Simulation) on every
//! rank with two additions: a [`Ranks`] resource (who this rank is and the collective
//! operations the systems call for global quantities) and the domain decomposition plugin
//! ([`DomainDecomposition`](crate::systems::decomposition::DomainDecomposition)), whose
//! exchange system opens every step: particles that left this rank's part of space move to
//! their new owner, and copies of the particles within one kernel support of each other
//! rank's particles arrive as [`Ghost`](crate::components::Ghost) entities, whose fields the
//! halo refreshes keep equal to their owners' through the step. Every other system runs
//! unchanged; ghosts have no neighbour list of their own, and the few systems that reduce
//! over the whole system (the time step, the neighbour grid's frame, the shifting coefficient,
//! the diagnostics, the output) skip ghosts and reduce over ranks through [`Ranks`].
//!
//! What makes a run bit-identical to one rank:
//! - the neighbour list of a particle is ordered by (cell, particle id) on a cell grid whose
//!   origin, cell size and cell count are those of the whole system (reduced across ranks),
//!   so a particle whose neighbours are all present sums them in the same order;
//! - every neighbour of an owned particle is present (the halo is one support deep, more where
//!   the scene declares it: [`HaloDepth`](crate::systems::decomposition::HaloDepth)), and
//!   every value a pair sum reads of a ghost is its owner's, computed from the complete
//!   neighbourhood and copied bit for bit
//!   ([`decomposition::halo`](crate::systems::decomposition::halo));
//! - the global quantities that enter the state are maxima and minima, exact in any order.
//!
//! Sums that only report (the [`Diagnostics`](crate::systems::diagnostics::Diagnostics)) are reduced in
//! rank order: identical on every rank, equal to the one-rank sums to round-off.
//!
//! # Failures
//! Every collective operation of [`Ranks`] is preceded by a one-number agreement on whether
//! some rank has failed, and the end of each step ([`Ranks::end_step`]) is one too. A rank
//! whose step fails skips the rest of its step, as on one process, and meets the others at
//! their next agreement: from there every rank returns an error ([`SphError::OnRank`] on the
//! others, naming the failed rank and its message), and none waits for a message that will not
//! come.
//!
//! # Stopping
//! A stop asked of one rank (SIGINT or SIGTERM delivered to one process, or to each at a
//! slightly different time; [`StopRequest::request`](crate::stop::StopRequest::request)) is
//! agreed after every step ([`Ranks::agree_stop`]): every rank stops after the same step, and
//! none waits in the next step for one that has stopped.

pub mod threads;
pub use threads::ThreadRanks;

#[cfg(feature = "mpi")]
pub mod mpi;

use crate::error::{SphError, SphResult};
use crate::stop::StopReason;
use bevy_ecs::prelude::Resource;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

/// The transport under [`Ranks`]: point-to-all exchanges of bytes between the ranks of one
/// run. Every call is collective: all ranks make the same calls in the same order.
///
/// Implemented by [`ThreadRanks`] (ranks as threads of one process) and, with the `mpi`
/// feature, by `mpi::MpiRanks`.
pub trait Communicator: Send + Sync + 'static {
    /// This rank, `0..size()`.
    fn rank(&self) -> usize;
    /// Number of ranks.
    fn size(&self) -> usize;
    /// Sends `send[q]` to rank `q` (`send.len() == size()`, an empty vector sends nothing) and
    /// returns what every rank sent to this one, by source rank.
    fn all_to_all(&self, send: Vec<Vec<u8>>) -> Vec<Vec<u8>>;
    /// Every rank's `data`, by rank.
    fn all_gather(&self, data: &[u8]) -> Vec<Vec<u8>> {
        self.all_to_all(vec![data.to_vec(); self.size()])
    }
    /// Element-wise maximum over the ranks, in place (exact in any order). `NaN` loses to a
    /// number (as `f64::max`).
    fn all_max(&self, values: &mut [f64]) {
        for other in self.all_gather(&to_bytes(values)) {
            for (v, x) in values.iter_mut().zip(from_bytes(&other)) {
                *v = v.max(x);
            }
        }
    }
    /// Element-wise sum over the ranks, added in rank order: the same bits on every rank.
    fn all_sum(&self, values: &mut [f64]) {
        let all = self.all_gather(&to_bytes(values));
        values.fill(0.0);
        for other in all {
            for (v, x) in values.iter_mut().zip(from_bytes(&other)) {
                *v += x;
            }
        }
    }
}

/// The one rank of a run on one process, as a [`Communicator`] (every collective returns
/// this rank's own data).
#[derive(Clone, Copy, Debug, Default)]
pub struct SingleRank;

impl Communicator for SingleRank {
    fn rank(&self) -> usize {
        0
    }
    fn size(&self) -> usize {
        1
    }
    fn all_to_all(&self, send: Vec<Vec<u8>>) -> Vec<Vec<u8>> {
        send
    }
}

/// `f64`s as little-endian bytes.
pub fn to_bytes(values: &[f64]) -> Vec<u8> {
    values.iter().flat_map(|v| v.to_le_bytes()).collect()
}

/// Little-endian bytes back to `f64`s (a trailing partial value is ignored).
pub fn from_bytes(bytes: &[u8]) -> impl Iterator<Item = f64> + '_ {
    bytes
        .chunks_exact(8)
        .map(|b| f64::from_le_bytes(b.try_into().expect("chunks of 8")))
}

/// This rank of a distributed run and the collective operations the systems use, as a
/// resource. Absent in a one-process run: systems read it as `Option<Res<Ranks>>` and then
/// reduce nothing.
///
/// Each operation returns [`SphError::OnRank`] when another rank has failed (see the
/// [module docs](self)); a system passes that error to
/// [`RunStatus::fail`](crate::schedule::RunStatus::fail) and returns, as for its own errors.
#[derive(Resource, Clone)]
pub struct Ranks {
    comm: Arc<dyn Communicator>,
    /// Set when an agreement of this step found a failure, so that the step's closing
    /// agreement is not made twice.
    agreed_failure: Arc<AtomicBool>,
    /// Collective calls of the communicator so far (agreements included).
    calls: Arc<AtomicU64>,
}

impl std::fmt::Debug for Ranks {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Ranks")
            .field("rank", &self.rank())
            .field("size", &self.size())
            .finish()
    }
}

impl Ranks {
    /// The ranks of `comm`.
    pub fn new(comm: impl Communicator) -> Self {
        Self::from_arc(Arc::new(comm))
    }

    /// The ranks of a shared communicator.
    pub fn from_arc(comm: Arc<dyn Communicator>) -> Self {
        Self {
            comm,
            agreed_failure: Arc::new(AtomicBool::new(false)),
            calls: Arc::new(AtomicU64::new(0)),
        }
    }

    /// The collective calls this rank has made of its communicator (each failure agreement
    /// and each operation one; the latency term of a scaling model).
    pub fn collectives(&self) -> u64 {
        self.calls.load(Ordering::Relaxed)
    }

    fn count(&self, calls: u64) {
        self.calls.fetch_add(calls, Ordering::Relaxed);
    }

    /// This rank.
    pub fn rank(&self) -> usize {
        self.comm.rank()
    }

    /// Number of ranks.
    pub fn size(&self) -> usize {
        self.comm.size()
    }

    /// The agreement before every operation: `Ok` when no rank has failed, else the failed
    /// rank's error (the lowest such rank).
    fn agree(&self, local: Option<&SphError>) -> SphResult<()> {
        let mut flag = [if local.is_some() { 1.0 } else { 0.0 }];
        self.comm.all_max(&mut flag);
        self.count(1);
        if flag[0] == 0.0 {
            return Ok(());
        }
        self.count(1);
        self.agreed_failure.store(true, Ordering::SeqCst);
        let message = local.map(|e| e.to_string()).unwrap_or_default();
        let all = self.comm.all_gather(message.as_bytes());
        let (rank, message) = all
            .iter()
            .enumerate()
            .find(|(_, m)| !m.is_empty())
            .map(|(r, m)| (r, String::from_utf8_lossy(m).into_owned()))
            .unwrap_or((usize::MAX, "unknown failure".into()));
        Err(SphError::OnRank {
            rank,
            size: self.size(),
            message,
        })
    }

    /// Element-wise maximum over the ranks (exact), in place.
    pub fn max(&self, values: &mut [f64]) -> SphResult<()> {
        self.agree(None)?;
        self.comm.all_max(values);
        self.count(1);
        Ok(())
    }

    /// Element-wise sum over the ranks in rank order (identical bits on every rank), in place.
    pub fn sum(&self, values: &mut [f64]) -> SphResult<()> {
        self.agree(None)?;
        self.comm.all_sum(values);
        self.count(1);
        Ok(())
    }

    /// Sends `send[q]` to rank `q`; returns what each rank sent here, by source.
    pub fn all_to_all(&self, send: Vec<Vec<u8>>) -> SphResult<Vec<Vec<u8>>> {
        self.agree(None)?;
        self.count(1);
        Ok(self.comm.all_to_all(send))
    }

    /// Every rank's `data`, by rank.
    pub fn all_gather(&self, data: &[u8]) -> SphResult<Vec<Vec<u8>>> {
        self.agree(None)?;
        self.count(1);
        Ok(self.comm.all_gather(data))
    }

    /// The agreement that closes a step (and the first force evaluation): called by
    /// [`Simulation::step`](crate::simulation::Simulation::step) with the step's own error.
    /// Returns another rank's failure if there was one; `Ok` when this rank failed (its own
    /// error is the step's result) or when an agreement inside the step already found the
    /// failure (it is in the step's [`RunStatus`](crate::schedule::RunStatus)).
    pub fn end_step(&self, local: Option<&SphError>) -> SphResult<()> {
        if self.agreed_failure.swap(false, Ordering::SeqCst) {
            return Ok(());
        }
        let result = self.agree(local);
        self.agreed_failure.store(false, Ordering::SeqCst);
        match (result, local) {
            (Err(_), Some(_)) => Ok(()),
            (r, _) => r,
        }
    }
}

impl Ranks {
    /// The stop agreement after a completed step (called by
    /// [`Simulation::step`](crate::simulation::Simulation::step) right after
    /// [`end_step`](Self::end_step) found no failure): `local` is this rank's pending stop;
    /// returns the stop of the lowest rank that has one, and that rank, or `None` when no rank
    /// was asked. The same answer on every rank.
    pub fn agree_stop(&self, local: Option<StopReason>) -> Option<(usize, StopReason)> {
        // 0: none; 1: a request; 2 + n: signal n.
        self.count(1);
        let code = match local {
            None => 0.0,
            Some(StopReason::Requested) => 1.0,
            Some(StopReason::Signal(n)) => 2.0 + n as f64,
        };
        self.comm
            .all_gather(&to_bytes(&[code]))
            .iter()
            .map(|b| from_bytes(b).next().unwrap_or(0.0))
            .enumerate()
            .find(|&(_, c)| c > 0.0)
            .map(|(rank, c)| {
                let reason = if c == 1.0 {
                    StopReason::Requested
                } else {
                    StopReason::Signal((c - 2.0) as i32)
                };
                (rank, reason)
            })
    }
}

/// The ranks of a World: `None` for a one-process run (no [`Ranks`] resource, or one rank).
pub fn ranks_of(ranks: Option<&Ranks>) -> Option<&Ranks> {
    ranks.filter(|r| r.size() > 1)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn collectives_agree_on_every_rank() {
        let out = ThreadRanks::run(3, |comm| {
            let ranks = Ranks::new(comm);
            let r = ranks.rank() as f64;
            let mut m = [r, -r, 0.1 * r];
            ranks.max(&mut m).unwrap();
            let mut s = [0.1 * (r + 1.0), 1.0];
            ranks.sum(&mut s).unwrap();
            let got = ranks
                .all_to_all((0..3).map(|q| vec![ranks.rank() as u8, q as u8]).collect())
                .unwrap();
            (m, s, got)
        });
        for (rank, (m, s, got)) in out.iter().enumerate() {
            assert_eq!(*m, [2.0, 0.0, 0.2]);
            // Rank order: 0.1 + 0.2 + 0.30000000000000004 on every rank.
            assert_eq!(s[0].to_bits(), ((0.1 + 0.2) + 0.1 * 3.0f64).to_bits());
            assert_eq!(s[1], 3.0);
            for (src, msg) in got.iter().enumerate() {
                assert_eq!(*msg, vec![src as u8, rank as u8]);
            }
        }
    }

    #[test]
    fn a_failure_on_one_rank_reaches_every_rank() {
        let out = ThreadRanks::run(3, |comm| {
            let ranks = Ranks::new(comm);
            // Rank 1 fails before the second collective and goes straight to the step's end.
            let mut v = [ranks.rank() as f64];
            ranks.max(&mut v).unwrap();
            let local = (ranks.rank() == 1).then(|| SphError::System("injected".into()));
            let inside = if local.is_none() {
                ranks.max(&mut v).err()
            } else {
                None
            };
            let end = ranks.end_step(local.as_ref());
            // The next step's collectives work again.
            let mut w = [1.0];
            ranks.sum(&mut w).unwrap();
            (inside, end, w[0])
        });
        for (rank, (inside, end, w)) in out.into_iter().enumerate() {
            assert_eq!(w, 3.0);
            assert!(end.is_ok(), "rank {rank}: {end:?}");
            if rank == 1 {
                assert!(inside.is_none());
            } else {
                let Some(SphError::OnRank {
                    rank: failed,
                    message,
                    ..
                }) = inside
                else {
                    panic!("rank {rank}: {inside:?}")
                };
                assert_eq!(failed, 1);
                assert!(message.contains("injected"), "{message}");
            }
        }
    }
}
