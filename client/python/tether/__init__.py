"""Tether's Python client: the pose-graph server (`Client`) and the frontend
(`FrontendClient`) over gRPC.

    import tether
    c = tether.Client("127.0.0.1:50051")
    c.create_map("lab")
    c.import_g2o("lab", "graph.g2o")
    s = c.optimize("lab", robust="pcm+gnc")     # s.final_chi2, s.iterations, s.converged, s.rejected_edges
    ids, T = c.poses("lab")                     # numpy: ids (N,), T (N, 4, 4) in the map frame
    c.export("lab", "out.g2o", format="g2o")    # g2o | tum | kitti | open3d
    f = tether.FrontendClient("127.0.0.1:50052")
    r = f.submit_scan("lab", "robot_0", scan_id=0, stamp_ns=t, points=xyz)   # (n, 3) float32
    f.flush("lab")                              # delivered to the server and relaxed
    ids, T, stamps = f.scan_poses("lab", "robot_0")

Every failed call raises `tether.Error`, carrying the gRPC status code's name and the server's
message. The message stubs are generated at build time from proto/tether/v1 (build/python).
"""

from __future__ import annotations

import dataclasses
import os
import queue
import threading
from typing import Dict, Iterator, List, Optional, Sequence, Tuple

import grpc
import numpy as np

from tether.v1 import frontend_pb2 as fe
from tether.v1 import frontend_pb2_grpc as fe_grpc
from tether.v1 import pose_graph_pb2 as pb
from tether.v1 import pose_graph_pb2_grpc as pb_grpc

__all__ = ["Client", "Error", "FlushResult", "FrontendClient", "MapInfo", "OptimizeSummary", "PoseUpdate",
           "ScanResult"]

_ROBUST = {
    "none": pb.ROBUST_MODE_NONE,
    "huber": pb.ROBUST_MODE_HUBER,
    "cauchy": pb.ROBUST_MODE_CAUCHY,
    "gnc": pb.ROBUST_MODE_GNC,
    "pcm+gnc": pb.ROBUST_MODE_PCM_GNC,
}
_EXPORT = {
    "g2o": pb.EXPORT_FORMAT_G2O,
    "tum": pb.EXPORT_FORMAT_TUM,
    "kitti": pb.EXPORT_FORMAT_KITTI,
    "open3d": pb.EXPORT_FORMAT_OPEN3D,
}
# Files are streamed in pieces of this size, as the CLI streams them.
_CHUNK_BYTES = 1 << 20


class Error(Exception):
    """A call the server (or the channel) refused: `code` is the gRPC status code's name
    ("NOT_FOUND", "PERMISSION_DENIED", ...), `message` the server's reason."""

    def __init__(self, code: str, message: str):
        super().__init__(f"{code}: {message}")
        self.code = code
        self.message = message


def _raise(e: grpc.RpcError) -> "NoReturn":  # noqa: F821
    code = e.code().name if e.code() is not None else "UNKNOWN"
    raise Error(code, e.details() or "") from None


@dataclasses.dataclass
class MapInfo:
    name: str
    revision: int
    node_count: int
    edge_count: int
    optimized_revision: int
    trajectories: List[str]


@dataclasses.dataclass
class OptimizeSummary:
    revision: int
    initial_chi2: float
    final_chi2: float
    inlier_chi2: float
    iterations: int
    seconds: float
    converged: bool
    termination: str
    rejected_edges: List[int]  # edge ids judged outliers (robust modes)


@dataclasses.dataclass
class PoseUpdate:
    sequence: int
    cause: str  # composed | solved | snapshot
    map_revision: int
    solved_revision: int
    ids: np.ndarray  # (N,) uint64: the nodes that changed (all of them in a snapshot)
    T: np.ndarray    # (N, 4, 4) their poses in the map frame
    anchors: Dict[str, np.ndarray]  # trajectory -> T_map_odom (4, 4): its odometry frame in the map


