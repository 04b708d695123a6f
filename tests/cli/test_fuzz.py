"""Property test of the command line: random scene files and random argument lists thrown at
``qjulia render / mesh / info / validate / cmap`` in-process.

The only outcomes allowed: success (validate: 0 or 1, its verdict), or exit 2 with exactly one
line on stderr ("qjulia: error: ..."); never an exception out of ``main``, never a traceback,
and never a changed pre-existing file: after exit 2 every file in the work directory is byte
for byte what it was and nothing was added; after a success only the outputs the arguments
name (and a mesh's sidecar, validate's images) may differ.

Scenes are random TOML documents (random tables, keys near the real ones, wrong types, huge
and tiny numbers, datetimes, deep nesting, truncation, non-UTF-8 bytes); argument lists mix
the real flags with good, bad and odd values, unknown flags and missing operands, in random
order. Runs are kept tiny: where the arguments do not set them, size, samples, iterations,
steps and resolution are capped by flags appended at the end (the random values of those flags
are small or invalid by construction), and --quiet keeps progress lines off stderr.
Deterministic: derandomised, a fixed number of examples per command, no example database.
"""
import contextlib
import io
import json
import math
import os
import shutil
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from qjulia.cli import main

def fuzz_settings(n: int) -> settings:
    return settings(max_examples=n, derandomize=True, database=None, deadline=None, print_blob=False,
                    suppress_health_check=list(HealthCheck))

# ----------------------------------------------------------------------------
# random TOML documents

REAL_KEYS = {
    "julia": ["c", "slice", "iterations", "bailout", "basis"],
    "camera": ["position", "look_at", "up", "fov", "distance", "zoom"],
    "render": ["width", "height", "epsilon", "step_scale", "max_steps", "ssaa", "mode", "shadows", "material",
               "ao", "fog", "glow", "transparent", "bit_depth", "palette", "exposure", "gamma", "normals"],
    "mesh": ["resolution", "level", "bounds", "block", "keep", "min_component_faces", "target_faces", "max_error"],
    "print": ["size_mm", "min_thickness_mm", "flat_base"],
    "light": ["direction", "color"],
}

NUMBERS = st.one_of(
    st.integers(-3, 20),
    st.integers(-10 ** 30, 10 ** 30),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0.0, -0.0, 1e-300, -1e-300, 5e-324, 1e300, 1.7976931348623157e308, 0.5, -0.2, 0.8, 40.0]),
)
SCALARS = st.one_of(NUMBERS, st.booleans(), st.text(max_size=8),
                    st.sampled_from(["auto", "pixel", "shaded", "soft", "gold", "trap", "largest"]))


def _near(key: str):
    """Keys near a real one: a letter dropped, doubled, swapped case, a suffix."""
    return st.one_of(st.just(key), st.just(key[:-1]), st.just(key + key[-1]), st.just(key.upper()),
                     st.just(key + "_x"), st.just(key.replace("_", "")))


VALUES = st.recursive(SCALARS, lambda inner: st.one_of(st.lists(inner, max_size=5),
                                                        st.dictionaries(st.text(max_size=4), inner, max_size=3)),
                      max_leaves=12)
VECTORS = st.lists(NUMBERS, min_size=0, max_size=5)


def _table(name):
    keys = REAL_KEYS.get(name, ["x"])
    key = st.one_of(st.sampled_from(keys).flatmap(_near), st.text(max_size=6))
    return st.dictionaries(key, st.one_of(VALUES, VECTORS, SCALARS), max_size=6)


def toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    return "{" + ", ".join(f"{json.dumps(k)} = {toml_value(x)}" for k, x in v.items()) + "}"


def toml_text(doc: dict) -> str:
    lines = []
    for name, table in doc.items():
        lines.append(f"[[{name}]]" if name == "light" else f"[{json.dumps(name) if name not in REAL_KEYS else name}]")
        lines += [f"{json.dumps(k)} = {toml_value(v)}" for k, v in table.items()]
    return "\n".join(lines) + "\n"


