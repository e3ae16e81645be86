#!/usr/bin/env python3
"""python-can's `slcan` interface as the peer of eodtune's SLCAN code over a pty.

Used by hal/tests/slcan_pycan.rs. Two roles, both with python-can as the host:

  peer    the other end is eodtune's SlcanIo host backend (two hosts on one line: each
          ignores the other's command lines). Send every frame of --frames, then receive
          the same list back.
  device  the other end is eodtune's SlcanDevice (an emulated adapter): it answers the open
          sequence, V and N. Check the version and serial number, send every frame of
          --frames, then receive the same list forwarded by the device.

--frames is a file of lines `III#DDDD..` (hex ID, hex data). The script prints READY once the
bus is open, OK on success, and exits non-zero with a message on stderr on any mismatch or
timeout. Every wait is bounded; a watchdog alarm ends the script after --deadline seconds.
"""

import argparse
import signal
import sys
import time


def fail(msg: str) -> None:
    print(f"slcan_peer: FAIL: {msg}", file=sys.stderr, flush=True)
    sys.exit(1)


try:
    import can
    import can.interfaces.slcan  # noqa: F401
    import serial  # noqa: F401
except ImportError as e:
    print(
        f"slcan_peer: cannot import python-can/pyserial ({e}): "
        "run `pip install -r ci/requirements.txt`",
        file=sys.stderr,
        flush=True,
    )
    sys.exit(3)


def load_frames(path: str) -> list[tuple[int, bytes]]:
    frames = []
    with open(path, encoding="ascii") as f:
        for line in f:
            line = line.strip()
            if not line:
                continue
            ident, _, data = line.partition("#")
            frames.append((int(ident, 16), bytes.fromhex(data)))
    return frames


def receive(bus, n: int, timeout_s: float) -> list[tuple[int, bytes]]:
    got = []
    deadline = time.monotonic() + timeout_s
    while len(got) < n:
        left = deadline - time.monotonic()
        if left <= 0:
            fail(f"received only {len(got)} of {n} frames within {timeout_s} s")
        msg = bus.recv(timeout=min(left, 0.5))
        if msg is None:
            continue
        if msg.is_extended_id or msg.is_remote_frame or msg.is_error_frame:
            fail(f"unexpected frame kind: {msg}")
        got.append((msg.arbitration_id, bytes(msg.data)))
    return got


def compare(expected, got) -> None:
    for i, (e, g) in enumerate(zip(expected, got)):
        if e != g:
            fail(f"frame {i}: expected {e[0]:03X}#{e[1].hex().upper()}, got {g[0]:03X}#{g[1].hex().upper()}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("role", choices=["peer", "device"])
    ap.add_argument("--port", required=True, help="pty path, e.g. /dev/pts/7")
    ap.add_argument("--frames", required=True, help="file of III#DDDD lines")
    ap.add_argument("--recv-timeout", type=float, default=10.0)
    ap.add_argument("--deadline", type=int, default=60, help="hard limit for the whole run, s")
    args = ap.parse_args()

    def on_alarm(_sig, _frame):
        fail(f"overall deadline of {args.deadline} s exceeded")

    signal.signal(signal.SIGALRM, on_alarm)
    signal.alarm(args.deadline)

    frames = load_frames(args.frames)
    # bitrate=1000000 → python-can writes C, S8, an empty line, O, then O again (slcan.py:
    # set_bitrate() reopens, __init__ opens once more).
    try:
        bus = can.Bus(
            interface="slcan",
            channel=args.port,
            bitrate=1000000,
            sleep_after_open=0,
            timeout=0.01,
        )
    except Exception as e:  # noqa: BLE001 - any open failure ends the run with a message
        fail(f"cannot open python-can slcan bus on {args.port}: {e}")
    try:
        if args.role == "device":
            hw_sw = bus.get_version(timeout=2.0)
            if hw_sw != (10, 13):
                fail(f"get_version() = {hw_sw}, expected (10, 13) from V1013")
            sn = bus.get_serial_number(timeout=2.0)
            if sn != "A123":
                fail(f"get_serial_number() = {sn!r}, expected 'A123' from NA123")
        print("READY", flush=True)
        for ident, data in frames:
            bus.send(can.Message(arbitration_id=ident, data=data, is_extended_id=False))
        got = receive(bus, len(frames), args.recv_timeout)
        compare(frames, got)
        print(f"OK {args.role} sent {len(frames)} received {len(got)}", flush=True)
    finally:
        bus.shutdown()


if __name__ == "__main__":
    main()
