"""The cross-view network on one camera frame: its pose against the satellite map and the
covariance it claims.

    python examples/network_one_frame.py DRIVE [--frame 100] [--checkpoint checkpoints/cpu-small.pt]

DRIVE needs camera frames (image_02/), calib_cam_to_cam.txt, a satellite map
(satellite/mosaic.png + mosaic.json, or HighlyAccurate tiles) and ground truth (oxts/),
from which the prior is made here by moving the true pose PRIOR_OFFSET away: the network
has to find the way back.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from fusion.frontend import NetworkFrontEnd, NetworkOptions
from sequences.frames import lateral_longitudinal, wrap_angle
from sequences.inspect_drive import drive_datum
from sequences.kitti_raw import open_drive

REPO = Path(__file__).resolve().parents[1]
# Prior error in the vehicle frame: 4 m forward, 3 m to the left, 5 deg counter-clockwise
# (the shipped network searches +-20 m and +-10 deg around its prior).
PRIOR_OFFSET = np.array([4.0, 3.0, np.radians(5.0)])


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("drive")
    parser.add_argument("--frame", type=int, default=0)
    parser.add_argument("--checkpoint", default=str(REPO / "checkpoints" / "cpu-small.pt"))
    args = parser.parse_args(argv)

    drive = open_drive(args.drive)
    datum = drive_datum(drive, drive.path)  # the world frame: ENU about the first OXTS fix
    truth = drive.poses_enu()[args.frame]  # (east m, north m, yaw rad) of the vehicle
    c, s = np.cos(truth[2]), np.sin(truth[2])
    dx, dy, dyaw = PRIOR_OFFSET
    prior = truth + np.array([c * dx - s * dy, s * dx + c * dy, dyaw])

    net = NetworkFrontEnd(Path(args.checkpoint), drive, NetworkOptions(threads=2))
    inputs = net.prepare(args.frame, prior, datum)  # ground image + satellite patch at prior
    if isinstance(inputs, str):  # e.g. the patch leaves the satellite map
        raise SystemExit(f"frame {args.frame} declined: {inputs}")
    result = net.run([inputs], datum)[0]
    if isinstance(result, str):
        raise SystemExit(f"frame {args.frame}: {result}")
    pose, cov_world, score = result  # pose (3,) world; cov (3, 3) over (east, north, yaw)

    lat, lon = lateral_longitudinal(pose[None, :2], truth[None])
    yaw_err_deg = float(np.degrees(wrap_angle(pose[2] - truth[2])))
    sigma = np.sqrt(np.diag(cov_world))
    print(f"prior off by {np.hypot(dx, dy):.1f} m, {np.degrees(dyaw):.1f} deg")
    print(
        f"network: lateral error {lat[0]:+.2f} m, longitudinal {lon[0]:+.2f} m, "
        f"yaw {yaw_err_deg:+.2f} deg, score {score:.2f}"
    )
    print(
        f"claimed 1-sigma: east {sigma[0]:.2f} m, north {sigma[1]:.2f} m, "
        f"yaw {np.degrees(sigma[2]):.2f} deg"
    )
    return {"pose": pose, "cov_world": cov_world, "score": score, "truth": truth}


if __name__ == "__main__":
    main()
