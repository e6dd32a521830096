"""Conformance of `sunline stage-emulator` with an independent GCS client: PI's pipython.

pipython (PyPI, PI's proprietary licence) is a test tool here, installed by .ci/run, never
vendored. Over TCP and over a pty, it must: detect a GCS 2 device, switch the servos on,
reference, move both axes, read POS? and ONT?, and get GCS error 5 for a move on an
unreferenced axis.

    python3 ci/check_pipython.py target/release/sunline
"""

import subprocess
import sys
import time

from pipython import GCSDevice, GCSError, gcserror
from pipython.pidevice.interfaces.piserial import PISerial
from pipython.pidevice.interfaces.pisocket import PISocket
from pipython.pidevice.gcs2.gcs2device import GCS2Device


def start(sunline, *args):
    p = subprocess.Popen([sunline, "stage-emulator", "--gcs", "--speedup", "50", *args],
                         stdout=subprocess.PIPE, text=True)
    line = p.stdout.readline().strip()
    if not line:
        p.kill()
        sys.exit(f"the emulator printed nothing ({args})")
    print(line)
    return p, line.rsplit(" ", 1)[-1]


def exercise(gateway, label):
    with GCSDevice(gateway=gateway) as dev:
        assert isinstance(dev.gcsdevice, GCS2Device), type(dev.gcsdevice)
        idn = dev.qIDN().strip()
        axes = dev.axes
        assert axes == ["1", "2"], axes
        # A move before referencing: GCS error 5.
        dev.SVO({"1": True, "2": True})
        try:
            dev.MOV("1", 1.0)
        except GCSError as e:
            assert e.val == gcserror.E5_PI_CNTR_MOVE_WITHOUT_REF_OR_NO_SERVO, e
            code5 = e.val
        else:
            sys.exit(f"{label}: a move on an unreferenced axis raised nothing")
        assert dev.qSVO() == {"1": True, "2": True}
        dev.FRF(["1", "2"])
        t0 = time.time()
        while not all(dev.qFRF(["1", "2"]).values()):
            assert time.time() - t0 < 20, "reference timed out"
            time.sleep(0.02)
        dev.MOV({"1": 12.5, "2": -3.25})
        t0 = time.time()
        while not all(dev.qONT(["1", "2"]).values()):
            assert time.time() - t0 < 20, "move timed out"
            time.sleep(0.02)
        pos = dev.qPOS()
        assert abs(pos["1"] - 12.5) < 0.006 and abs(pos["2"] + 3.25) < 0.006, pos
        assert dev.qTMN()["1"] == -170.0 and dev.qTMX()["2"] == 170.0
        try:
            dev.MOV("1", 200.0)
        except GCSError as e:
            assert e.val == gcserror.E7_PI_CNTR_POS_OUT_OF_LIMITS, e
        else:
            sys.exit(f"{label}: a move past the limit raised nothing")
        moving = dev.IsMoving()
        assert moving == {"1": False, "2": False}, moving
        print(f"{label}: {idn}; axes {axes}; error {code5} before referencing; "
              f"POS? {pos}; ONT? {dev.qONT()}; #5 {moving}")


def main():
    sunline = sys.argv[1]
    p, addr = start(sunline, "--tcp", "127.0.0.1:0")
    try:
        host, port = addr.rsplit(":", 1)
        # GCSDevice closes its gateway on exit (closing it twice raises in pipython 2.11).
        exercise(PISocket(host=host, port=int(port)), "tcp")
    finally:
        p.kill()
    p, path = start(sunline, "--pty")
    try:
        exercise(PISerial(port=path, baudrate=115200), "pty")
    finally:
        p.kill()
    print("pipython: conformance over TCP and pty passed")


if __name__ == "__main__":
    main()
