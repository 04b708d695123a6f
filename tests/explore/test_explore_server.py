"""The explorer's server through starlette's TestClient: who it answers to, what it reads and
writes, the bounds on requests, the frames (coarse, then full, stale ones dropped) and a client
that vanishes."""
import json
import os
import tomllib

import numpy as np
import pytest
from starlette.websockets import WebSocketDisconnect

from conftest import decode_png
from explore.helpers import HOST, ORIGIN, PORT, WS_HEADERS, client, config, out_dir, replace_render, tiny_scene, view_msg  # noqa: F401
from qjulia.explore.frames import FrameCache, render_frame
from qjulia.explore.state import view_scene
from qjulia.scene import Scene


# ---------------------------------------------------------------- Host and Origin

@pytest.mark.parametrize("host,ok", [
    (f"127.0.0.1:{PORT}", True), (f"localhost:{PORT}", True), ("127.0.0.1", True), (f"[::1]:{PORT}", True),
    ("evil.example", False), (f"evil.example:{PORT}", False), (f"127.0.0.1:{PORT + 1}", False),
    (f"127.0.0.1.evil.example:{PORT}", False), ("", False), (f"localhost:{PORT}x", False),
])
def test_host_must_be_the_servers_own(client, host, ok):
    """A DNS-rebinding page reaches the server under its own name: refused."""
    r = client.get("/api/state", headers={"host": host})
    assert r.status_code == (200 if ok else 403)
    if ok:
        assert r.json()["scene"]["julia"]["c"] == [-0.2, 0.8, 0.0, 0.0]


@pytest.mark.parametrize("origin,ok", [
    (ORIGIN, True), (f"http://localhost:{PORT}", True), ("http://evil.example", False),
    (f"http://evil.example:{PORT}", False), (f"https://127.0.0.1:{PORT}", False), ("null", False),
    (f"http://127.0.0.1:{PORT + 1}", False),
])
def test_cross_site_requests_are_refused(client, out_dir, origin, ok):
    body = {"name": "x", "scene": tiny_scene().to_dict()}
    r = client.post("/api/save", json=body, headers={"origin": origin})
    assert r.status_code == (200 if ok else 403)
    assert (out_dir / "x.toml").exists() == ok


@pytest.mark.parametrize("host,origin", [(HOST, None), (HOST, "http://evil.example"),
                                         (HOST, f"http://evil.example:{PORT}"), ("evil.example", ORIGIN),
                                         (f"evil.example:{PORT}", f"http://evil.example:{PORT}")])
def test_cross_site_websocket_is_refused(client, host, origin):
    headers = {"host": host} if origin is None else {"host": host, "origin": origin}
    with pytest.raises(WebSocketDisconnect) as e:
        with client.websocket_connect("/ws", headers=headers) as ws:
            ws.receive_text()
    assert e.value.code == 1008
    with client.websocket_connect("/ws", headers=WS_HEADERS) as ws:   # the page itself is let in
        ws.send_text(json.dumps(view_msg(tiny_scene(16), 1)))
        assert json.loads(ws.receive_text())["type"] == "frame"


def test_the_page_may_not_be_framed_and_talks_only_to_its_server(client):
    r = client.get("/")
    assert r.status_code == 200 and b"explore.js" in r.content
    csp = r.headers["content-security-policy"]
    assert "frame-ancestors 'none'" in csp and f"connect-src 'self' ws://{HOST}" in csp
    assert r.headers["x-frame-options"] == "DENY" and r.headers["x-content-type-options"] == "nosniff"


def test_a_form_post_is_refused(client, out_dir):
    """A cross-site form can send text/plain or form data without a preflight: never accepted."""
    body = json.dumps({"name": "x", "scene": tiny_scene().to_dict()})
    r = client.post("/api/save", content=body, headers={"content-type": "text/plain"})
    assert r.status_code == 415
    assert not (out_dir / "x.toml").exists()


# ---------------------------------------------------------------- the output folder

TRAVERSALS = ["../secret.txt", "..%2fsecret.txt", "%2e%2e/secret.txt", "a/../../secret.txt", "..\\secret.txt",
              "%2e%2e%5csecret.txt", "/etc/passwd", "%2fetc%2fpasswd", "link/secret.txt", "link", "....//secret.txt"]


@pytest.mark.parametrize("path", TRAVERSALS)
def test_files_never_come_from_outside_the_output_folder(client, out_dir, path):
    secret = out_dir.parent / "secret.txt"
    secret.write_text("the secret")
    if not (out_dir / "link").exists():
        os.symlink(out_dir.parent, out_dir / "link")   # a link inside that points outside
    r = client.get("/files/" + path)
    assert r.status_code in (400, 404)
    assert b"the secret" not in r.content and b"root:" not in r.content


