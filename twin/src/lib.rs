//! Digital twin of the pickcell cell: one [`world::World`] shared by the
//! simulated DOBOT Magician and the simulated stereo cameras.

pub mod world;
