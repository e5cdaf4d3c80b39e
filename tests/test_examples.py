"""The recipes for other MARL libraries (``examples/``) whose client installs with the test extra."""

import importlib.util
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def load(name: str):
    spec = importlib.util.spec_from_file_location(name, EXAMPLES / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


def test_torchrl_recipe_trains_with_masks_honoured():
    pytest.importorskip("torchrl")
    result = load("torchrl_recipe").main(["--iterations", "2", "--frames", "200", "--max-steps", "20"])
    assert len(result["rewards"]) == 2 and result["off_grid"] == 0


def test_masking_recipe_masks_and_its_count_would_see_a_missing_mask():
    recipe = load("masking_recipe")
    assert recipe.main(["--iterations", "2", "--max-steps", "20"])["off_grid"] == 0
    assert recipe.main(["--iterations", "2", "--max-steps", "20", "--no-mask"])["off_grid"] > 0