def test_a_file_inside_is_served(client, out_dir):
    (out_dir / "a.toml").write_text("x = 1\n")
    r = client.get("/files/a.toml")
    assert r.status_code == 200 and r.content == b"x = 1\n"
    assert "attachment" in r.headers["content-disposition"]


@pytest.mark.parametrize("name", ["../x", "..", "a/b", "/tmp/x", ".hidden", "x\x00y", "a\\b", "", 5, None,
                                  "x" * 65])
def test_save_names_stay_inside(client, out_dir, name):
    before = set(out_dir.parent.rglob("*"))
    r = client.post("/api/save", json={"name": name, "scene": tiny_scene().to_dict()})
    assert r.status_code == 400 and "name" in r.json()["error"]
    assert set(out_dir.parent.rglob("*")) == before


def test_save_does_not_write_through_a_link(client, out_dir):
    """A link in the output folder that points outside is not written through."""
    outside = out_dir.parent / "outside.toml"
    outside.write_text("kept\n")
    os.symlink(outside, out_dir / "evil.toml")
    r = client.post("/api/save", json={"name": "evil", "scene": tiny_scene().to_dict()})
    assert r.status_code == 400
    assert outside.read_text() == "kept\n"


def test_static_files_are_a_fixed_list(client):
    assert client.get("/static/explore.js").status_code == 200
    for p in ("/static/../server.py", "/static/..%2fserver.py", "/static/server.py", "/static/%2e%2e%2fstate.py"):
        r = client.get(p)
        assert r.status_code == 404 and b"import" not in r.content


# ---------------------------------------------------------------- bounds

def test_sizes_are_bounded(client, config):
    s = tiny_scene().to_dict()
    s["render"]["width"] = config.limits.max_side + 1
    r = client.post("/api/save", json={"name": "big", "scene": s})
    assert r.status_code == 400 and "--max-size" in r.json()["error"]
    s = tiny_scene().to_dict()
    s["render"].update(width=256, height=256, ssaa=2)   # within the side, over the rays
    assert client.post("/api/save", json={"name": "big", "scene": s}).status_code == 400
    s["render"]["width"] = 10 ** 9                       # the CLI's own bound says it
    assert "render.width" in client.post("/api/save", json={"name": "big", "scene": s}).json()["error"]
    big = json.dumps({"name": "x", "scene": tiny_scene().to_dict(), "pad": "x" * config.limits.max_message})
    r = client.post("/api/save", content=big, headers={"content-type": "application/json"})
    assert r.status_code == 413
    assert client.get("/api/cmap.png?w=5000&h=10").status_code == 400
    r = client.post("/api/export", json={"scene": tiny_scene().to_dict(), "resolution": 49})
    assert r.status_code == 400 and "--max-resolution" in r.json()["error"]
    r = client.post("/api/export", json={"scene": tiny_scene().to_dict(), "print": {"size_mm": 1e9}})
    assert r.status_code == 400 and "print.size_mm" in r.json()["error"]


@pytest.mark.parametrize("bad", [{"julia": {"c": "x"}}, {"julia": {"slice": 99.0}}, {"camera": {"fov": 500}},
                                 {"nonsense": 1}, {"render": {"material": "tin"}}, {"light": [3]}, [1, 2]])
def test_a_bad_scene_is_one_line(client, bad):
    r = client.post("/api/save", json={"name": "x", "scene": bad})
    assert r.status_code == 400 and "\n" not in r.json()["error"]


def test_the_map_and_the_kind(client):
    png = decode_png(client.get("/api/cmap.png?w=60&h=30").content)
    assert png.shape[:2] == (30, 60)
    assert client.get("/api/kind?re=-0.2&im=0.8").json()["dust"] is False
    assert client.get("/api/kind?re=0.5&im=1.0").json()["dust"] is True
    assert client.get("/api/kind?re=nan&im=0").status_code == 400


# ---------------------------------------------------------------- save

def test_save_round_trips_with_the_cli(client, config, out_dir):
    """The saved TOML is read by the CLI's loader (Scene.from_toml) to the scene the page
    viewed, and renders the image the explorer drew."""
    scene = replace_render(tiny_scene(32), material="gold", fog=0.5, glow=0.3)
    msg = {"name": "mine", "scene": scene.to_dict(), "orbit": [30.0, 20.0]}
    r = client.post("/api/save", json=msg)
    assert r.status_code == 200
    back = Scene.from_toml(out_dir / "mine.toml")
    assert back == view_scene(msg, config.limits)
    assert back.render.material == "gold" and back.camera != scene.camera
    from qjulia.rendering.pipeline import render
    ours = decode_png(render_frame(back, FrameCache()).png)
    theirs = np.rint(render(back).image * 255)
    assert np.array_equal(ours, theirs)
    assert tomllib.loads(client.get(r.json()["url"]).text) == tomllib.loads((out_dir / "mine.toml").read_text())


