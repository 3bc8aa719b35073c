//! The alarm state: 128 bits, code n at byte n/8, bit n%8 (LSB first), and
//! the named codes of the firmware's alarms.h.
use core::fmt;

/// Bytes of the alarm state on the wire.
pub const ALARM_BYTES: usize = 16;

/// One alarm code, 0..=127.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct AlarmCode(pub u8);

impl AlarmCode {
    pub const RESET: AlarmCode = AlarmCode(0x00);
    pub const UNDEFINED_INSTRUCTION: AlarmCode = AlarmCode(0x01);
    pub const FILE_SYSTEM: AlarmCode = AlarmCode(0x02);
    pub const MCU_FPGA_COMMUNICATION: AlarmCode = AlarmCode(0x03);
    pub const ANGLE_SENSOR: AlarmCode = AlarmCode(0x04);
    pub const PLAN_SINGULARITY: AlarmCode = AlarmCode(0x10);
    /// The target is out of the workspace.
    pub const PLAN_INVERSE_CALC: AlarmCode = AlarmCode(0x11);
    pub const PLAN_JOINT_LIMIT: AlarmCode = AlarmCode(0x12);
    pub const PLAN_REPEATED_POINT: AlarmCode = AlarmCode(0x13);
    pub const PLAN_ARC_PARAM: AlarmCode = AlarmCode(0x14);
    pub const PLAN_JUMP_PARAM: AlarmCode = AlarmCode(0x15);
    pub const MOTION_SINGULARITY: AlarmCode = AlarmCode(0x20);
    pub const MOTION_INVERSE_CALC: AlarmCode = AlarmCode(0x21);
    pub const MOTION_JOINT_LIMIT: AlarmCode = AlarmCode(0x22);
    /// Overspeed of J1; J2..J4 follow at 0x31..0x33.
    pub const OVERSPEED_J1: AlarmCode = AlarmCode(0x30);
    /// J1 positive limit; then J1-, J2+, J2-, J3+, J3-, J4+, J4- up to 0x47.
    pub const LIMIT_J1_POS: AlarmCode = AlarmCode(0x40);
    pub const LIMIT_PARALLELOGRAM_POS: AlarmCode = AlarmCode(0x48);
    pub const LIMIT_PARALLELOGRAM_NEG: AlarmCode = AlarmCode(0x49);
    /// Lost step on J1; J2..J4 follow at 0x51..0x53.
    pub const LOST_STEP_J1: AlarmCode = AlarmCode(0x50);
    /// J1 drive alarm; then J1 overflow, J1 following error, and the same
    /// three for J2..J4 up to 0x6B.
    pub const DRIVE_ALARM_J1: AlarmCode = AlarmCode(0x60);
    pub const INVALID_PARAM: AlarmCode = AlarmCode(0x6C);

    /// The name of a known code.
    pub fn name(self) -> Option<&'static str> {
        let name = match self.0 {
            0x00 => "reset",
            0x01 => "undefined instruction",
            0x02 => "file system error",
            0x03 => "MCU-FPGA communication error",
            0x04 => "angle sensor error",
            0x10 => "plan: singularity",
            0x11 => "plan: inverse calculation failed (target out of workspace)",
            0x12 => "plan: joint limit",
            0x13 => "plan: repeated point",
            0x14 => "plan: bad arc parameter",
            0x15 => "plan: bad jump parameter",
            0x20 => "motion: singularity",
            0x21 => "motion: inverse calculation failed",
            0x22 => "motion: joint limit",
            0x30..=0x33 => [
                "overspeed J1",
                "overspeed J2",
                "overspeed J3",
                "overspeed J4",
            ][usize::from(self.0 - 0x30)],
            0x40..=0x47 => [
                "limit J1+",
                "limit J1-",
                "limit J2+",
                "limit J2-",
                "limit J3+",
                "limit J3-",
                "limit J4+",
                "limit J4-",
            ][usize::from(self.0 - 0x40)],
            0x48 => "limit parallelogram+",
            0x49 => "limit parallelogram-",
            0x50..=0x53 => [
                "lost step J1",
                "lost step J2",
                "lost step J3",
                "lost step J4",
            ][usize::from(self.0 - 0x50)],
            0x60..=0x6B => NAMES_60[usize::from(self.0 - 0x60)],
            0x6C => "invalid parameter",
            _ => return None,
        };
        Some(name)
    }
}

