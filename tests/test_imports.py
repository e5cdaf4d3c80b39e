"""Imports go one way: config -> world -> env -> controllers and policies -> harness -> learning,
tuning, experiments -> cli. Every import is read (function-level ones too), so none hides a cycle."""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

#: Layer of each module of the suite; a module may import only strictly lower layers.
LAYERS = {
    "uav_marl.errors": 0, "uav_marl.paths": 0, "uav_marl.threads": 0, "uav_marl.locks": 0, "uav_marl.memory": 0,
    "uav_marl.seeds": 0,
    "uav_marl.config": 1,
    "uav_marl.registry": 2,
    "uav_marl.belief": 3, "uav_marl.rewards": 3, "uav_marl.metrics": 3,
    "uav_marl.grid": 3.5, "uav_marl.world": 4,
    "uav_marl.render": 5,
    "uav_marl.env": 6, "uav_marl.wrappers": 6.2, "uav_marl.uav_search_track_v0": 6.5,
    "uav_marl": 7,  # the package: re-exports config, belief, env
    "uav_marl.rollout": 8, "uav_marl.vec_env": 8, "uav_marl.policies": 8, "uav_marl.predictors": 8.2,
    "baselines.base": 8, "baselines.perception": 8.5, "baselines.acmommt": 9, "baselines.aco": 9.5,
    "baselines.lawnmower": 9.5, "baselines.greedy": 9.5, "baselines.planner": 9, "baselines.references": 9.5,
    "baselines": 10,
    "uav_marl.harness": 10.6, "uav_marl.store": 10.7, "uav_marl.stats": 10.8, "uav_marl.plots": 10.8,
    "uav_marl.runner": 10.9, "uav_marl.evaluation": 11,
    "uav_marl.imitation": 10.5, "uav_marl.improve": 10.5,
    "uav_marl.runs": 11.5, "uav_marl.callbacks": 11.8,
    "uav_marl.learning": 12,
    "tuning": 13, "tuning.samplers": 13, "tuning.storage": 13, "tuning.pruning": 13.2, "tuning.study": 13.5,
    "uav_marl.report": 13.2, "uav_marl.convergence": 13.3, "uav_marl.figures": 13.3, "uav_marl.ablation": 13.4,
    "uav_marl.ceiling": 13.1, "uav_marl.experiments": 13.5,
    "uav_marl.cli": 14, "uav_marl.__main__": 15,
}


def modules():
    for folder in ("uav_marl", "baselines", "tuning"):
        for path in sorted((ROOT / folder).glob("*.py")):
            name = folder if path.stem == "__init__" else f"{folder}.{path.stem}"
            yield name, path


def imported(path: Path) -> set[str]:
    """Every suite module that ``path`` imports, at any depth in the file."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            # ``from pkg import sub`` imports the submodule ``pkg.sub``; ``from pkg import obj`` the package.
            subs = [f"{node.module}.{a.name}" for a in node.names if f"{node.module}.{a.name}" in LAYERS]
            names = subs if len(subs) == len(node.names) else [node.module] + subs
        else:
            continue
        out |= {n for n in names if n in LAYERS}
    return out


def test_every_module_has_a_layer():
    assert {name for name, _ in modules()} <= set(LAYERS)


@pytest.mark.parametrize("name,path", list(modules()), ids=[n for n, _ in modules()])
def test_imports_only_lower_layers(name, path):
    wrong = sorted(m for m in imported(path) if m != name and LAYERS[m] >= LAYERS[name])
    assert not wrong, f"{name} (layer {LAYERS[name]}) imports {wrong}, which are not below it"


@pytest.mark.parametrize("name,path", list(modules()), ids=[n for n, _ in modules()])
def test_no_module_imports_another_modules_private_names(name, path):
    """``from uav_marl.x import _y`` would read another module's private name; the names a module
    shares are public."""
    wrong = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.split(".")[0] in ("uav_marl", "baselines",
                                                                                               "tuning"):
            wrong += [f"{node.module}.{a.name}" for a in node.names if a.name.startswith("_")
                      and not a.name.startswith("__")]
    assert not wrong, f"{name} imports private names {wrong}"


#: Private names of other objects a module may read: the standard library's documented ones.
PRIVATE_ALLOWED = {"os._exit"}


@pytest.mark.parametrize("name,path", list(modules()), ids=[n for n, _ in modules()])
def test_no_module_reads_another_objects_private_attributes(name, path):
    """``obj._x`` on anything but ``self`` / ``cls`` / ``super()`` (a subclass overriding its base's
    hook, as SB3 policies do) reads another object's internals (as
    ``BatchedWorld`` once read ``World``'s tables, and the heartbeat Optuna's ``_trial_id``)."""
    wrong = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Attribute) and node.attr.startswith("_") and not node.attr.startswith("__"):
            owner = node.value.id if isinstance(node.value, ast.Name) else ast.unparse(node.value)
            if owner not in ("self", "cls", "super()") and f"{owner}.{node.attr}" not in PRIVATE_ALLOWED:
                wrong.append(f"line {node.lineno}: {owner}.{node.attr}")
    assert not wrong, f"{name} reads private attributes of other objects: {wrong}"
