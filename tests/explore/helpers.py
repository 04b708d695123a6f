"""Shared fixtures and helpers of the explorer's tests (imported by the test modules; not a conftest,
whose module name would shadow tests/conftest.py): a tiny scene, an app on a TestClient (the Host the
server answers to is 127.0.0.1:PORT), and the page's own Origin."""
import contextlib
import dataclasses

import pytest

from qjulia.explore.server import Config, create_app
from qjulia.explore.state import Limits
from qjulia.scene import RenderSettings, Scene

PORT = 8765
ORIGIN = f"http://127.0.0.1:{PORT}"
HOST = f"127.0.0.1:{PORT}"
#: what a browser on the page sends when it opens the WebSocket (the TestClient's own Host is
#: "testserver", whatever its base_url)
WS_HEADERS = {"host": HOST, "origin": ORIGIN}


def tiny_scene(size: int = 48) -> Scene:
    """The classic c, framed from the default side, a size x size image with cheap looks."""
    return Scene(render=RenderSettings(width=size, height=size, ao="steps", shadows="hard"))


def view_msg(scene: Scene, gen: int, orbit=None, **kw) -> dict:
    msg = {"type": "view", "gen": gen, "scene": scene.to_dict(), **kw}
    if orbit is not None:
        msg["orbit"] = list(orbit)
    return msg


@pytest.fixture
def out_dir(tmp_path):
    d = tmp_path / "out"
    d.mkdir()
    return d


@pytest.fixture
def config(out_dir):
    return Config(scene=tiny_scene(), out=out_dir, host="127.0.0.1", port=PORT,
                  limits=Limits(max_side=256, max_rays=256 * 256, coarse_side=24, max_fps=240.0,
                                max_resolution=48, max_message=64 * 1024))


@pytest.fixture
def client(config):
    from starlette.testclient import TestClient
    with TestClient(create_app(config), base_url=f"http://127.0.0.1:{PORT}") as c:
        yield c


def replace_render(scene: Scene, **kw) -> Scene:
    return dataclasses.replace(scene, render=dataclasses.replace(scene.render, **kw))


@contextlib.contextmanager
def running_server(cfg: Config):
    """The explorer on uvicorn in a thread, on a free loopback port (cfg.port set to it);
    yields its URL and stops it afterwards."""
    import socket
    import threading
    import time

    import uvicorn
    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    sock.bind(("127.0.0.1", 0))
    cfg.port = sock.getsockname()[1]
    server = uvicorn.Server(uvicorn.Config(create_app(cfg), log_level="warning", lifespan="on",
                                           ws_max_size=cfg.limits.max_message))
    server.install_signal_handlers = lambda: None   # (older uvicorn) not in a thread
    th = threading.Thread(target=server.run, kwargs={"sockets": [sock]}, daemon=True)
    th.start()
    t0 = time.time()
    while not server.started:
        if time.time() - t0 > 20 or not th.is_alive():
            raise RuntimeError("the explorer did not start")
        time.sleep(0.02)
    try:
        yield f"http://127.0.0.1:{cfg.port}/"
    finally:
        server.should_exit = True
        th.join(10)
        sock.close()