SECTION = st.one_of(st.sampled_from(sorted(REAL_KEYS)), st.sampled_from(sorted(REAL_KEYS)).flatmap(_near),
                    st.text(min_size=1, max_size=5))
DOCS = st.lists(SECTION, unique=True, max_size=4).flatmap(
    lambda names: st.fixed_dictionaries({k: _table(k) for k in names}))


def usually(k: int = 9):
    """True k times in k + 1 (hypothesis starts from and shrinks towards the first choice)."""
    return st.sampled_from([True] * k + [False])


def _f(lo, hi):
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False)


def _vec3(lo=-3.0, hi=3.0):
    return st.lists(_f(lo, hi), min_size=3, max_size=3)


#: plausible values of the real keys (a scene made of them is usually valid)
GOOD = {
    ("julia", "c"): st.one_of(st.lists(_f(-1, 1), min_size=4, max_size=4),
                              st.sampled_from([[-0.2, 0.8, 0, 0], [-1, 0.2, 0, 0], [0.18, 0.88, 0.24, 0.16], [0, 0, 0, 0]])),
    ("julia", "slice"): _f(-0.5, 0.5), ("julia", "bailout"): _f(2, 1e6),
    ("julia", "iterations"): st.one_of(st.integers(1, 10), st.just("auto")),
    ("camera", "position"): _vec3(), ("camera", "look_at"): _vec3(-0.5, 0.5), ("camera", "up"): _vec3(),
    ("camera", "fov"): _f(1, 170), ("camera", "distance"): st.one_of(st.just("auto"), _f(0.5, 10)),
    ("camera", "zoom"): _f(0.1, 10),
    ("render", "mode"): st.sampled_from(["shaded", "steps", "depth", "normals", "iterations"]),
    ("render", "material"): st.sampled_from(["classic", "gold", "porcelain"]),
    ("render", "ao"): st.sampled_from(["none", "steps", "trap", "de"]),
    ("render", "shadows"): st.sampled_from(["none", "hard", "soft"]),
    ("render", "palette"): st.sampled_from(["none", "trap", "iterations"]),
    ("render", "transparent"): st.booleans(), ("render", "bit_depth"): st.sampled_from([8, 16]),
    ("render", "epsilon"): st.one_of(st.just("pixel"), _f(1e-5, 1e-2)), ("render", "step_scale"): _f(0.05, 2),
    ("render", "fog"): _f(0, 3), ("render", "glow"): _f(0, 2), ("render", "exposure"): st.sampled_from([True, False, "auto"]),
    ("render", "normals"): st.sampled_from(["analytic", "central"]),
    ("mesh", "level"): st.one_of(st.just("auto"), _f(0.001, 0.2)),
    ("mesh", "bounds"): st.one_of(st.just("auto"), _f(0.3, 5), st.sampled_from([1e6, 1e-6])),
    ("mesh", "keep"): st.sampled_from(["largest", "all"]), ("mesh", "block"): st.sampled_from([4, 8, 16]),
    ("mesh", "target_faces"): st.integers(0, 500), ("mesh", "max_error"): _f(0, 2),
    ("print", "size_mm"): _f(1, 200), ("print", "flat_base"): st.booleans(), ("print", "min_thickness_mm"): _f(0, 3),
}
LIGHTS = st.lists(st.fixed_dictionaries({"direction": _vec3(), "color": _vec3(0, 1)}), min_size=1, max_size=2)


@st.composite
def good_doc(draw) -> dict:
    """A valid scene with a few plausible settings, sometimes one of them made bad."""
    doc = {"julia": {"c": [-0.2, 0.8, 0.0, 0.0], "iterations": 6}}
    for sec, key in draw(st.lists(st.sampled_from(sorted(GOOD)), max_size=4, unique=True)):
        doc.setdefault(sec, {})[key] = draw(GOOD[sec, key])
    if not draw(usually(3)):
        sec, key = draw(st.sampled_from(sorted(GOOD)))
        doc.setdefault(sec, {})[draw(_near(key))] = draw(st.one_of(VALUES, VECTORS))
    if draw(st.booleans()):
        doc["light"] = draw(LIGHTS)
    return doc


