"""The explorer's responsiveness and its behaviour under load, measured on loopback against a
real server (``qjulia explore`` in a child process) through WebSocket clients as the page
uses them.

    python tools/bench_explore.py                      # the four figures below
    python tools/bench_explore.py --load-seconds 10    # a shorter load test

Prints:
  1. the first coarse frame's latency after a camera change (the request sent to the frame's
     bytes received), from rest and while the full frame of the previous view renders
     (target: at most 150 ms);
  2. coarse frames per second while dragging (a view change every 1/60 s; target: 15 or more);
  3. the full 1024 x 1024 frame at the default looks (render ms on the server, and the time from
     the request to the frame; target: at most 3 s);
  4. a bounded load test: N clients dragging at once for S seconds: errors, the server's peak
     RSS (VmHWM), frames received, and the stale requests and frames the server dropped.
The scene is examples/classic.toml's fractal and camera with the default looks.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import os
import statistics
import subprocess
import sys
import tempfile
import threading
import time
import urllib.request
import warnings
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
warnings.filterwarnings("ignore", category=DeprecationWarning)   # websockets' sync connect() outside a with


def _peak_rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024.0
    return float("nan")


class Client:
    """One page's WebSocket: send views, read frames (meta, PNG)."""

    def __init__(self, url: str, scene_dict: dict):
        from websockets.sync.client import connect
        self.ws = connect(url.replace("http://", "ws://") + "ws", additional_headers={"Origin": url.rstrip("/")},
                          max_size=2 ** 26)
        self.scene = scene_dict
        self.gen = 0

    def send(self, az: float, el: float = 15.0, **kw) -> int:
        self.gen += 1
        self.ws.send(json.dumps({"type": "view", "gen": self.gen, "scene": self.scene, "orbit": [az, el], **kw}))
        return self.gen

    def frame(self, timeout: float = 60.0):
        """The next (meta, png bytes), or (error meta, None)."""
        m = json.loads(self.ws.recv(timeout=timeout))
        if m["type"] != "frame":
            return m, None
        return m, self.ws.recv(timeout=timeout)

    def adopt(self, m: dict) -> None:
        """As the page does: keep the distance the server framed an "auto" camera at."""
        cam = self.scene["camera"]
        if cam["distance"] == "auto":
            cam["distance"], cam["position"] = m["camera"]["distance"], m["camera"]["position"]

    def until(self, gen: int, level: str, timeout: float = 60.0):
        t_end = time.perf_counter() + timeout
        while True:
            m, b = self.frame(max(0.01, t_end - time.perf_counter()))
            if b is None:
                raise RuntimeError(m.get("message"))
            self.adopt(m)
            if m["gen"] == gen and m["level"] == level:
                return m, time.perf_counter()

    def close(self):
        self.ws.close()


def latency(url, scene, n):
    c = Client(url, scene)
    g = c.send(0.0)
    c.until(g, "full", 300)   # kernels loaded, framing cached
    rest, busy = [], []
    for i in range(n):
        t0 = time.perf_counter()
        g = c.send(7.0 * (i + 1))
        _, t1 = c.until(g, "coarse")
        rest.append(1000 * (t1 - t0))
        c.until(g, "full")
    for i in range(n):   # change the view while the full frame of the previous one renders
        g = c.send(200.0 + 7.0 * i)
        c.until(g, "coarse")
        time.sleep(0.18)   # past the rest delay: the full frame is rendering now
        t0 = time.perf_counter()
        g = c.send(203.0 + 7.0 * i)
        _, t1 = c.until(g, "coarse")
        busy.append(1000 * (t1 - t0))
    c.close()
    return rest, busy


def drag_fps(url, scene, seconds):
    c = Client(url, scene)
    stop = time.perf_counter() + seconds
    got = []

    def reader():
        while True:
            try:
                m, b = c.frame(timeout=5)
            except Exception:
                return
            if b is not None and m["level"] == "coarse":
                got.append(time.perf_counter())

    th = threading.Thread(target=reader, daemon=True)
    th.start()
    az = 0.0
    while time.perf_counter() < stop:
        az += 1.0
        c.send(az)
        time.sleep(1 / 60)
    time.sleep(0.3)
    c.close()
    th.join(6)
    return len([t for t in got if t <= stop]) / seconds


def full_frame(url, scene, n):
    c = Client(url, scene)
    out = []
    for i in range(n):
        t0 = time.perf_counter()
        g = c.send(31.0 * (i + 1))
        m, t1 = c.until(g, "full", 120)
        out.append((m["ms"], 1000 * (t1 - t0), m["width"], m["height"]))
    c.close()
    return out


