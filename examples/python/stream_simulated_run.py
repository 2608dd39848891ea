#!/usr/bin/env python3
"""Streams a simulated run's scans (a `tether simulate` robot folder) from numpy through a
tether-frontend, with the run's wheel odometry, and prints the ATE of the optimised scan poses
against the run's ground truth. Usage: stream_simulated_run.py FRONTEND RUN/robot_0

    build/cli/tether simulate --preset office --seed 1 --lidar 2d --max-scans 200 -o run
    /usr/bin/python3 examples/python/stream_simulated_run.py 127.0.0.1:50052 run/robot_0
"""

import argparse
import glob
import json
import os
import sys

import numpy as np

import tether

_PLY_TYPES = {"float": "<f4", "float32": "<f4", "double": "<f8", "float64": "<f8", "ushort": "<u2", "uint16": "<u2",
              "uchar": "u1", "uint8": "u1", "int": "<i4", "int32": "<i4", "uint": "<u4", "uint32": "<u4"}


def read_ply(path):
    """A scan as the simulator writes it: binary little-endian vertices, the stamp in a
    'comment stamp_ns' line. Returns (stamp_ns, (n, 3) float32 points)."""
    with open(path, "rb") as f:
        data = f.read()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    stamp_ns, count, fields = 0, 0, []
    for line in data[:end].decode().splitlines():
        words = line.split()
        if words[:2] == ["comment", "stamp_ns"]:
            stamp_ns = int(words[2])
        elif words[:2] == ["element", "vertex"]:
            count = int(words[2])
        elif words and words[0] == "property":
            fields.append((words[2], _PLY_TYPES[words[1]]))
    vertices = np.frombuffer(data, dtype=np.dtype(fields), count=count, offset=end)
    return stamp_ns, np.stack([vertices["x"], vertices["y"], vertices["z"]], axis=1).astype(np.float32)


def pose_matrix(x, y, z, qx, qy, qz, qw):
    """A translation and a unit quaternion as a 4x4 matrix."""
    s = 2.0 / (qx * qx + qy * qy + qz * qz + qw * qw)
    T = np.eye(4)
    T[:3, :3] = [[1 - s * (qy * qy + qz * qz), s * (qx * qy - qz * qw), s * (qx * qz + qy * qw)],
                 [s * (qx * qy + qz * qw), 1 - s * (qx * qx + qz * qz), s * (qy * qz - qx * qw)],
                 [s * (qx * qz - qy * qw), s * (qy * qz + qx * qw), 1 - s * (qx * qx + qy * qy)]]
    T[:3, 3] = [x, y, z]
    return T


def read_tum(path):
    """stamp (s, to the microsecond) -> 4x4 pose, from a TUM file."""
    poses = {}
    with open(path) as f:
        for line in f:
            if line.strip() and not line.startswith("#"):
                t, *pose = map(float, line.split())
                poses[round(t, 6)] = pose_matrix(*pose)
    return poses


def ate(estimate, truth):
    """Translation RMSE after the least-squares rigid alignment (Umeyama, no scale) of the
    estimate's positions (n, 3) to the truth's."""
    mu_e, mu_t = estimate.mean(axis=0), truth.mean(axis=0)
    U, _, Vt = np.linalg.svd((truth - mu_t).T @ (estimate - mu_e))
    D = np.eye(3)
    D[2, 2] = np.sign(np.linalg.det(U @ Vt))
    R = U @ D @ Vt
    aligned = (R @ (estimate - mu_e).T).T + mu_t
    return float(np.sqrt(np.mean(np.sum((aligned - truth) ** 2, axis=1))))


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("frontend")
    parser.add_argument("robot_folder")
    parser.add_argument("--map", default="python-example")
    args = parser.parse_args()

    with open(os.path.join(args.robot_folder, "meta.json")) as f:
        meta = json.load(f)
    planar = meta.get("sensor", {}).get("type") == "lidar_2d"
    e = meta["T_base_sensor"]
    T_base_sensor = pose_matrix(e["x"], e["y"], e["z"], e["qx"], e["qy"], e["qz"], e["qw"])
    odometry = read_tum(os.path.join(args.robot_folder, "odometry.tum"))
    truth = read_tum(os.path.join(args.robot_folder, "groundtruth.tum"))
    scans = sorted(glob.glob(os.path.join(args.robot_folder, "scans", "*.ply")))
    trajectory = os.path.basename(os.path.normpath(args.robot_folder))

    with tether.FrontendClient(args.frontend) as f:
        for k, path in enumerate(scans):
            stamp_ns, points = read_ply(path)
            f.submit_scan(args.map, trajectory, scan_id=k, stamp_ns=stamp_ns, points=points, planar=planar,
                          T_odom_base=odometry.get(round(stamp_ns * 1e-9, 6)), T_base_sensor=T_base_sensor)
        flushed = f.flush(args.map)
        ids, T, stamps = f.scan_poses(args.map, trajectory)
    matched = [(T[i][:3, 3], truth[round(s * 1e-9, 6)][:3, 3]) for i, s in enumerate(stamps)
               if round(s * 1e-9, 6) in truth]
    estimate = np.array([m[0] for m in matched])
    reference = np.array([m[1] for m in matched])
    print(f"{len(scans)} scans of {args.robot_folder} through the frontend; {flushed.nodes_delivered} keyframes "
          f"delivered, relaxed: {flushed.optimized}; ATE {ate(estimate, reference):.4f} m over {len(matched)} poses")
    return 0


if __name__ == "__main__":
    sys.exit(main())