def toml_doc(doc: dict) -> str:
    """toml_text, with [[light]] lists written as arrays of tables."""
    lights = doc.pop("light", None)
    text = toml_text(doc)
    if isinstance(lights, list):
        for t in lights:
            text += toml_text({"light": t})
    elif lights is not None:
        text += toml_text({"light": lights})
    return text


@st.composite
def scene_bytes(draw) -> bytes:
    kind = draw(st.sampled_from(["good"] * 10 + ["random", "random", "deep", "truncated", "binary", "datetime",
                                                 "empty"]))
    if kind == "deep":
        n = draw(st.integers(50, 6000))
        return ("[julia]\nc = " + "[" * n + "]" * n + "\n").encode()
    if kind == "binary":
        return draw(st.binary(max_size=64)) + b"\xff\xfe[julia]\n"
    if kind == "empty":
        return b""
    text = toml_doc(draw(good_doc() if kind in ("good", "truncated", "datetime") else DOCS))
    if kind == "truncated":
        text = text[: draw(st.integers(0, len(text)))]
    if kind == "datetime":
        text += "[camera]\nfov = 1979-05-27T07:32:00Z\n"
    return text.encode("utf-8", "surrogatepass")


# ----------------------------------------------------------------------------
# random argument lists

JUNK = st.sampled_from(["", "abc", "nan", "inf", "-inf", "1e999", "-1", "0", "1,2", "0x10", "１", "--", "-",
                        "1e-320", "9" * 30, "auto", "pixel", "random", "x,y,z"])
NUM = st.one_of(JUNK, st.integers(-10 ** 6, 10 ** 6).map(str), st.floats().map(repr))


def mix(good, bad=NUM):
    """Mostly good values, sometimes bad ones (one bad flag makes the whole run an error)."""
    return st.one_of(good, good, good, good, good, bad)


def num(lo, hi):
    return mix(_f(lo, hi).map(repr))


def csv(n, lo=-1.0, hi=1.0):
    bad = st.lists(st.one_of(st.floats(), st.sampled_from([1e300, float("nan")])), min_size=n - 1,
                   max_size=n + 1).map(lambda v: ",".join(map(repr, v)))
    return mix(st.lists(_f(lo, hi), min_size=n, max_size=n).map(lambda v: ",".join(map(repr, v))),
               st.one_of(JUNK, bad))


def choice(*good, bad=("x", "")):
    return mix(st.sampled_from(good), st.sampled_from(bad))


def small(lo, hi, bad=()):
    return mix(st.integers(lo, hi).map(str), st.one_of(JUNK, st.sampled_from(bad or ("-3",))))


SIZE = mix(st.builds(lambda w, h: f"{w}x{h}", st.integers(1, 12), st.integers(1, 10)),
           st.sampled_from(["0x0", "-5x3", "99999x99999", "x", "8", "8x8x8", "1e3x2", ""]))
SCENE_FLAGS = {
    "--c": mix(st.sampled_from(["random", "random-dust", "-0.2,0.8,0,0", "0,0,0,0", "-1,0.2,0,0"]), csv(4)),
    "--seed": mix(st.integers(0, 2 ** 70).map(str), st.one_of(JUNK, st.integers(-5, -1).map(str))),
    "--iterations": mix(st.one_of(st.integers(1, 10).map(str), st.just("auto")), st.sampled_from(["0", "many", "1e3"])),
    "--bailout": num(2, 1e6), "--slice": num(-0.5, 0.5),
}
CAMERA_FLAGS = {"--orbit": csv(2, -90, 90), "--distance": mix(st.one_of(st.just("auto"), _f(0.5, 10).map(repr))),
                "--zoom": num(0.1, 10), "--look-at": csv(3, -0.5, 0.5), "--fov": num(1, 170)}
