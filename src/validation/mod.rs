//! Measurements that validate the model against theory, shared by the validation examples
//! and their coarse tests.

pub mod bulk_viscosity;
pub mod channel;
pub mod dam_break;
pub mod elliptical_drop;
pub mod hydrostatic;
pub mod sloshing;
pub mod standing_wave;
pub mod taylor_green;
pub mod taylor_green_3d;
pub mod wall_jet;
