//! Perception: from a rectified stereo pair and instance masks to 3-D faces,
//! corners and rotation angles (method.md A.2 to A.6).

pub mod angle;
pub mod corners;
pub mod depth;
pub mod fuse;
pub mod instance;
pub mod layers;
pub mod pfm;
pub mod rectify;
pub mod segment;
pub mod stereo;