RENDER_FLAGS = {
    **SCENE_FLAGS, **CAMERA_FLAGS,
    "--size": SIZE, "--ssaa": small(1, 2, ("0", "17")),
    "--mode": choice("shaded", "steps", "depth", "normals", "iterations"),
    "--exposure": choice("auto", "on", "off"), "--epsilon": mix(st.one_of(st.just("pixel"), _f(1e-5, 1e-2).map(repr))),
    "--step-scale": num(0.05, 2), "--max-steps": small(1, 100, ("0", "10000000")),
    "--shadows": choice("none", "hard", "soft"), "--material": choice("classic", "gold", "porcelain"),
    "--palette": choice("none", "trap", "iterations"), "--ao": choice("none", "steps", "trap", "de"),
    "--fog": num(0, 3), "--glow": num(0, 2), "--transparent": None, "--bit-depth": choice("8", "16", bad=("12",)),
    "--backend": choice("numba", "numpy", bad=("cuda",)), "--max-memory-gb": num(0.001, 1e9),
}
MESH_FLAGS = {
    **SCENE_FLAGS,
    "--resolution": small(8, 16, ("100000", "4", "-1")),
    "--target-faces": small(0, 500),
    "--max-error": mix(st.one_of(_f(0.01, 3).map(repr), st.sampled_from(["0.1mm", "1mm"])),
                       st.sampled_from(["mm", "-1mm", "1e9mm", "0", "x"])),
    "--no-simplify": None, "--dense": None, "--colors": choice("trap", "iterations"),
    "--material": choice("classic", "gold", "chalk"),
    "--level": num(0.001, 0.3), "--bounds": mix(st.one_of(_f(0.3, 5).map(repr), st.sampled_from(["1e6", "1e-6"]))),
    "--size-mm": num(1, 200), "--min-thickness-mm": num(0, 3), "--flat-base": None,
    "--max-memory-gb": num(0.001, 1e9), "--validate": None, "--views": small(1, 2, ("0", "100000")),
    "--validate-size": choice("16x16", "8x8", bad=("0x0", "abc")),
}
VALIDATE_FLAGS = {**SCENE_FLAGS, **CAMERA_FLAGS, "--views": small(1, 2, ("0", "100000")),
                  "--size": choice("16x16", "8x8", bad=("0x0", "abc", "7x7")),
                  "--min-iou": num(0, 1), "--max-depth-err": num(0, 10)}
CMAP_FLAGS = {"--mark": csv(4), "--size": choice("200x200", "210x200", bad=("100x100", "abc", "200x0")),
              "--max-iter": small(1, 24, ("1000000", "0"))}
#: flags appended when the arguments leave them out, so every run stays tiny
CAPS = {"render": {"--size": "8x6", "--ssaa": "1", "--iterations": "6", "--max-steps": "64"},
        "mesh": {"--resolution": "8", "--iterations": "6", "--views": "1", "--validate-size": "16x16"},
        "validate": {"--views": "1", "--size": "16x16", "--iterations": "6"},
        "info": {}, "cmap": {"--size": "200x200", "--max-iter": "16"}}
OUTPUT_FLAGS = {"-o", "--output", "--json", "--buffers", "--images"}

#: files in the work directory before each run (name: bytes); "link.png" links to "out.png"
PRE = {"out.png": b"old png", "out.json": b'{"old": 1}', "out.npz": b"old npz", "out.stl": b"old stl",
       "out.stl.json": b'{"old": "sidecar"}', "out.glb": b"old glb", "keep.txt": b"keep me"}


def path_values(work: Path):
    names = ["out.png", "new.png", "out.json", "new.json", "out.npz", "new.npz", "out.stl", "new.stl", "out.glb",
             "new.3mf", "out.jpg", "link.png", "sub", "missing/x.png", "keep.txt", "", "out.stl.json",
             "odd\nname.png"]
    return st.sampled_from([str(work / n) if n else "" for n in names])


