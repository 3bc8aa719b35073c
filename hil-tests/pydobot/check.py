"""pydobot 1.3.2, a third-party DOBOT Magician client, against the twin.

Usage: python check.py LINK   (the twin serving on LINK)

It homes, reads the pose, moves, and switches the suction cup, with
pydobot's own framing (0.1 s sleeps, read_all, `current == expected`
polling). pydobot's checksum is wrong when the payload sum mod 256 is 0
or 1; the real arm ignores such frames and so does the twin, so every
frame sent here is checked first to be one pydobot encodes correctly.
"""

import struct
import sys

from pydobot import Dobot
from pydobot.message import Message


def correct(msg):
    """Whether pydobot's checksum for msg is the protocol's."""
    frame = msg.bytes()
    return (sum(frame[3:]) % 256) == 0


def raw(dobot, id_, ctrl, params=b"", wait=False):
    msg = Message()
    msg.id = id_
    msg.ctrl = ctrl
    msg.params = bytearray(params)
    assert correct(msg), "pydobot would send a bad checksum for id %d" % id_
    return dobot._send_command(msg, wait=wait)


def near(a, b, tol=0.05):
    return all(abs(x - y) <= tol for x, y in zip(a, b))


def main():
    link = sys.argv[1]
    # Init: StartExec, Clear, four queued parameter setters, GetPose.
    dobot = Dobot(port=link)

    # pydobot 1.3.2 has no home(): SetHOMECmd (ID 31, queued, u32 reserved).
    raw(dobot, 31, 0x03, struct.pack("<I", 0), wait=True)
    pose = dobot.pose()
    assert near(pose[:3], (259.1, 0.0, -8.5), 0.1), pose
    assert near(pose[4:], (0.0, 45.0, 45.0, 0.0)), pose

    dobot.move_to(220.0, 30.0, 10.0, 0.0, wait=True)
    pose = dobot.pose()
    assert near(pose[:4], (220.0, 30.0, 10.0, 0.0)), pose

    dobot.suck(True)
    state = raw(dobot, 62, 0x00).params
    assert bytes(state) == b"\x01\x01", state
    dobot.suck(False)
    state = raw(dobot, 62, 0x00).params
    assert bytes(state) == b"\x01\x00", state

    dobot.close()
    print("pydobot check passed: homed, pose read, moved, suction on and off")


if __name__ == "__main__":
    main()
