"""Export for print from the explorer: the mesh job in the background, its progress, the files
(read back by trimesh), the report, the preview and the validation; a job outlives its page."""
import contextlib
import json
import time

import numpy as np
import pytest
import trimesh

from conftest import decode_png
from explore.helpers import client, config, out_dir, tiny_scene   # noqa: F401


def _wait(client, job_id, timeout=120.0):
    seen, t0 = set(), time.time()
    while time.time() - t0 < timeout:
        st = client.get(f"/api/jobs/{job_id}").json()
        seen.add(st["phase"])
        if st["state"] != "running":
            return st, seen
        time.sleep(0.05)
    raise AssertionError(f"export {job_id} still running after {timeout} s")


def test_export_writes_printable_files(client, out_dir):
    body = {"name": "tiny", "scene": tiny_scene().to_dict(), "resolution": 32,
            "print": {"size_mm": 20.0, "flat_base": True, "tolerance_mm": 0.05}}
    r = client.post("/api/export", json=body)
    assert r.status_code == 200, r.text
    st, phases = _wait(client, r.json()["id"])
    assert st["state"] == "done", st["error"]
    res = st["result"]
    steps = {"detail", "sample", "extract", "clean", "simplify", "check", "report", "write stl", "write 3mf",
             "write glb", "preview", "validate"}
    assert len(phases & steps) >= 2, phases   # the page saw the job move through its phases
    assert set(res["urls"]) == {"stl", "3mf", "glb"}
    for ext, url in res["urls"].items():
        data = client.get(url).content
        path = out_dir / f"got.{ext}"
        path.write_bytes(data)
        m = trimesh.load(path, force="mesh")
        assert m.is_watertight and len(m.faces) == res["report"]["faces"]
        ext_mm = m.extents if ext != "glb" else m.extents * 1000.0   # glTF is in metres
        assert max(ext_mm) == pytest.approx(20.0, rel=1e-3)
    rep = res["report"]
    assert rep["flat_base"] and rep["bed_contact"]["area_mm2"] > 0 and rep["bodies"] == 1
    assert rep["thickness"]["p5_mm"] > 0
    if res["preview"] is not None:   # pyrender on EGL (the validate extra)
        img = decode_png(client.get(res["preview_url"]).content)
        assert img.shape[:2] == (384, 384) and np.ptp(img) > 50
        ov = decode_png(client.get(res["overlay_url"]).content)
        assert ov.shape[:2] == (192, 192)
        assert res["validation"]["views"] == 5 and res["validation"]["min_iou"] > 0.8
    else:
        assert "pyrender" in res["preview_error"] or "EGL" in res["preview_error"]
    assert all(p.is_relative_to(out_dir) for p in out_dir.rglob("*"))


def test_one_job_at_a_time_and_cancel(client, config):
    body = {"name": "big", "scene": tiny_scene().to_dict(), "resolution": 48}
    a = client.post("/api/export", json=body).json()["id"]
    r = client.post("/api/export", json=body)
    assert r.status_code == 429
    assert client.post(f"/api/jobs/{a}/cancel").status_code == 200
    st, _ = _wait(client, a)
    assert st["state"] in ("cancelled", "done")
    assert client.get("/api/jobs/nope").status_code == 404


def test_export_in_bricks_on_an_engine(tmp_path):
    """With an engine (qjulia explore --workers / --scheduler) the export is meshed in bricks,
    as qjulia mesh does on one; here the in-process engine runs the brick tasks."""
    from starlette.testclient import TestClient

    from explore.helpers import PORT
    from qjulia.distributed.engine import InProcess
    from qjulia.explore.server import Config, create_app
    from qjulia.explore.state import Limits
    cfg = Config(scene=tiny_scene(), out=tmp_path, port=PORT, limits=Limits(max_resolution=64), validate=False,
                 engine=InProcess())
    with TestClient(create_app(cfg), base_url=f"http://127.0.0.1:{PORT}") as c:
        r = c.post("/api/export", json={"name": "b", "scene": tiny_scene().to_dict(), "resolution": 64,
                                        "print": {"size_mm": 20.0}})
        st, phases = _wait(c, r.json()["id"])
    assert st["state"] == "done", st["error"]
    assert st["result"]["report"]["bricks"]["brick_tasks"] >= 1
    m = trimesh.load(tmp_path / "exports" / r.json()["id"] / "b.stl")
    assert m.is_watertight and max(m.extents) == pytest.approx(20.0, rel=1e-3)


def test_the_server_outlives_clients_that_vanish(tmp_path):
    """On a real server (uvicorn): an export is started and its page goes away; WebSocket
    clients drop their TCP connection in the middle of a frame without a closing handshake.
    The export still finishes, and the server still answers and draws frames."""
    import socket
    import urllib.request

    from websockets.sync.client import connect

    from explore.helpers import running_server
    from qjulia.explore.server import Config
    from qjulia.explore.state import Limits
    cfg = Config(scene=tiny_scene(), out=tmp_path, limits=Limits(max_resolution=48), validate=False)
    with running_server(cfg) as url:
        req = urllib.request.Request(url + "api/export", method="POST", headers={"content-type": "application/json"},
                                     data=json.dumps({"name": "gone", "scene": tiny_scene().to_dict(),
                                                      "resolution": 24}).encode())
        job = json.loads(urllib.request.urlopen(req).read())["id"]
        for _ in range(3):
            with contextlib.suppress(OSError, ConnectionError), \
                    connect(url.replace("http", "ws") + "ws", additional_headers={"Origin": url.rstrip("/")}) as ws:
                ws.send(json.dumps({"type": "view", "gen": 1, "scene": tiny_scene(256).to_dict()}))
                ws.socket.shutdown(socket.SHUT_RDWR)   # gone, mid-frame, no close frame
                ws.socket.close()
        t0 = time.time()
        while True:
            st = json.loads(urllib.request.urlopen(url + f"api/jobs/{job}").read())
            if st["state"] != "running" or time.time() - t0 > 60:
                break
            time.sleep(0.1)
        assert st["state"] == "done", st
        with connect(url.replace("http", "ws") + "ws", additional_headers={"Origin": url.rstrip("/")}) as ws:
            ws.send(json.dumps({"type": "view", "gen": 1, "scene": tiny_scene(24).to_dict()}))
            assert json.loads(ws.recv(timeout=30))["type"] == "frame"
        t0 = time.time()
        while json.loads(urllib.request.urlopen(url + "api/stats").read())["clients"] and time.time() - t0 < 10:
            time.sleep(0.05)
        assert json.loads(urllib.request.urlopen(url + "api/stats").read())["clients"] == 0