@st.composite
def argv_for(draw, cmd: str, work: Path):
    flags = {"render": RENDER_FLAGS, "mesh": MESH_FLAGS, "validate": VALIDATE_FLAGS, "cmap": CMAP_FLAGS,
             "info": SCENE_FLAGS}[cmd]
    extra = ["-o", "--frobnicate"] + ([] if cmd == "cmap" else ["--json"])
    names = draw(st.lists(st.sampled_from(sorted(flags) + extra), max_size=4))
    opts = []
    for name in names:
        if name in ("-o", "--json", "--buffers", "--images"):
            opts.append([name, draw(path_values(work))])
        elif name == "--frobnicate":
            if not draw(usually(3)):
                opts.append([name, draw(JUNK)])
        elif flags[name] is None:
            opts.append([name])
        else:
            opts.append([name, draw(flags[name])])
    if cmd == "info":
        opts = [o for o in opts if o[0] != "-o"]
        if not draw(usually(1)):
            opts.append(["--json"])
        else:
            opts = [o for o in opts if o[0] != "--json"]
    if cmd == "validate" and not draw(usually(2)):
        opts.append(["--images", str(work / draw(st.sampled_from(["sub", "missing", "keep.txt"])))])
    if cmd == "validate":
        opts = [o for o in opts if o[0] != "-o"]
    if cmd in ("render", "mesh", "cmap") and draw(usually()) and not any(o[0] == "-o" for o in opts):
        opts.append(["-o", str(work / {"render": "out.png", "mesh": "out.stl", "cmap": "new.png"}[cmd])])
    opts = draw(st.permutations(opts))
    argv = [cmd]
    if draw(usually(19) if cmd != "cmap" else usually(1)):
        argv.append(str(work / "s.toml"))
    if cmd == "validate" and draw(usually(19)):
        argv.append(str(work / draw(st.sampled_from(["v.stl", "v.stl", "r.stl", "t.stl", "none.stl", "sub", "out.stl"]))))
    for o in opts:
        argv += o
    for flag, value in CAPS[cmd].items():
        if flag not in argv:
            argv += [flag, value]
    if cmd in ("render", "mesh", "validate"):
        argv.append("--quiet")
    return argv


# ----------------------------------------------------------------------------
# the work directory and the check

