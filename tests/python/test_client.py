"""The Python client against a real tether-server (and tether-frontend) on loopback: maps, a
g2o import, a robust solve, poses as numpy, exports, a watch ended by the map's deletion,
refused calls' errors, scans streamed from numpy through the frontend. TETHER_SERVER_BINARY and
TETHER_FRONTEND_BINARY name the services; PYTHONPATH holds build/python."""

import math
import os
import shutil
import subprocess
import tempfile
import threading
import unittest

import numpy as np

import tether


def write_square_loop(path, laps=3, side=4, outlier=False):
    """A planar robot driving `laps` times around a square of `side` poses a side, 1 m apart,
    with drifting odometry and loop closures at every corner it revisits (and, with `outlier`,
    one loop closure 5 m off)."""
    poses = []
    x = y = th = 0.0
    for k in range(4 * side * laps + 1):
        poses.append((x, y, th))
        turn = math.pi / 2 if (k + 1) % side == 0 else 0.0
        x += math.cos(th)
        y += math.sin(th)
        th += turn
    info = "500 0 0 500 0 2000"
    with open(path, "w") as f:
        for i, (px, py, pth) in enumerate(poses):
            # The initial guess drifts: 2 % of the distance and a little heading.
            f.write(f"VERTEX_SE2 {i} {px * 1.02:.6f} {py * 1.02:.6f} {pth + 0.002 * i:.6f}\n")
        for i in range(len(poses) - 1):
            turn = math.pi / 2 if (i + 1) % side == 0 else 0.0
            f.write(f"EDGE_SE2 {i} {i + 1} 1 0 {turn:.9f} {info}\n")
        lap = 4 * side
        for i in range(lap, len(poses)):
            f.write(f"EDGE_SE2 {i - lap} {i} 0 0 0 {info}\n")
        if outlier:
            f.write(f"EDGE_SE2 0 {2 * side} 5 0 0 {info}\n")
    return len(poses)