def load(url, scene, clients, seconds):
    errors, frames = [], [0] * clients
    stop = time.perf_counter() + seconds

    def one(k):
        try:
            c = Client(url, scene)
        except Exception as e:
            errors.append(f"connect: {e}")
            return
        done = threading.Event()

        def reader():
            while not done.is_set():
                try:
                    m, b = c.frame(timeout=1)
                except TimeoutError:
                    continue
                except Exception as e:
                    if not done.is_set():
                        errors.append(f"recv: {type(e).__name__}: {e}")
                    return
                if b is None:
                    errors.append(m.get("message"))
                else:
                    frames[k] += 1

        th = threading.Thread(target=reader, daemon=True)
        th.start()
        az = 37.0 * k
        try:
            while time.perf_counter() < stop:
                az += 1.5
                c.send(az, 10.0 + k)
                time.sleep(1 / 30)
        except Exception as e:
            errors.append(f"send: {type(e).__name__}: {e}")
        time.sleep(0.5)
        done.set()
        c.close()
        th.join(5)

    ths = [threading.Thread(target=one, args=(k,)) for k in range(clients)]
    for t in ths:
        t.start()
    for t in ths:
        t.join(seconds + 60)
    return errors, frames


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scene", default=str(ROOT / "examples" / "classic.toml"))
    ap.add_argument("--trials", type=int, default=15)
    ap.add_argument("--drag-seconds", type=float, default=5.0)
    ap.add_argument("--clients", type=int, default=10)
    ap.add_argument("--load-seconds", type=float, default=30.0)
    ap.add_argument("--coarse-size", type=int, default=128)
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    from qjulia.scene import RenderSettings, Scene
    base = Scene.from_toml(args.scene)
    looks = dataclasses.replace(base, render=RenderSettings(width=512, height=512))   # the default looks
    big = dataclasses.replace(base, render=RenderSettings(width=1024, height=1024))
    with tempfile.TemporaryDirectory() as tmp:
        env = {**os.environ, "PYTHONPATH": str(ROOT)}
        proc = subprocess.Popen([sys.executable, "-m", "qjulia", "explore", args.scene, "--port", "0", "--out", tmp,
                                 "-q", "--coarse-size", str(args.coarse_size), "--threads", str(args.threads)],
                                stdout=subprocess.PIPE, text=True, env=env)
        try:
            url = proc.stdout.readline().split()[-1]
            print(f"server {url} (pid {proc.pid}), {os.cpu_count()} CPUs, load average "
                  f"{os.getloadavg()[0]:.2f}", flush=True)
            c = Client(url, looks.to_dict())   # the framing the page would keep
            c.until(c.send(0.0), "coarse", 300)
            framed = c.scene
            c.close()
            rest, busy = latency(url, framed, args.trials)
            q = lambda xs: f"median {statistics.median(xs):.0f} ms, p90 {sorted(xs)[int(0.9 * (len(xs) - 1))]:.0f} ms, max {max(xs):.0f} ms"   # noqa: E731
            print(f"1. first coarse frame after a camera change ({args.coarse_size} px side, {args.trials} trials): "
                  f"from rest {q(rest)}; during the full frame {q(busy)} (target <= 150 ms)", flush=True)
            fps = drag_fps(url, framed, args.drag_seconds)
            print(f"2. coarse frames/s while dragging at 60 view changes/s: {fps:.1f} (target >= 15)", flush=True)
            bigd = big.to_dict()
            bigd["camera"] = dict(framed["camera"])
            ff = full_frame(url, bigd, 3)
            print("3. full 1024x1024 frame at the default looks: render " +
                  ", ".join(f"{r:.0f}" for r, _, _, _ in ff) + " ms; request to frame " +
                  ", ".join(f"{e:.0f}" for _, e, _, _ in ff) + " ms (target <= 3000 ms)", flush=True)
            before = json.loads(urllib.request.urlopen(url + "api/stats").read())
            rss0 = _peak_rss_mb(proc.pid)
            errors, frames = load(url, framed, args.clients, args.load_seconds)
            after = json.loads(urllib.request.urlopen(url + "api/stats").read())
            print(f"4. load: {args.clients} clients dragging at 30 view changes/s for {args.load_seconds:g} s: "
                  f"{len(errors)} errors{(' (' + '; '.join(map(str, errors[:3])) + ')') if errors else ''}, "
                  f"frames received {sum(frames)} (per client min {min(frames)}, max {max(frames)}), "
                  f"stale dropped {after['dropped'] - before['dropped']}, server errors "
                  f"{after['errors'] - before['errors']}, peak clients {after['peak_clients']}, "
                  f"server peak RSS {rss0:.0f} MB before, {_peak_rss_mb(proc.pid):.0f} MB after", flush=True)
            alive = urllib.request.urlopen(url + "api/state").status == 200
            print(f"   server alive afterwards: {alive}; clients still connected: "
                  f"{json.loads(urllib.request.urlopen(url + 'api/stats').read())['clients']}")
        finally:
            proc.terminate()
            proc.wait(10)


if __name__ == "__main__":
    main()
