#!/usr/bin/env python3
"""Decode a candump-format log with docs/protocol.dbc using standard tools, and check values.

Proves that third-party tools (python-can's candump log reader, cantools with the project's
DBC) decode eodtune logs to the same physical values eodtune put in.

Usage:
    dbc_check.py LOG [EXPECTED_JSON] [--dbc PATH]

LOG is a candump log (`(1700000000.000000) can0 020#0102030405060708` per line).
EXPECTED_JSON (default: LOG with `.json` appended) holds, in log order, one entry per frame:

    {"frames": [{"message": "SENS_AZ", "signals": {"tick": 5, "gyro_fine": 0.1},
                 "tolerance": {"gyro_fine": 1e-4}}, ...]}

A signal is checked within half an LSB of its DBC scale (plus 1e-9) unless the entry gives a
`tolerance` for it. Exits 0 when every frame and signal matches, 1 on any mismatch, 2 on bad
usage or when the log does not load.
"""

import argparse
import json
import os
import sys

try:
    import can
    import cantools
except ImportError as e:  # pragma: no cover - exercised by the Rust test's message
    sys.stderr.write(f"missing python package ({e}); run: pip install -r ci/requirements.txt\n")
    sys.exit(3)

HERE = os.path.dirname(os.path.abspath(__file__))
DEFAULT_DBC = os.path.normpath(os.path.join(HERE, "..", "..", "docs", "protocol.dbc"))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("log")
    ap.add_argument("expected", nargs="?")
    ap.add_argument("--dbc", default=DEFAULT_DBC)
    args = ap.parse_args()
    expected_path = args.expected or args.log + ".json"

    db = cantools.database.load_file(args.dbc, strict=True)
    with open(expected_path, encoding="utf-8") as f:
        expected = json.load(f)["frames"]

    # python-can picks its candump ("canutils") reader from the .log suffix; use it directly
    # so any file name works.
    frames = list(can.CanutilsLogReader(args.log))
    if len(frames) != len(expected):
        print(f"FAIL: log has {len(frames)} frames, expected {len(expected)}")
        return 1

    failures = 0
    checked = 0
    for i, (msg, exp) in enumerate(zip(frames, expected)):
        dbc_msg = db.get_message_by_frame_id(msg.arbitration_id)
        if dbc_msg.name != exp["message"]:
            print(f"FAIL frame {i}: id {msg.arbitration_id:#05x} is {dbc_msg.name}, "
                  f"expected {exp['message']}")
            failures += 1
            continue
        decoded = dbc_msg.decode(bytes(msg.data), decode_choices=False, scaling=True)
        tolerances = exp.get("tolerance", {})
        for name, want in exp["signals"].items():
            sig = dbc_msg.get_signal_by_name(name)
            tol = tolerances.get(name, abs(sig.scale) / 2 + 1e-9)
            got = decoded[name]
            checked += 1
            if abs(float(got) - float(want)) > tol:
                print(f"FAIL frame {i} {dbc_msg.name}.{name}: decoded {got!r}, "
                      f"expected {want!r} +/- {tol:g}")
                failures += 1

    if failures:
        print(f"FAIL: {failures} mismatches in {len(frames)} frames")
        return 1
    print(f"OK: {len(frames)} frames, {checked} signals decoded by cantools "
          f"{cantools.__version__} / python-can {can.__version__} match")
    return 0


if __name__ == "__main__":
    sys.exit(main())
