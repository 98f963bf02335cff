"""`boxfish estimate`: run an attitude estimator offline on a user's own IMU log (CSV or MCAP)."""

from __future__ import annotations

import argparse

from groundstation.cli.common import Subparsers, input_file, number_in, output_file
from groundstation.cli.errors import UsageError
from groundstation.cli.parser import print_warning
from groundstation.cli.sim import vehicle_id

ESTIMATORS = ("cf", "vqf", "gyro", "accel")  # = sim.estimator.ESTIMATORS (not imported: start-up cost)
DESCRIPTION = (  # `boxfish estimate --help`: the columns it reads and writes
    "Reads t,gyro_x,gyro_y,gyro_z,accel_x,accel_y,accel_z (s, rad/s, m/s^2, accelerometer as specific force; extra "
    "columns ignored, so the IMU CSV of `boxfish export` works as is) or the tel/imu channel of an .mcap "
    "recording; writes t,qw,qx,qy,qz,roll,pitch,yaw (sensor to world, world z down).")


def run(args: argparse.Namespace) -> int:
    input_file(args.from_path, "--from file")
    output_file(args.out, "--out")
    from groundstation.offline.estimate import EstimateError
    from groundstation.offline.estimate import run as estimate

    try:
        return estimate(args, warn=lambda text: print_warning("estimate", text))
    except EstimateError as e:
        raise UsageError(str(e)) from None


def register(sub: Subparsers) -> None:
    p = sub.add_parser("estimate", help="run an attitude estimator offline on an IMU log (CSV or MCAP)",
                       description=DESCRIPTION)
    p.add_argument("--from", dest="from_path", required=True, metavar="FILE",
                   help="IMU CSV (e.g. from `boxfish export`) or an .mcap recording")
    p.add_argument("--estimator", choices=ESTIMATORS, default="cf",
                   help="cf: the onboard complementary filter (default); vqf: VQF; gyro / accel: baselines")
    p.add_argument("--fs", type=number_in(1.0, 1e5, what="--fs"), default=None, metavar="HZ",
                   help="sample rate in Hz (default: from the t column)")
    p.add_argument("--vehicle", default=None, type=vehicle_id, metavar="VID",
                   help="with an .mcap holding several vehicles: whose IMU to use")
    p.add_argument("--out", required=True, metavar="OUT.csv", help="where to write t,qw,qx,qy,qz,roll,pitch,yaw")
    p.set_defaults(handler=run)
