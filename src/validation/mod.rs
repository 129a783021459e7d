//! Measurements that validate the model against theory, shared by the validation examples
//! and their coarse tests.

pub mod bulk_viscosity;
pub mod taylor_green;
