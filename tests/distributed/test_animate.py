"""Animations (qjulia.distributed.frames, qjulia animate): the frames of a real 2-worker Dask
cluster are the frames rendered one by one; the paths are smooth and hit their keys; the
outputs (PNG folder, GIF, MP4) hold those frames; the cache resumes."""
import dataclasses

import numpy as np
import pytest

from conftest import EXAMPLES, decode_png, example_scene
from qjulia.cli import main
from qjulia.distributed.frames import animate, animation_frames, catmull_rom
from qjulia.rendering.image import encode_png
from qjulia.rendering.pipeline import render


def small(name="classic", n=96):
    s = example_scene(name)
    return dataclasses.replace(s, render=dataclasses.replace(s.render, width=n, height=n, ssaa=1))


def test_turntable_on_two_workers_equals_frames_rendered_one_by_one(tmp_path, dask2):
    scene = small()
    stats = animate(scene, f"{tmp_path}/frames/", frames=12, orbit=360.0, engine=dask2)
    assert stats["workers"] == 2 and stats["computed_frames"] == 12
    scenes, info = animation_frames(scene, 12, orbit=360.0)
    files = sorted((tmp_path / "frames").glob("frame_*.png"))
    assert len(files) == 12
    for s, p in zip(scenes, files):
        alone = render(s, iterations=info["iterations"]).image
        assert p.read_bytes() == encode_png(alone, s.render.bit_depth), p.name
    # a turntable: the frames differ, and a whole turn loops (frame 12 would be frame 0)
    imgs = [decode_png(p.read_bytes()) for p in files]
    assert not np.array_equal(imgs[0], imgs[3])
    eyes = np.array([s.camera.position for s in scenes])
    r = np.linalg.norm(eyes[:, :2] - np.asarray(scene.camera.look_at)[:2], axis=1)
    assert np.ptp(r) < 1e-9 and np.ptp(eyes[:, 2]) < 1e-9       # same elevation and distance
    az = np.degrees(np.unwrap(np.arctan2(eyes[:, 1], eyes[:, 0])))
    assert np.allclose(np.diff(az), 30.0)


def test_catmull_rom_passes_through_its_keys_and_is_smooth():
    keys = np.array([[0.0, 0.0], [1.0, 2.0], [3.0, 1.0], [4.0, 4.0]])
    t = np.linspace(0, 1, 301)
    p = catmull_rom(keys, t)
    assert np.allclose(catmull_rom(keys, np.array([0, 1 / 3, 2 / 3, 1.0])), keys)
    d = np.diff(p, axis=0)
    assert np.abs(np.diff(d, axis=0)).max() < 0.05 * np.abs(d).max()   # no kinks (a polyline: > 1)
    two = catmull_rom(keys[:2], t) - keys[0]               # two keys: on the segment between them
    u = keys[1] - keys[0]
    assert np.allclose(two[:, 0] * u[1] - two[:, 1] * u[0], 0) and np.all(np.diff(two @ u) >= 0)


def test_c_path_frames_follow_the_keys_with_one_bailout():
    keys = [(-0.2, 0.8, 0.0, 0.0), (-0.4, 0.6, 0.0, 0.0), (0.3, 0.5, 0.0, 0.0)]
    scenes, info = animation_frames(small(), 5, c_path=keys)
    assert scenes[0].julia.c == pytest.approx(keys[0]) and scenes[-1].julia.c == pytest.approx(keys[-1])
    assert scenes[2].julia.c == pytest.approx(keys[1])
    assert len({s.julia.bailout for s in scenes}) == 1
    assert len({s.camera.distance for s in scenes}) == 1


def test_cli_gif_mp4_and_cache(tmp_path, capsys):
    scene = str(EXAMPLES / "classic.toml")
    base = ["animate", scene, "--frames", "4", "--size", "48x48", "--ssaa", "1", "-q", "--orbit", "90"]
    assert main(base + ["-o", f"{tmp_path}/a.gif", "--cache", f"{tmp_path}/cache"]) == 0
    from PIL import Image
    im = Image.open(tmp_path / "a.gif")
    assert im.n_frames == 4 and im.size == (48, 48)
    assert main(base + ["-o", f"{tmp_path}/d/", "--cache", f"{tmp_path}/cache"]) == 0
    out = capsys.readouterr().out
    assert "4 from the cache" in out
    frames = sorted((tmp_path / "d").glob("*.png"))
    im.seek(2)
    g = np.asarray(im.convert("RGB")).astype(int)
    png = decode_png(frames[2].read_bytes())[..., :3].astype(int)
    assert np.abs(g - png).mean() < 12            # the GIF's palette of the same frame
    assert main(base + ["-o", f"{tmp_path}/a.mp4"]) == 0
    n, size = mp4_frames(tmp_path / "a.mp4")
    assert (n, size) == (4, (48, 48))


def mp4_frames(path):
    """(frames, (width, height)) of a video, read back by imageio-ffmpeg's ffmpeg."""
    import imageio_ffmpeg
    gen = imageio_ffmpeg.read_frames(str(path))
    meta = gen.__next__()
    n = sum(1 for _ in gen)
    return n, tuple(meta["size"])


@pytest.mark.parametrize("argv,msg", [
    (["--frames", "0"], "--frames: must be in"),
    (["--frames", "3", "--fps", "0"], "--fps: must be a positive number"),
    (["--frames", "3", "--c-path", "1,2,3"], "--c-path: each key needs 4"),
    (["--frames", "3", "--workers", "0"], "--workers: must be in"),
    (["--frames", "3", "--size", "49x48", "-o", "{d}/x.mp4"], "even width and height"),
    (["--frames", "3", "-o", "{d}/x.avi"], "x.avi"),
    (["--frames", "3", "-o", "{d}/no/such/dir/"], "does not exist"),
])
def test_bad_animate_flags_exit_2_with_one_line(tmp_path, capsys, argv, msg):
    argv = [a.format(d=tmp_path) for a in argv]
    if "-o" not in argv:
        argv += ["-o", f"{tmp_path}/x.gif"]
    rc = main(["animate", str(EXAMPLES / "classic.toml"), *argv])
    err = capsys.readouterr().err
    assert rc == 2 and msg in err and len(err.strip().splitlines()) == 1, err
    assert not any(p.is_file() for p in tmp_path.rglob("*"))
