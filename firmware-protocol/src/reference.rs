//! The reference frames of the protocol fact sheet (§7): bytes produced by
//! pydobot 1.3.2's own `Message.bytes()`, one frame from the Dobot forum and
//! one constructed reply, each with the typed message it must decode to.
//! The crate's tests and `pickcell dobot demo` check them byte for byte.
use crate::params::{EndEffectorState, PtpCmd, PtpCommonParams, PtpJumpParams, PtpMode};
use crate::{Command, CommandId, Reply, Request};

/// What a reference frame decodes to.
#[derive(Clone, Debug, PartialEq)]
pub enum Message {
    Request(Request),
    Reply(Reply),
}

#[derive(Clone, Debug, PartialEq)]
pub struct Vector {
    pub name: &'static str,
    pub bytes: &'static [u8],
    pub message: Message,
}

const fn queued(command: Command) -> Message {
    Message::Request(Request {
        command,
        queued: true,
    })
}

const fn immediate(command: Command) -> Message {
    Message::Request(Request {
        command,
        queued: false,
    })
}

const fn ptp(mode: PtpMode, x: f32, z: f32) -> Command {
    Command::Ptp(PtpCmd {
        mode,
        x,
        y: 0.0,
        z,
        r: 0.0,
    })
}

const fn suction(on: bool) -> Command {
    Command::SetSuctionCup(EndEffectorState {
        enable_ctrl: true,
        on,
    })
}

/// Every reference frame, in the order of the fact sheet's table.
pub const VECTORS: [Vector; 15] = [
    Vector {
        name: "SetPTPCmd MOVJ_XYZ x=200 y=0 z=50 r=0",
        bytes: &[
            0xAA, 0xAA, 0x13, 0x54, 0x03, 0x01, 0x00, 0x00, 0x48, 0x43, 0x00, 0x00, 0x00, 0x00,
            0x00, 0x00, 0x48, 0x42, 0x00, 0x00, 0x00, 0x00, 0x93,
        ],
        message: queued(ptp(PtpMode::MovjXyz, 200.0, 50.0)),
    },
    Vector {
        name: "move_to() (MOVL_XYZ)",
        bytes: &[
            0xAA, 0xAA, 0x13, 0x54, 0x03, 0x02, 0x00, 0x00, 0x48, 0x43, 0x00, 0x00, 0x00, 0x00,
            0x00, 0x00, 0x48, 0x42, 0x00, 0x00, 0x00, 0x00, 0x92,
        ],
        message: queued(ptp(PtpMode::MovlXyz, 200.0, 50.0)),
    },
    Vector {
        name: "GetPose",
        bytes: &[0xAA, 0xAA, 0x02, 0x0A, 0x00, 0xF6],
        message: immediate(Command::GetPose),
    },
    Vector {
        name: "SuctionCup on",
        bytes: &[0xAA, 0xAA, 0x04, 0x3E, 0x03, 0x01, 0x01, 0xBD],
        message: queued(suction(true)),
    },
    Vector {
        name: "SuctionCup off",
        bytes: &[0xAA, 0xAA, 0x04, 0x3E, 0x03, 0x01, 0x00, 0xBE],
        message: queued(suction(false)),
    },
    Vector {
        name: "StartExec",
        bytes: &[0xAA, 0xAA, 0x02, 0xF0, 0x01, 0x0F],
        message: immediate(Command::QueueStart),
    },
    Vector {
        name: "Clear",
        bytes: &[0xAA, 0xAA, 0x02, 0xF5, 0x01, 0x0A],
        message: immediate(Command::QueueClear),
    },
    Vector {
        name: "GetQueuedCmdCurrentIndex",
        bytes: &[0xAA, 0xAA, 0x02, 0xF6, 0x00, 0x0A],
        message: immediate(Command::GetQueueCurrentIndex),
    },
    Vector {
        name: "GetAlarmsState",
        bytes: &[0xAA, 0xAA, 0x02, 0x14, 0x00, 0xEC],
        message: immediate(Command::GetAlarms),
    },
    Vector {
        name: "ClearAllAlarmsState",
        bytes: &[0xAA, 0xAA, 0x02, 0x14, 0x01, 0xEB],
        message: immediate(Command::ClearAlarms),
    },
    Vector {
        name: "SetPTPCommonParams(100, 100)",
        bytes: &[
            0xAA, 0xAA, 0x0A, 0x53, 0x03, 0x00, 0x00, 0xC8, 0x42, 0x00, 0x00, 0xC8, 0x42, 0x96,
        ],
        message: queued(Command::SetPtpCommonParams(PtpCommonParams {
            velocity_ratio: 100.0,
            acceleration_ratio: 100.0,
        })),
    },
    Vector {
        name: "SetPTPJumpParams(10, 200)",
        bytes: &[
            0xAA, 0xAA, 0x0A, 0x52, 0x03, 0x00, 0x00, 0x20, 0x41, 0x00, 0x00, 0x48, 0x43, 0xBF,
        ],
        message: queued(Command::SetPtpJumpParams(PtpJumpParams {
            jump_height: 10.0,
            z_limit: 200.0,
        })),
    },
    Vector {
        name: "FORUM: SetPTPCmd mode 1 x=250",
        bytes: &[
            0xAA, 0xAA, 0x13, 0x54, 0x03, 0x01, 0x00, 0x00, 0x7A, 0x43, 0x00, 0x00, 0x00, 0x00,
            0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0xEB,
        ],
        message: queued(ptp(PtpMode::MovjXyz, 250.0, 0.0)),
    },
    Vector {
        // pydobot's `% 255` checksum bug would end this frame in 01.
        name: "GetDeviceSN (correct checksum)",
        bytes: &[0xAA, 0xAA, 0x02, 0x00, 0x00, 0x00],
        message: immediate(Command::GetDeviceSn),
    },
    Vector {
        name: "Reply (constructed): SetPTPCmd index 5",
        bytes: &[
            0xAA, 0xAA, 0x0A, 0x54, 0x03, 0x05, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0xA4,
        ],
        message: Message::Reply(Reply::Queued {
            id: CommandId::PtpCmd,
            index: 5,
        }),
    },
];
