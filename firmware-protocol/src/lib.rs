//! The DOBOT Magician serial protocol, defined once for the driver, the twin
//! and the tests. `no_std`, and it allocates nothing.
#![no_std]
