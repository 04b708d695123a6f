"""What auto-framing costs: the framing probe's time against the render it frames.

    python tools/bench_framing.py [--size 512] [--ssaa 2] [--repeats 3]

For each example (its own scene, auto distance) prints the probe time, the render time
(the render alone, camera already framed) and the probe's share, medians of the repeats,
after a warm-up run so no compilation is timed.
"""
from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from qjulia import Scene, render  # noqa: E402
from qjulia.march.framing import frame_scene  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=512)
    ap.add_argument("--ssaa", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=3)
    a = ap.parse_args(argv)
    render(Scene.from_toml(ROOT / "examples" / "ball.toml"))   # warm-up: compile or load the kernels
    print(f"{'example':10s} {'probe s':>8s} {'render s':>9s} {'share':>6s}")
    for p in sorted((ROOT / "examples").glob("*.toml")):
        s = Scene.from_toml(p)
        s = dataclasses.replace(s, render=dataclasses.replace(s.render, width=a.size, height=a.size, ssaa=a.ssaa))
        probe, full = [], []
        for _ in range(a.repeats):
            t0 = time.perf_counter()
            framed, _ = frame_scene(s)
            probe.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            render(framed)
            full.append(time.perf_counter() - t0)
        tp, tr = float(np.median(probe)), float(np.median(full))
        print(f"{p.stem:10s} {tp:8.3f} {tr:9.2f} {100 * tp / tr:5.1f}%")
    return 0


if __name__ == "__main__":
    sys.exit(main())