/// 0x60..=0x6B: three alarms per axis.
const NAMES_60: [&str; 12] = [
    "J1 drive alarm",
    "J1 overflow",
    "J1 following error",
    "J2 drive alarm",
    "J2 overflow",
    "J2 following error",
    "J3 drive alarm",
    "J3 overflow",
    "J3 following error",
    "J4 drive alarm",
    "J4 overflow",
    "J4 following error",
];

impl fmt::Display for AlarmCode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.name() {
            Some(name) => write!(f, "0x{:02X} {name}", self.0),
            None => write!(f, "0x{:02X} (unnamed)", self.0),
        }
    }
}

/// The set of active alarms, as GetAlarmsState returns it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
pub struct Alarms([u8; ALARM_BYTES]);

impl Alarms {
    pub const fn from_bytes(bytes: [u8; ALARM_BYTES]) -> Alarms {
        Alarms(bytes)
    }

    pub const fn as_bytes(&self) -> &[u8; ALARM_BYTES] {
        &self.0
    }

    pub fn is_empty(&self) -> bool {
        self.0 == [0; ALARM_BYTES]
    }

    /// Whether `code` is active. Codes past 127 never are.
    pub fn contains(&self, code: AlarmCode) -> bool {
        let (byte, bit) = (usize::from(code.0 / 8), code.0 % 8);
        self.0.get(byte).is_some_and(|b| b & (1 << bit) != 0)
    }

    /// Sets `code` (codes past 127 have no bit and are ignored).
    pub fn insert(&mut self, code: AlarmCode) {
        let (byte, bit) = (usize::from(code.0 / 8), code.0 % 8);
        if let Some(b) = self.0.get_mut(byte) {
            *b |= 1 << bit;
        }
    }

    /// The active codes, lowest first.
    pub fn iter(&self) -> impl Iterator<Item = AlarmCode> + '_ {
        (0..(ALARM_BYTES * 8) as u8)
            .map(AlarmCode)
            .filter(|&code| self.contains(code))
    }
}

impl FromIterator<AlarmCode> for Alarms {
    fn from_iter<I: IntoIterator<Item = AlarmCode>>(codes: I) -> Alarms {
        let mut alarms = Alarms::default();
        for code in codes {
            alarms.insert(code);
        }
        alarms
    }
}

impl fmt::Display for Alarms {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.is_empty() {
            return write!(f, "no alarms");
        }
        for (i, code) in self.iter().enumerate() {
            if i > 0 {
                write!(f, ", ")?;
            }
            write!(f, "{code}")?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn test_bit_layout() {
        // 0x11 is byte 2, bit 1; 0x40 is byte 8, bit 0.
        let alarms: Alarms = [AlarmCode::PLAN_INVERSE_CALC, AlarmCode::LIMIT_J1_POS]
            .into_iter()
            .collect();
        let mut expected = [0u8; 16];
        expected[2] = 0x02;
        expected[8] = 0x01;
        assert_eq!(alarms.as_bytes(), &expected);
        assert!(alarms.contains(AlarmCode(0x11)));
        assert!(!alarms.contains(AlarmCode(0x10)));
        assert!(!alarms.contains(AlarmCode(200)));
    }

    #[test]
    fn test_display_names() {
        extern crate std;
        use std::string::ToString;
        let alarms: Alarms = [
            AlarmCode(0x11),
            AlarmCode(0x43),
            AlarmCode(0x65),
            AlarmCode(0x7F),
        ]
        .into_iter()
        .collect();
        assert_eq!(
            alarms.to_string(),
            "0x11 plan: inverse calculation failed (target out of workspace), \
             0x43 limit J2-, 0x65 J2 following error, 0x7F (unnamed)"
        );
        assert_eq!(Alarms::default().to_string(), "no alarms");
    }

    #[test]
    fn test_every_named_range_has_names() {
        for code in (0x30..=0x33)
            .chain(0x40..=0x49)
            .chain(0x50..=0x53)
            .chain(0x60..=0x6C)
        {
            assert!(AlarmCode(code).name().is_some(), "0x{code:02X}");
        }
        assert_eq!(AlarmCode(0x05).name(), None);
    }
}