@pytest.fixture(scope="module")
def work(tmp_path_factory):
    d = tmp_path_factory.mktemp("fuzz")
    src = d / "valid.toml"
    src.write_text("[julia]\nc = [-0.2, 0.8, 0.0, 0.0]\niterations = 6\n")
    with contextlib.redirect_stderr(io.StringIO()), contextlib.redirect_stdout(io.StringIO()):
        assert main(["mesh", str(src), "-o", str(d / "v.stl"), "--resolution", "12", "--no-simplify", "--quiet"]) == 0
    data = (d / "v.stl").read_bytes()
    inputs = {"v.stl": data, "v.stl.json": (d / "v.stl.json").read_bytes(), "t.stl": data[: len(data) // 3],
              "t.stl.json": (d / "v.stl.json").read_bytes()}
    for p in list(d.iterdir()):
        p.unlink()
    return Work(d, inputs)


class Work(tuple):
    """(directory, {name: bytes} of the input files); a short repr for hypothesis' reports."""

    def __new__(cls, d, inputs):
        return super().__new__(cls, (d, inputs))

    def __repr__(self):
        return f"Work({self[0]})"


def reset(d: Path, inputs: dict, scene: bytes, rstl: bytes, rside: bytes) -> dict:
    for p in d.iterdir():
        if p.is_dir() and not p.is_symlink():
            shutil.rmtree(p)
        else:
            p.unlink()
    files = {**PRE, **inputs, "s.toml": scene, "r.stl": rstl, "r.stl.json": rside}
    for name, data in files.items():
        (d / name).write_bytes(data)
    (d / "sub").mkdir()
    (d / "link.png").symlink_to(d / "out.png")
    return tree(d)


def tree(d: Path) -> dict:
    out = {}
    for p in sorted(d.rglob("*")):
        rel = str(p.relative_to(d))
        out[rel] = ("link", os.readlink(p)) if p.is_symlink() else ("dir",) if p.is_dir() else p.read_bytes()
    return out


def allowed_to_change(argv, d: Path) -> set:
    names = set()
    for i, a in enumerate(argv[:-1]):
        if a in OUTPUT_FLAGS or a.startswith("--output"):
            v = argv[i + 1]
            for p in (v, v + ".json"):
                try:
                    rel = str(Path(os.path.realpath(p)).relative_to(d))
                except ValueError:
                    continue
                names.add(rel)
            if a == "--images":
                names.add("*images*")
    return names


def check(argv, d: Path, before: dict):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main(argv)                       # any exception here fails the test
    e = err.getvalue()
    assert "Traceback" not in e, (argv, e)
    after = tree(d)
    if rc == 2:
        assert e.count("\n") == 1 and e.startswith("qjulia: error: "), (argv, e)
        assert after == before, (argv, e, set(after) ^ set(before))
        return rc
    ok = {0, 1} if argv[0] == "validate" else {0}
    assert rc in ok, (argv, rc, e)
    may = allowed_to_change(argv, d)
    images = "*images*" in may
    for name in set(before) | set(after):
        if name in may or (images and name.endswith(".png")) or name == "sub" and images:
            continue
        assert before.get(name) == after.get(name), (argv, name, e)
    for line in e.splitlines():     # a successful run may warn, never more than that
        assert line.startswith("qjulia: warning: "), (argv, e)
    return rc


RANDOM_FILES = st.one_of(st.binary(max_size=200), st.just(b"solid x\nendsolid x\n"), st.just(b"glTF\x02\x00\x00\x00"))
RANDOM_SIDECARS = st.one_of(st.binary(max_size=50), VALUES.map(lambda v: json.dumps({"stats": v}).encode()),
                            st.just(b'{"stats": {"scale_mm_per_unit": 1, "offset_mm": [0, 0, 0], "level": 0.1, '
                                    b'"voxel": 0.1, "iterations": 6}}'),
                            st.just(b"[" * 100000))


def fuzz(cmd, n):
    """The test of one command: n examples; both outcomes must be reached often (the
    generators are not vacuous: at least a tenth of the runs succeed and a tenth fail)."""
    @fuzz_settings(n)
    @given(data=st.data())
    def examples(work, outcomes, data):
        d, inputs = work
        scene = data.draw(scene_bytes(), label="scene")
        rstl, rside = data.draw(RANDOM_FILES, label="r.stl"), data.draw(RANDOM_SIDECARS, label="r.stl.json")
        before = reset(d, inputs, scene, rstl, rside)
        argv = data.draw(argv_for(cmd, d), label="argv")
        outcomes.append(check(argv, d, before))

    def test(work):
        outcomes = []
        examples(work, outcomes)
        ok = sum(rc != 2 for rc in outcomes)
        assert len(outcomes) >= n and n / 10 <= ok <= len(outcomes) - n / 10, (ok, len(outcomes))
    return test


test_fuzz_render = fuzz("render", 100)
test_fuzz_mesh = fuzz("mesh", 80)
test_fuzz_info = fuzz("info", 120)
test_fuzz_validate = fuzz("validate", 30)
test_fuzz_cmap = fuzz("cmap", 40)


def test_the_fuzz_setup_reaches_success_and_errors(work):
    """The generators are not vacuous: a plain render succeeds and writes, a bad one fails."""
    d, inputs = work
    before = reset(d, inputs, b"[julia]\nc = [-0.2, 0.8, 0.0, 0.0]\n", b"", b"")
    argv = ["render", str(d / "s.toml"), "-o", str(d / "out.png"), "--size", "8x6", "--iterations", "6", "--quiet"]
    assert check(argv, d, before) == 0 and (d / "out.png").read_bytes() != PRE["out.png"]
    before = reset(d, inputs, b"[julia]\niteratons = 3\n", b"", b"")
    assert check(["render", str(d / "s.toml"), "-o", str(d / "out.png"), "--quiet"], d, before) == 2
