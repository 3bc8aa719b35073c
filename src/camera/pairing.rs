//! Pairing left and right frames into stereo pairs.
//!
//! With a hardware trigger both cameras expose together and their driver
//! timestamps agree to microseconds; without one the cameras free-run and
//! the nearest timestamps within a tolerance are paired. Either way the
//! pairer only ever holds the newest unpaired frame of each side: an old
//! frame that found no partner is dropped, never queued, so a stalled camera
//! cannot make the pair stream fall behind.

/// Which camera a frame came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Side {
    Left,
    Right,
}

/// What the pairer decided about the frame just offered.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Pairing {
    /// The frame pairs with the other side's pending frame, whose timestamp
    /// is given; both are consumed.
    Pair { left_us: u64, right_us: u64 },
    /// The frame is pending until the other side delivers.
    Pending,
    /// The frame is pending, and the other side's pending frame (timestamp
    /// given) was dropped because it is too old to ever pair.
    PendingDropped { dropped_us: u64 },
}

/// Pairs frames by capture timestamp (microseconds, one clock for both).
#[derive(Clone, Debug)]
pub struct Pairer {
    tolerance_us: u64,
    left: Option<u64>,
    right: Option<u64>,
}

impl Pairer {
    pub fn new(tolerance_us: u64) -> Pairer {
        Pairer {
            tolerance_us,
            left: None,
            right: None,
        }
    }

    /// Offer a newly captured frame of `side` taken at `stamp_us`.
    pub fn offer(&mut self, side: Side, stamp_us: u64) -> Pairing {
        let (mine, other) = match side {
            Side::Left => (&mut self.left, &mut self.right),
            Side::Right => (&mut self.right, &mut self.left),
        };
        match other.take() {
            Some(o) if o.abs_diff(stamp_us) <= self.tolerance_us => {
                *mine = None;
                match side {
                    Side::Left => Pairing::Pair {
                        left_us: stamp_us,
                        right_us: o,
                    },
                    Side::Right => Pairing::Pair {
                        left_us: o,
                        right_us: stamp_us,
                    },
                }
            }
            Some(o) if o < stamp_us => {
                // Later frames of this side are later still: `o` can never pair.
                *mine = Some(stamp_us);
                Pairing::PendingDropped { dropped_us: o }
            }
            Some(o) => {
                // The other side is ahead of this frame by more than the
                // tolerance; this frame can never pair, so keep the other.
                *other = Some(o);
                *mine = None;
                Pairing::PendingDropped {
                    dropped_us: stamp_us,
                }
            }
            None => {
                *mine = Some(stamp_us);
                Pairing::Pending
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn triggered_frames_pair_one_to_one() {
        let mut p = Pairer::new(2_000);
        for i in 0..5u64 {
            let t = 1_000_000 + i * 33_333;
            assert_eq!(p.offer(Side::Left, t), Pairing::Pending);
            assert_eq!(
                p.offer(Side::Right, t + 40),
                Pairing::Pair {
                    left_us: t,
                    right_us: t + 40
                }
            );
        }
    }

    #[test]
    fn a_frame_without_partner_is_dropped_not_queued() {
        let mut p = Pairer::new(2_000);
        assert_eq!(p.offer(Side::Left, 100_000), Pairing::Pending);
        // The right camera missed that exposure; its next frame is much later.
        assert_eq!(
            p.offer(Side::Right, 133_000),
            Pairing::PendingDropped {
                dropped_us: 100_000
            }
        );
        assert_eq!(
            p.offer(Side::Left, 133_500),
            Pairing::Pair {
                left_us: 133_500,
                right_us: 133_000
            }
        );
    }

    #[test]
    fn a_late_frame_older_than_the_other_side_is_dropped() {
        let mut p = Pairer::new(2_000);
        assert_eq!(p.offer(Side::Right, 200_000), Pairing::Pending);
        assert_eq!(
            p.offer(Side::Left, 150_000),
            Pairing::PendingDropped {
                dropped_us: 150_000
            }
        );
        assert_eq!(
            p.offer(Side::Left, 199_000),
            Pairing::Pair {
                left_us: 199_000,
                right_us: 200_000
            }
        );
    }
}
