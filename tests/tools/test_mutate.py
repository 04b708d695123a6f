"""The mutation list of tools/mutate.py stays applicable: every snippet is found exactly once
in the current tree, every replacement still compiles, every test selection exists."""
import importlib.util
import sys

import pytest

from conftest import ROOT

spec = importlib.util.spec_from_file_location("mutate", ROOT / "tools" / "mutate.py")
mutate = importlib.util.module_from_spec(spec)
sys.modules.setdefault("mutate", mutate)   # dataclasses look their module up
spec.loader.exec_module(mutate)


def test_enough_named_mutants():
    names = [m.name for m in mutate.MUTANTS]
    assert len(names) >= 30 and len(set(names)) == len(names)
    areas = {n.split(":")[0] for n in names}
    assert {"kernel", "grid", "sampler", "weld", "predicate", "gate", "writer", "validate", "cli", "twin",
            "tracer"} <= areas


@pytest.mark.parametrize("m", mutate.MUTANTS, ids=lambda m: m.name)
def test_snippet_found_exactly_once(m):
    path = ROOT / m.file
    assert path.exists(), f"{m.file} is gone: update the mutant {m.name!r} in tools/mutate.py"
    text = path.read_text()
    n = text.count(m.original)
    assert n == 1, f"mutant {m.name!r}: snippet found {n} times in {m.file}; update tools/mutate.py"
    assert m.replacement != m.original
    compile(text.replace(m.original, m.replacement), m.file, "exec")
    assert (ROOT / m.tests[0]).exists(), m.tests
    assert m.tests[1:2] in ((), ("-k",))