def _matrix(pose) -> np.ndarray:
    """A Pose message (x y z qx qy qz qw) as a 4x4 homogeneous matrix."""
    x, y, z, w = pose.qx, pose.qy, pose.qz, pose.qw
    n = x * x + y * y + z * z + w * w
    s = 2.0 / n if n > 0 else 0.0
    T = np.eye(4)
    T[:3, :3] = [
        [1 - s * (y * y + z * z), s * (x * y - z * w), s * (x * z + y * w)],
        [s * (x * y + z * w), 1 - s * (x * x + z * z), s * (y * z - x * w)],
        [s * (x * z - y * w), s * (y * z + x * w), 1 - s * (x * x + y * y)],
    ]
    T[:3, 3] = [pose.x, pose.y, pose.z]
    return T


def _poses(entries) -> Tuple[np.ndarray, np.ndarray]:
    ids = np.array([e.id for e in entries], dtype=np.uint64)
    T = np.array([_matrix(e.T_map_node) for e in entries]).reshape(len(ids), 4, 4)
    return ids, T


def _channel(target: str, tls_ca: Optional[str], token_file: Optional[str]):
    """A channel to `target` (TLS when `tls_ca` is given) and the metadata every call sends."""
    metadata: Sequence[Tuple[str, str]] = ()
    if token_file is not None:
        with open(token_file) as f:
            metadata = (("authorization", "Bearer " + f.readline().strip()),)
    if tls_ca is not None:
        with open(tls_ca, "rb") as f:
            credentials = grpc.ssl_channel_credentials(root_certificates=f.read())
        return grpc.secure_channel(target, credentials), metadata
    return grpc.insecure_channel(target), metadata


