//! MPI ranks through rsmpi (feature `mpi`): [`MpiRanks`], the [`Communicator`] of a run
//! started with `mpirun -n N` or `srun`.

use super::Communicator;
use mpi::collective::SystemOperation;
use mpi::datatype::{Partition, PartitionMut};
use mpi::environment::Universe;
use mpi::topology::SimpleCommunicator;
use mpi::traits::{Communicator as _, CommunicatorCollectives};
use mpi::{Count, Threading};

/// The world communicator of this MPI job.
///
/// MPI is initialised with `MPI_THREAD_FUNNELED`: the step's systems call the collectives
/// from the thread that runs the schedule, while rayon's threads only compute inside them
/// (hybrid MPI ranks x rayon threads).
pub struct MpiRanks {
    world: SimpleCommunicator,
    // Finalises MPI when the last `Ranks` of the run is dropped.
    _universe: Universe,
}

// The communicator is used only from the thread that runs the step schedule (the collectives
// are called by its systems, never from rayon's workers): MPI_THREAD_FUNNELED.
unsafe impl Send for MpiRanks {}
unsafe impl Sync for MpiRanks {}

impl MpiRanks {
    /// Initialises MPI (once per process; `None` if it was initialised already).
    pub fn init() -> Option<Self> {
        let (universe, _level) = mpi::initialize_with_threading(Threading::Funneled)?;
        Some(Self {
            world: universe.world(),
            _universe: universe,
        })
    }

    /// Ends the job on every rank with `code` (`MPI_Abort`): for an error after which the
    /// ranks can no longer agree (a panic).
    pub fn abort(&self, code: i32) -> ! {
        self.world.abort(code)
    }
}

fn displacements(counts: &[Count]) -> Vec<Count> {
    counts
        .iter()
        .scan(0, |at, &c| {
            let d = *at;
            *at += c;
            Some(d)
        })
        .collect()
}

impl Communicator for MpiRanks {
    fn rank(&self) -> usize {
        self.world.rank() as usize
    }

    fn size(&self) -> usize {
        self.world.size() as usize
    }

    fn all_to_all(&self, send: Vec<Vec<u8>>) -> Vec<Vec<u8>> {
        let counts: Vec<Count> = send.iter().map(|m| m.len() as Count).collect();
        let mut recv_counts = vec![0 as Count; counts.len()];
        self.world
            .all_to_all_into(&counts[..], &mut recv_counts[..]);
        // Each buffer is freed as soon as the next holds its bytes: at most two copies of
        // the messages at a time (the halo's are a rank's largest transient).
        let flat: Vec<u8> = send.concat();
        drop(send);
        let (sd, rd) = (displacements(&counts), displacements(&recv_counts));
        let total: usize = recv_counts.iter().map(|&c| c as usize).sum();
        let mut recv = vec![0u8; total];
        {
            let sendp = Partition::new(&flat[..], &counts[..], &sd[..]);
            let mut recvp = PartitionMut::new(&mut recv[..], &recv_counts[..], &rd[..]);
            self.world.all_to_all_varcount_into(&sendp, &mut recvp);
        }
        drop(flat);
        rd.iter()
            .zip(&recv_counts)
            .map(|(&d, &c)| recv[d as usize..(d + c) as usize].to_vec())
            .collect()
    }

    fn all_max(&self, values: &mut [f64]) {
        let local = values.to_vec();
        self.world
            .all_reduce_into(&local[..], values, SystemOperation::max());
    }
}
