import os
import sys
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"
sys.path.insert(0, str(ROOT / "tests"))


@pytest.fixture(scope="session")
def examples_dir():
    return EXAMPLES


def example_scenes():
    return sorted(p for p in EXAMPLES.glob("*.toml"))


def example_scene(name: str, n: int | None = None, **print_kw):
    """examples/NAME.toml as a Scene, at mesh resolution n (default: the file's) and with
    [print] keys overridden by print_kw."""
    import dataclasses

    from qjulia import Scene
    s = Scene.from_toml(EXAMPLES / f"{name}.toml")
    if n is not None:
        s = dataclasses.replace(s, mesh=dataclasses.replace(s.mesh, resolution=n))
    if print_kw:
        s = dataclasses.replace(s, print=dataclasses.replace(s.print, **print_kw))
    return s


def decode_png(data: bytes) -> np.ndarray:
    """PNG bytes -> (H, W, C) uint8 or uint16 array, decoded by pypng (independent of
    the Pillow encoder used for 8-bit output)."""
    import png
    w, h, rows, info = png.Reader(bytes=data).asDirect()
    planes = info["planes"]
    dt = np.uint16 if info["bitdepth"] > 8 else np.uint8
    return np.vstack([np.asarray(r, dt) for r in rows]).reshape(h, w, planes)


@pytest.fixture(scope="session")
def dask2():
    """A real Dask engine: a LocalCluster(n_workers=2, threads_per_worker=1, processes=True)
    (qjulia.distributed.engine.open_engine(workers=2)), started once for the tests that ask."""
    from qjulia.distributed.engine import open_engine
    with open_engine(workers=2) as engine:
        yield engine
