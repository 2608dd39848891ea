#!/usr/bin/env python3
"""Relaxes a g2o pose graph on a tether-server and plots it before and after (top view,
metres). Usage: relax_g2o.py SERVER GRAPH.g2o PLOT.png [--robust pcm+gnc]

    /usr/bin/python3 examples/python/relax_g2o.py 127.0.0.1:50051 ../shared/data/posegraph/intel.g2o intel.png
"""

import argparse
import os
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import tether  # noqa: E402


def vertex_positions(path):
    """The file's own initial guess: id -> (x, y) of every VERTEX_SE2 / VERTEX_SE3:QUAT line."""
    positions = {}
    with open(path) as f:
        for line in f:
            fields = line.split()
            if fields and fields[0] in ("VERTEX_SE2", "VERTEX_SE3:QUAT"):
                positions[int(fields[1])] = (float(fields[2]), float(fields[3]))
    return positions


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("server")
    parser.add_argument("graph")
    parser.add_argument("plot")
    parser.add_argument("--robust", default="pcm+gnc", choices=["none", "huber", "cauchy", "gnc", "pcm+gnc"])
    args = parser.parse_args()

    name = "example-" + os.path.splitext(os.path.basename(args.graph))[0].replace(" ", "_")
    with tether.Client(args.server) as c:
        c.delete_map(name, allow_missing=True)
        c.import_g2o(name, args.graph)
        summary = c.optimize(name, robust=args.robust)
        ids, T = c.poses(name)
        c.delete_map(name)
    before = vertex_positions(args.graph)
    start = np.array([before[int(i)] for i in ids if int(i) in before])
    after = T[:, :2, 3]
    print(f"{args.graph}: {len(ids)} poses, chi2 {summary.initial_chi2:.6g} -> {summary.final_chi2:.6g} in "
          f"{summary.iterations} iterations ({'converged' if summary.converged else summary.termination}), "
          f"{len(summary.rejected_edges)} edges rejected ({args.robust})")

    fig, ax = plt.subplots(figsize=(8, 8))
    ax.plot(start[:, 0], start[:, 1], color="0.6", linewidth=0.8, label="initial guess (the file's vertices)")
    ax.plot(after[:, 0], after[:, 1], color="tab:red", linewidth=1.0, label=f"relaxed ({args.robust})")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, linewidth=0.3)
    ax.legend(loc="best")
    ax.set_title(f"{os.path.basename(args.graph)}: chi2 {summary.initial_chi2:.3g} -> {summary.final_chi2:.3g}, "
                 f"{len(summary.rejected_edges)} rejected")
    fig.savefig(args.plot, dpi=120, bbox_inches="tight")
    print(f"plot: {args.plot}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