class Client:
    """The pose-graph server (tether-server). `target` is HOST:PORT. With `tls_ca` (a PEM file)
    the channel is TLS, verified against it; `token_file` holds a bearer token sent with every
    call (its first line; the server's access policy), as the CLI's --tls-ca and --token-file."""

    def __init__(self, target: str, tls_ca: Optional[str] = None, token_file: Optional[str] = None,
                 timeout_s: float = 60.0):
        self._timeout_s = timeout_s
        self._channel, self._metadata = _channel(target, tls_ca, token_file)
        self._stub = pb_grpc.PoseGraphStub(self._channel)

    def close(self) -> None:
        self._channel.close()

    def __enter__(self) -> "Client":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _call(self, method, request, timeout_s: Optional[float] = None):
        try:
            return method(request, timeout=timeout_s or self._timeout_s, metadata=self._metadata)
        except grpc.RpcError as e:
            _raise(e)

    # Maps ------------------------------------------------------------------------------

    def create_map(self, name: str, live: bool = False, live_robust: str = "none") -> bool:
        """Creates map `name` (a retry is harmless); `live` relaxes it in the background after
        each write. Whether it was created (False: it existed)."""
        request = pb.CreateMapRequest(name=name)
        if live:
            request.settings.live.enabled = True
            request.settings.live.robust = _ROBUST[live_robust]
        return self._call(self._stub.CreateMap, request).created

    def list_maps(self) -> List[MapInfo]:
        """The maps the caller may read."""
        response = self._call(self._stub.ListMaps, pb.ListMapsRequest())
        return [MapInfo(m.name, m.revision, m.node_count, m.edge_count, m.optimized_revision,
                        [t.name for t in m.trajectories]) for m in response.maps]

    def delete_map(self, name: str, allow_missing: bool = False) -> None:
        """Deletes map `name` and everything in it."""
        self._call(self._stub.DeleteMap, pb.DeleteMapRequest(name=name, allow_missing=allow_missing))

    # Graphs ----------------------------------------------------------------------------

    def import_g2o(self, map: str, path: str, trajectory: str = "", repair_information: bool = False) -> int:
        """Streams a g2o file into `map` (created if missing); the map's revision after it."""
        size = os.path.getsize(path)

        def requests() -> Iterator[pb.ImportGraphRequest]:
            yield pb.ImportGraphRequest(options=pb.ImportOptions(
                map=map, trajectory=trajectory, create_map=True, repair_information=repair_information))
            with open(path, "rb") as f:
                while True:
                    chunk = f.read(_CHUNK_BYTES)
                    if not chunk:
                        break
                    yield pb.ImportGraphRequest(chunk=chunk)

        # A deadline that grows with the file: a large graph takes its time to stream.
        return self._call(self._stub.ImportGraph, requests(), self._timeout_s + size / 1e6).revision

    def optimize(self, map: str, robust: str = "none", max_iterations: int = 0,
                 timeout_s: float = 600.0) -> OptimizeSummary:
        """Relaxes `map` on the server: robust is none | huber | cauchy | gnc | pcm+gnc."""
        if robust not in _ROBUST:
            raise ValueError(f"robust must be one of {', '.join(_ROBUST)}")
        s = self._call(self._stub.Optimize, pb.OptimizeRequest(
            map=map, robust=_ROBUST[robust], max_iterations=max_iterations), timeout_s).summary
        return OptimizeSummary(s.revision, s.initial_chi2, s.final_chi2, s.inlier_chi2, s.iterations, s.seconds,
                               s.converged, s.termination, list(s.rejected_edge_ids))

    def poses(self, map: str, trajectory: str = "") -> Tuple[np.ndarray, np.ndarray]:
        """The latest pose of every node (of one trajectory, or all): ids (N,) and T (N, 4, 4),
        read page by page."""
        entries = []
        token = ""
        while True:
            response = self._call(self._stub.GetPoses, pb.GetPosesRequest(map=map, trajectory=trajectory,
                                                                          page_token=token))
            entries.extend(response.poses)
            token = response.next_page_token
            if not token:
                return _poses(entries)

    def export(self, map: str, path: str, format: str = "g2o", trajectory: str = "") -> int:
        """Writes the graph (g2o, open3d) or a trajectory (tum, kitti) to `path`; the revision
        of the poses written."""
        if format not in _EXPORT:
            raise ValueError(f"format must be one of {', '.join(_EXPORT)}")
        revision = 0
        try:
            stream = self._stub.ExportGraph(pb.ExportGraphRequest(map=map, format=_EXPORT[format],
                                                                  trajectory=trajectory),
                                            timeout=self._timeout_s, metadata=self._metadata)
            with open(path + ".partial", "wb") as f:
                for response in stream:
                    revision = response.revision
                    f.write(response.chunk)
        except grpc.RpcError as e:
            if os.path.exists(path + ".partial"):
                os.remove(path + ".partial")
            _raise(e)
        os.replace(path + ".partial", path)
        return revision

    def watch_poses(self, map: str, trajectory: str = "") -> Iterator[PoseUpdate]:
        """The map's pose updates as they happen, a snapshot first. Ends (StopIteration) when the
        map is deleted or the server goes down; break out of the loop to stop watching."""
        stream = self._stub.WatchPoses(pb.WatchPosesRequest(map=map, trajectory=trajectory),
                                       metadata=self._metadata)
        causes = {pb.PoseUpdate.CAUSE_COMPOSED: "composed", pb.PoseUpdate.CAUSE_SOLVED: "solved",
                  pb.PoseUpdate.CAUSE_SNAPSHOT: "snapshot"}
        received = 0
        try:
            for u in stream:
                received += 1
                ids, T = _poses(u.poses)
                anchors = {a.trajectory: _matrix(a.T_map_odom) for a in u.anchors}
                yield PoseUpdate(u.sequence, causes.get(u.cause, "unknown"), u.map_revision, u.solved_revision, ids, T,
                                 anchors)
        except grpc.RpcError as e:
            # After the snapshot, the map's deletion or the server's shutdown ends the watch; a
            # map that never existed (nothing received) is an error.
            ended = e.code() in (grpc.StatusCode.NOT_FOUND, grpc.StatusCode.UNAVAILABLE, grpc.StatusCode.CANCELLED)
            if ended and received > 0:
                return
            _raise(e)
        finally:
            stream.cancel()