class ServerTest(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.dir = tempfile.mkdtemp(prefix="tether-python-")
        binary = os.environ["TETHER_SERVER_BINARY"]
        cls.server = subprocess.Popen([binary, "--listen", "127.0.0.1:0", "--data-dir", cls.dir + "/maps"],
                                      stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
        line = cls.server.stdout.readline()
        if not line.startswith("listening on "):
            cls.server.kill()
            raise RuntimeError("tether-server did not start: " + line)
        cls.address = line.split()[-1]
        cls.client = tether.Client(cls.address)

    @classmethod
    def tearDownClass(cls):
        cls.client.close()
        cls.server.terminate()
        cls.server.wait(timeout=30)
        shutil.rmtree(cls.dir, ignore_errors=True)

    def test_maps_are_created_listed_and_deleted(self):
        self.assertTrue(self.client.create_map("lab"))
        self.assertFalse(self.client.create_map("lab"))  # a retry is harmless
        self.assertIn("lab", [m.name for m in self.client.list_maps()])
        self.client.delete_map("lab")
        self.assertNotIn("lab", [m.name for m in self.client.list_maps()])
        self.client.delete_map("lab", allow_missing=True)

    def test_an_imported_graph_relaxes_and_comes_back_as_numpy(self):
        path = os.path.join(self.dir, "square.g2o")
        n = write_square_loop(path, outlier=True)
        self.assertGreater(self.client.import_g2o("square", path), 0)
        summary = self.client.optimize("square", robust="pcm+gnc")
        self.assertTrue(summary.converged)
        self.assertGreater(summary.iterations, 0)
        self.assertLess(summary.inlier_chi2, 1.0)  # the data is consistent but for the outlier
        self.assertEqual(len(summary.rejected_edges), 1)
        ids, T = self.client.poses("square")
        self.assertEqual(ids.shape, (n,))
        self.assertEqual(T.shape, (n, 4, 4))
        self.assertEqual(ids.dtype, np.uint64)
        # Relaxed, every lap's corner lands on the first lap's: the loop closures hold.
        by_id = {int(i): T[k] for k, i in enumerate(ids)}
        for k in range(16, n):
            np.testing.assert_allclose(by_id[k][:2, 3], by_id[k - 16][:2, 3], atol=1e-3)
        np.testing.assert_allclose(by_id[4][:2, 3], [4.0, 0.0], atol=1e-3)
        np.testing.assert_allclose(by_id[0], np.eye(4), atol=1e-9)
        self.client.delete_map("square")

    def test_exports_write_the_graph_and_a_trajectory(self):
        path = os.path.join(self.dir, "export.g2o")
        n = write_square_loop(path, laps=1)
        self.client.import_g2o("export", path)
        self.client.optimize("export")
        out = os.path.join(self.dir, "out.g2o")
        self.client.export("export", out, format="g2o")
        with open(out) as f:
            text = f.read()
        self.assertEqual(text.count("VERTEX_SE2"), n)
        tum = os.path.join(self.dir, "out.tum")
        self.client.export("export", tum, format="tum")
        with open(tum) as f:
            rows = [line for line in f if line.strip() and not line.startswith("#")]
        self.assertEqual(len(rows), n)
        with self.assertRaises(ValueError):
            self.client.export("export", tum, format="ply")
        self.client.delete_map("export")

    def test_a_refused_call_raises_with_the_status_code(self):
        with self.assertRaises(tether.Error) as refused:
            self.client.optimize("no-such-map")
        self.assertEqual(refused.exception.code, "NOT_FOUND")
        self.assertIn("no-such-map", refused.exception.message)
        with self.assertRaises(tether.Error) as invalid:
            self.client.create_map("not a name!")
        self.assertEqual(invalid.exception.code, "INVALID_ARGUMENT")
        with self.assertRaises(tether.Error):
            next(iter(self.client.watch_poses("no-such-map")))

    def test_a_watch_starts_with_a_snapshot_and_ends_when_the_map_is_deleted(self):
        path = os.path.join(self.dir, "watched.g2o")
        n = write_square_loop(path, laps=1)
        self.client.import_g2o("watched", path)
        updates = []
        ended = threading.Event()

        def watch():
            for update in self.client.watch_poses("watched"):
                updates.append(update)
            ended.set()

        watcher = threading.Thread(target=watch)
        watcher.start()
        for _ in range(100):  # the snapshot first
            if updates:
                break
            threading.Event().wait(0.05)
        self.assertTrue(updates, "no snapshot")
        self.assertEqual(updates[0].cause, "snapshot")
        self.assertEqual(updates[0].ids.shape, (n,))
        self.assertEqual(list(updates[0].anchors), ["default"])  # the imported graph's trajectory
        self.assertEqual(updates[0].anchors["default"].shape, (4, 4))
        self.client.optimize("watched")
        self.client.delete_map("watched")
        self.assertTrue(ended.wait(30), "the watch did not end with the map")
        watcher.join()
        self.assertIn("solved", [u.cause for u in updates])


class SecuredServerTest(unittest.TestCase):
    """TLS and bearer tokens, as the CLI's --tls-ca and --token-file: an admin token may write,
    a reader's may not, a call without one is not let in."""

    @classmethod
    def setUpClass(cls):
        cls.dir = tempfile.mkdtemp(prefix="tether-python-tls-")
        ec = "-newkey ec -pkeyopt ec_paramgen_curve:prime256v1 -nodes"
        for command in [
            f"openssl req -x509 {ec} -keyout ca.key -out ca.pem -days 2 -subj /CN=tether-test-ca",
            f"openssl req {ec} -keyout server.key -out server.csr -subj /CN=server",
            "printf 'subjectAltName=DNS:localhost,IP:127.0.0.1' > server.ext",
            "openssl x509 -req -in server.csr -CA ca.pem -CAkey ca.key -CAcreateserial -days 2 -out server.pem "
            "-extfile server.ext",
        ]:
            subprocess.run(command, shell=True, cwd=cls.dir, check=True, capture_output=True)
        with open(cls.dir + "/policy.json", "w") as f:
            f.write('{"tokens": [{"identity": "ops", "token": "ops-token-0123456789"},'
                    ' {"identity": "viewer", "token": "viewer-token-0123456789"}],'
                    ' "grants": [{"identity": "ops", "maps": "*", "role": "admin"},'
                    ' {"identity": "viewer", "maps": "*", "role": "read"}]}')
        for who in ("ops", "viewer"):
            with open(f"{cls.dir}/{who}.token", "w") as f:
                f.write(f"{who}-token-0123456789\n")
        cls.server = subprocess.Popen(
            [os.environ["TETHER_SERVER_BINARY"], "--listen", "127.0.0.1:0", "--data-dir", cls.dir + "/maps",
             "--tls-cert", cls.dir + "/server.pem", "--tls-key", cls.dir + "/server.key", "--auth",
             cls.dir + "/policy.json"], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
        line = cls.server.stdout.readline()
        if not line.startswith("listening on "):
            cls.server.kill()
            raise RuntimeError("tether-server did not start: " + line)
        cls.target = "localhost:" + line.split()[-1].rsplit(":", 1)[1]

    @classmethod
    def tearDownClass(cls):
        cls.server.terminate()
        cls.server.wait(timeout=30)
        shutil.rmtree(cls.dir, ignore_errors=True)

    def client(self, who=None):
        return tether.Client(self.target, tls_ca=self.dir + "/ca.pem",
                             token_file=None if who is None else f"{self.dir}/{who}.token", timeout_s=10)

    def test_tokens_decide_what_a_caller_may_do(self):
        with self.client("ops") as ops:
            self.assertTrue(ops.create_map("secured"))
        with self.client("viewer") as viewer:
            self.assertIn("secured", [m.name for m in viewer.list_maps()])
            with self.assertRaises(tether.Error) as refused:
                viewer.delete_map("secured")
            self.assertEqual(refused.exception.code, "PERMISSION_DENIED")
        with self.client() as anonymous:
            with self.assertRaises(tether.Error) as unknown:
                anonymous.list_maps()
            self.assertEqual(unknown.exception.code, "UNAUTHENTICATED")


class PoseConversionTest(unittest.TestCase):
    def test_a_matrix_survives_the_pose_message(self):
        from tether.v1 import common_pb2
        rng = np.random.default_rng(3)
        for _ in range(200):
            q = rng.normal(size=4)
            q /= np.linalg.norm(q)
            m = common_pb2.Pose(x=1.5, y=-2.0, z=0.25, qx=q[0], qy=q[1], qz=q[2], qw=q[3])
            T = tether._matrix(m)
            np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-12)
            back = common_pb2.Pose()
            tether._pose_message(T, back)
            np.testing.assert_allclose(tether._matrix(back), T, atol=1e-12)


def room_scan(x, yaw):
    """A planar laser's view of a 12 x 8 m room with two pillars from (x, 0, yaw): every 2 cm of
    wall and pillar within 10 m, in the sensor's frame, float32 (no occlusion)."""
    world = []
    for a in np.arange(-6, 6, 0.02):
        world += [(a, -4), (a, 4)]
    for b in np.arange(-4, 4, 0.02):
        world += [(-6, b), (6, b)]
    for t in np.arange(0, 2 * math.pi, 0.02):
        world += [(-2 + 0.5 * math.cos(t), 1 + 0.5 * math.sin(t)), (3 + 0.3 * math.cos(t), -1.5 + 0.3 * math.sin(t))]
    w = np.array(world)
    c, s = math.cos(yaw), math.sin(yaw)
    local = (w - [x, 0.0]) @ np.array([[c, -s], [s, c]])  # R^T (p - t), row vectors
    local = local[np.linalg.norm(local, axis=1) < 10.0]
    return np.hstack([local, np.zeros((len(local), 1))]).astype(np.float32)


class FrontendTest(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.dir = tempfile.mkdtemp(prefix="tether-python-frontend-")
        cls.server = subprocess.Popen([os.environ["TETHER_SERVER_BINARY"], "--listen", "127.0.0.1:0", "--data-dir",
                                       cls.dir + "/maps"], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
        backend = cls.server.stdout.readline().split()[-1]
        cls.frontend = subprocess.Popen([os.environ["TETHER_FRONTEND_BINARY"], "--listen", "127.0.0.1:0", "--backend",
                                         backend, "--data-dir", cls.dir + "/frontend"],
                                        stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
        line = cls.frontend.stdout.readline()
        if not line.startswith("listening on "):
            raise RuntimeError("tether-frontend did not start: " + line)
        cls.client = tether.FrontendClient(line.split()[-1])

    @classmethod
    def tearDownClass(cls):
        cls.client.close()
        for p in (cls.frontend, cls.server):
            p.terminate()
            p.wait(timeout=30)
        shutil.rmtree(cls.dir, ignore_errors=True)

    def test_scans_from_numpy_come_back_as_poses(self):
        truth = [(0.1 * k, 0.02 * k) for k in range(30)]  # 10 cm and about 1 degree a scan
        for k, (x, yaw) in enumerate(truth):
            r = self.client.submit_scan("room", "robot", scan_id=k, stamp_ns=(k + 1) * 100_000_000,
                                        points=room_scan(x, yaw), planar=True)
            self.assertEqual(r.scan_id, k)
            self.assertEqual(r.T_map_base.shape, (4, 4))
        # A resent scan gets the stored answer.
        again = self.client.submit_scan("room", "robot", scan_id=29, stamp_ns=3_000_000_000,
                                        points=room_scan(*truth[29]), planar=True)
        self.assertTrue(again.already_processed)
        flushed = self.client.flush("room")
        self.assertTrue(flushed.optimized)
        self.assertGreater(flushed.nodes_delivered, 1)
        ids, T, stamps = self.client.scan_poses("room", "robot")
        self.assertEqual(list(ids), list(range(30)))
        self.assertEqual(list(stamps), [(k + 1) * 100_000_000 for k in range(30)])
        for k, (x, yaw) in enumerate(truth):
            np.testing.assert_allclose(T[k][:2, 3], [x, 0.0], atol=0.02)
            self.assertAlmostEqual(math.atan2(T[k][1, 0], T[k][0, 0]), yaw, delta=0.01)

    def test_a_refused_scan_raises_and_the_next_one_goes_on(self):
        with self.assertRaises(tether.Error) as refused:
            self.client.submit_scan("room2", "robot", scan_id=0, stamp_ns=1, points=np.zeros((3, 3)), planar=True)
        self.assertEqual(refused.exception.code, "INVALID_ARGUMENT")  # too few points
        r = self.client.submit_scan("room2", "robot", scan_id=0, stamp_ns=1, points=room_scan(0, 0), planar=True)
        self.assertEqual(r.scan_id, 0)
        with self.assertRaises(ValueError):
            self.client.submit_scan("room2", "robot", scan_id=1, stamp_ns=2, points=np.zeros((5, 2)))


if __name__ == "__main__":
    unittest.main()
