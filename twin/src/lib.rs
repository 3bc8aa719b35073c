//! Digital twin of the pickcell cell: one [`world::World`] shared by the
//! simulated DOBOT Magician and the simulated stereo cameras.

pub mod arm;
pub mod dataset;
pub mod events;
pub mod faults;
pub mod render;
pub mod scene;
pub mod serve;
pub mod world;