def _pose_message(T: np.ndarray, out) -> None:
    """A 4x4 homogeneous matrix into a Pose message (x y z qx qy qz qw)."""
    R = np.asarray(T, dtype=float)[:3, :3]
    t = np.asarray(T, dtype=float)[:3, 3]
    # The quaternion of R (Shepperd's method: the largest of w, x, y, z first).
    trace = R[0, 0] + R[1, 1] + R[2, 2]
    candidates = [trace, R[0, 0], R[1, 1], R[2, 2]]
    k = int(np.argmax(candidates))
    if k == 0:
        w = 0.5 * np.sqrt(1.0 + trace)
        x, y, z = (R[2, 1] - R[1, 2]) / (4 * w), (R[0, 2] - R[2, 0]) / (4 * w), (R[1, 0] - R[0, 1]) / (4 * w)
    elif k == 1:
        x = 0.5 * np.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        w, y, z = (R[2, 1] - R[1, 2]) / (4 * x), (R[0, 1] + R[1, 0]) / (4 * x), (R[0, 2] + R[2, 0]) / (4 * x)
    elif k == 2:
        y = 0.5 * np.sqrt(1.0 - R[0, 0] + R[1, 1] - R[2, 2])
        w, x, z = (R[0, 2] - R[2, 0]) / (4 * y), (R[0, 1] + R[1, 0]) / (4 * y), (R[1, 2] + R[2, 1]) / (4 * y)
    else:
        z = 0.5 * np.sqrt(1.0 - R[0, 0] - R[1, 1] + R[2, 2])
        w, x, y = (R[1, 0] - R[0, 1]) / (4 * z), (R[0, 2] + R[2, 0]) / (4 * z), (R[1, 2] + R[2, 1]) / (4 * z)
    out.x, out.y, out.z = float(t[0]), float(t[1]), float(t[2])
    out.qx, out.qy, out.qz, out.qw = float(x), float(y), float(z), float(w)


@dataclasses.dataclass
class ScanResult:
    scan_id: int
    T_map_base: np.ndarray  # (4, 4): the frontend's odometry estimate at the scan
    keyframe_node_id: int
    new_keyframe: bool
    already_processed: bool  # a resent scan: the stored answer
    loop_closures: int       # candidates checked from this scan's keyframe
    loops_verified: int


@dataclasses.dataclass
class FlushResult:
    nodes_delivered: int
    edges_delivered: int
    optimized: bool
    revision: int
    final_chi2: float
    rejected_edges: List[int]


class _ScanStream:
    """One StreamScans call of a trajectory: each scan sent, its answer read back in order."""

    def __init__(self, stub, metadata):
        self._requests: "queue.Queue" = queue.Queue()
        self._results = stub.StreamScans(iter(self._requests.get, None), metadata=metadata)

    def submit(self, scan):
        self._requests.put(scan)
        try:
            return next(self._results)
        except grpc.RpcError as e:
            _raise(e)
        except StopIteration:
            raise Error("UNAVAILABLE", "the frontend ended the scan stream") from None

    def close(self) -> None:
        self._requests.put(None)  # half-close; then read to the stream's end
        try:
            for _ in self._results:
                pass
        except grpc.RpcError:
            pass


