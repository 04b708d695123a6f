import os
import sys
from pathlib import Path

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