# ---------------------------------------------------------------- frames

def _frames(ws, n):
    out = []
    while len(out) < n:
        m = json.loads(ws.receive_text())
        if m["type"] == "error":
            out.append((m, None))
            continue
        out.append((m, ws.receive_bytes()))
    return out


def test_coarse_then_full(client, config):
    with client.websocket_connect("/ws", headers=WS_HEADERS) as ws:
        ws.send_text(json.dumps(view_msg(tiny_scene(48), 1, orbit=(10.0, 15.0))))
        (m1, b1), (m2, b2) = _frames(ws, 2)
    assert (m1["level"], m2["level"]) == ("coarse", "full") and m1["gen"] == m2["gen"] == 1
    assert decode_png(b1).shape[:2] == (24, 24) and decode_png(b2).shape[:2] == (48, 48)
    assert m2["camera"]["distance"] != "auto" and m2["iterations"] == 12


def test_stale_requests_are_dropped(client, config):
    """Requests sent faster than frames render: the superseded ones are never drawn full, the
    frames come in the order of their requests, and the newest request gets its full frame."""
    scene = tiny_scene(96)
    with client.websocket_connect("/ws", headers=WS_HEADERS) as ws:
        for g in range(1, 9):
            ws.send_text(json.dumps(view_msg(scene, g, orbit=(5.0 * g, 10.0))))
        got = []
        while not got or got[-1][0]["level"] != "full":
            got += _frames(ws, 1)
    gens = [m["gen"] for m, _ in got]
    assert gens == sorted(gens) and gens[-1] == 8
    assert all(m["level"] == "coarse" for m, _ in got[:-1])
    assert len(got) < 9
    assert client.get("/api/stats").json()["dropped"] >= 8 - len(got)


def test_bad_requests_get_an_error_and_the_connection_lives(client):
    with client.websocket_connect("/ws", headers=WS_HEADERS) as ws:
        ws.send_text("not json")
        assert json.loads(ws.receive_text())["type"] == "error"
        bad = view_msg(tiny_scene(), 1)
        bad["scene"]["render"]["width"] = 100000
        ws.send_text(json.dumps(bad))
        m = json.loads(ws.receive_text())
        assert m["type"] == "error" and m["gen"] == 1 and "render.width" in m["message"]
        ws.send_text(json.dumps(view_msg(tiny_scene(), 1)))   # a generation must grow
        assert json.loads(ws.receive_text())["type"] == "error"
        ws.send_text(json.dumps(view_msg(tiny_scene(), 2)))
        (m, b), = _frames(ws, 1)
        assert m["gen"] == 2 and m["level"] == "coarse"


def test_a_client_that_vanishes_leaves_the_server_running(client):
    for _ in range(3):   # close while a frame is being drawn
        with client.websocket_connect("/ws", headers=WS_HEADERS) as ws:
            ws.send_text(json.dumps(view_msg(tiny_scene(128), 1)))
    with client.websocket_connect("/ws", headers=WS_HEADERS) as ws:
        ws.send_text(json.dumps(view_msg(tiny_scene(32), 1)))
        (m, b), (m2, _) = _frames(ws, 2)
        assert m2["level"] == "full"
    assert client.get("/api/state").status_code == 200


def test_quality_budget_for_the_full_frame(client):
    """A named render budget (qjulia render --quality) chooses the full frame's settings;
    an unknown name is refused."""
    with client.websocket_connect("/ws", headers=WS_HEADERS) as ws:
        ws.send_text(json.dumps(view_msg(tiny_scene(32), 1, quality="nope")))
        m = json.loads(ws.receive_text())
        assert m["type"] == "error" and "quality" in m["message"]
        ws.send_text(json.dumps(view_msg(tiny_scene(32), 2, quality="draft")))
        (m1, _), (m2, b2) = _frames(ws, 2)
    assert m1["level"] == "coarse" and "quality" not in m1
    assert m2["level"] == "full" and m2["quality"]["ssaa"] >= 1 and m2["quality"]["predicted_psnr_db"] > 0
    assert decode_png(b2).shape[:2] == (32, 32)


def test_render_warnings_reach_the_page(client):
    """A view that misses the set says so with the frame (the render's warning)."""
    scene = tiny_scene(16).to_dict()
    scene["camera"].update(look_at=[50.0, 0.0, 0.0], distance=5.0)
    with client.websocket_connect("/ws", headers=WS_HEADERS) as ws:
        ws.send_text(json.dumps({"type": "view", "gen": 1, "scene": scene}))
        (m, _), = _frames(ws, 1)
    assert m["hit_fraction"] == 0 and m["warnings"]