class FrontendClient:
    """The frontend (tether-frontend): scans in, registered and loop-closed, their optimised
    poses out. Each trajectory's scans go over one StreamScans call, opened by its first scan
    and closed by flush() or close(); a refused scan raises and ends that call (the next scan
    opens another). TLS and tokens as Client."""

    def __init__(self, target: str, tls_ca: Optional[str] = None, token_file: Optional[str] = None,
                 timeout_s: float = 60.0):
        self._timeout_s = timeout_s
        self._channel, self._metadata = _channel(target, tls_ca, token_file)
        self._stub = fe_grpc.FrontendStub(self._channel)
        self._streams = {}
        self._lock = threading.Lock()

    def close(self) -> None:
        for key in list(self._streams):
            self._close_stream(key)
        self._channel.close()

    def _close_stream(self, key) -> None:
        with self._lock:
            stream = self._streams.pop(key, None)
        if stream is not None:
            stream.close()

    def __enter__(self) -> "FrontendClient":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def submit_scan(self, map: str, trajectory: str, scan_id: int, stamp_ns: int, points: np.ndarray,
                    planar: bool = False, T_odom_base: Optional[np.ndarray] = None,
                    T_base_sensor: Optional[np.ndarray] = None) -> ScanResult:
        """Registers one scan: `points` (n, 3) in the sensor frame (float32), `scan_id`
        increasing per trajectory, `T_odom_base` (4, 4) the wheel odometry at the scan if the
        robot has it, `T_base_sensor` the sensor's mount (fixed per trajectory)."""
        xyz = np.ascontiguousarray(points, dtype=np.float32)
        if xyz.ndim != 2 or xyz.shape[1] != 3:
            raise ValueError("points must be an (n, 3) array")
        scan = fe.Scan(map=map, trajectory=trajectory, scan_id=scan_id, stamp_ns=stamp_ns, planar=planar)
        scan.points.data = xyz.tobytes()
        scan.points.point_count = xyz.shape[0]
        if T_odom_base is not None:
            scan.has_odometry = True
            _pose_message(T_odom_base, scan.T_odom_base)
        if T_base_sensor is not None:
            _pose_message(T_base_sensor, scan.T_base_sensor)
        key = (map, trajectory)
        with self._lock:
            stream = self._streams.get(key)
            if stream is None:
                stream = self._streams[key] = _ScanStream(self._stub, self._metadata)
        try:
            r = stream.submit(scan)
        except Error:
            with self._lock:
                self._streams.pop(key, None)  # the call is over
            raise
        return ScanResult(r.scan_id, _matrix(r.T_map_base), r.keyframe_node_id, r.new_keyframe, r.already_processed,
                          len(r.loop_closures), sum(1 for l in r.loop_closures if l.verified))

    def flush(self, map: str, optimize: bool = True, timeout_s: float = 120.0) -> FlushResult:
        """Ends the map's scan streams, has everything the frontend holds of `map` delivered to
        the server and (unless told not to) the map relaxed there, robustly."""
        for key in [k for k in self._streams if k[0] == map]:
            self._close_stream(key)
        try:
            r = self._stub.Flush(fe.FlushRequest(map=map, optimize=optimize, timeout_s=timeout_s),
                                 timeout=timeout_s + 60, metadata=self._metadata)
        except grpc.RpcError as e:
            _raise(e)
        return FlushResult(r.nodes_delivered, r.edges_delivered, r.optimized, r.revision, r.final_chi2,
                           list(r.rejected_edge_ids))

    def scan_poses(self, map: str, trajectory: str) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Every scan's pose, from its keyframe's latest (optimised) pose: scan ids (N,), T
        (N, 4, 4) and stamps in ns (N,)."""
        try:
            r = self._stub.GetScanPoses(fe.GetScanPosesRequest(map=map, trajectory=trajectory),
                                        timeout=self._timeout_s, metadata=self._metadata)
        except grpc.RpcError as e:
            _raise(e)
        ids = np.array([p.scan_id for p in r.poses], dtype=np.uint64)
        T = np.array([_matrix(p.T_map_base) for p in r.poses]).reshape(len(ids), 4, 4)
        stamps = np.array([p.stamp_ns for p in r.poses], dtype=np.int64)
        return ids, T, stamps
