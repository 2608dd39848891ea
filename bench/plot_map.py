#!/usr/bin/python3
"""A replay's map as a person looks at it: the optimised trajectory and its loop closures, top
view, axes in metres, a legend, and the figure that matters in the title.

  plot_map.py TRAJECTORY.tum GRAPH.g2o OUT.png "TITLE"

GRAPH.g2o is the backend's export; an edge to one of a node's next two nodes in id order is
odometry (as the g2o reader classifies them), any other a loop closure. Debian's matplotlib
(python3-matplotlib), run by Debian's python3.
"""

import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def read_tum(path):
    xs, ys = [], []
    with open(path) as f:
        for line in f:
            if line.startswith("#") or not line.strip():
                continue
            v = line.split()
            xs.append(float(v[1]))
            ys.append(float(v[2]))
    return xs, ys


def read_g2o(path):
    nodes, edges = {}, []
    with open(path) as f:
        for line in f:
            v = line.split()
            if not v:
                continue
            if v[0] in ("VERTEX_SE2", "VERTEX_SE3:QUAT"):
                nodes[int(v[1])] = (float(v[2]), float(v[3]))
            elif v[0] in ("EDGE_SE2", "EDGE_SE3:QUAT"):
                edges.append((int(v[1]), int(v[2])))
    order = sorted(nodes)
    rank = {node: k for k, node in enumerate(order)}
    loops = [(a, b) for a, b in edges
             if a in rank and b in rank and abs(rank[b] - rank[a]) > 2]
    return nodes, loops


def main(argv):
    if len(argv) != 5:
        print(__doc__, file=sys.stderr)
        return 2
    tum, g2o, out, title = argv[1:]
    xs, ys = read_tum(tum)
    nodes, loops = read_g2o(g2o)
    fig, ax = plt.subplots(figsize=(10, 8), dpi=110)
    for k, (a, b) in enumerate(loops):
        (xa, ya), (xb, yb) = nodes[a], nodes[b]
        ax.plot([xa, xb], [ya, yb], color="tab:green", linewidth=0.5, alpha=0.6,
                label=f"loop closures ({len(loops)}, accepted and rejected)" if k == 0 else None)
    ax.plot(xs, ys, color="tab:red", linewidth=0.8, label=f"optimised trajectory ({len(xs)} scans)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(title)
    ax.grid(True, linewidth=0.3)
    ax.legend(loc="best", fontsize="small")
    fig.tight_layout()
    fig.savefig(out)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
