"""Imports go one way, package by package: common -> sim -> methods -> envs and policy -> the
controllers -> bench -> learn -> tuning and experiments -> cli. Every import is read (function-level
ones too), so none hides a cycle; inside a package the modules form no cycle either."""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

#: Layer of each package (or module) of the suite; a module may import its own package and strictly
#: lower layers.
LAYERS = {
    "uav_marl.common": 0,
    "uav_marl.sim": 1,
    "uav_marl.methods": 2,
    "uav_marl.envs": 3, "uav_marl.policy": 3,
    "uav_marl": 3.5,  # the package: re-exports the scenario, the belief and the environments
    "baselines": 4,
    "uav_marl.bench": 5,
    "uav_marl.learn": 6,
    "tuning": 7, "uav_marl.experiments": 7,
    "uav_marl.cli": 8, "uav_marl.__main__": 9,
}


def modules():
    for folder in ("uav_marl", "baselines", "tuning"):
        for path in sorted((ROOT / folder).rglob("*.py")):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            yield ".".join(parts[:-1] if parts[-1] == "__init__" else parts), path


MODULES = dict(modules())


def unit(module: str) -> str:
    """The layered package (or module) ``module`` belongs to."""
    parts = module.split(".")
    for n in range(len(parts), 0, -1):
        if ".".join(parts[:n]) in LAYERS:
            return ".".join(parts[:n])
    raise KeyError(module)


def imported(path: Path) -> set[str]:
    """Every suite module that ``path`` imports, at any depth in the file."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            # ``from pkg import sub`` imports the submodule ``pkg.sub``; ``from pkg import obj`` the package.
            subs = [f"{node.module}.{a.name}" for a in node.names if f"{node.module}.{a.name}" in MODULES]
            names = subs if len(subs) == len(node.names) else [node.module] + subs
        else:
            continue
        out |= {n for n in names if n in MODULES}
    return out


def test_every_module_has_a_layer():
    for name in MODULES:
        unit(name)


@pytest.mark.parametrize("name,path", list(MODULES.items()), ids=list(MODULES))
def test_imports_only_lower_layers(name, path):
    here = unit(name)
    wrong = sorted(m for m in imported(path) if unit(m) != here and LAYERS[unit(m)] >= LAYERS[here])
    assert not wrong, f"{name} ({here}, layer {LAYERS[here]}) imports {wrong}, which are not below it"


def test_no_import_cycle_inside_a_package():
    graph = {name: {m for m in imported(path) if m != name and unit(m) == unit(name)}
             for name, path in MODULES.items()}
    done, stack = set(), []

    def visit(name):
        if name in stack:
            raise AssertionError("import cycle: " + " -> ".join(stack[stack.index(name):] + [name]))
        if name in done:
            return
        stack.append(name)
        for other in sorted(graph[name]):
            visit(other)
        stack.pop()
        done.add(name)

    for name in sorted(graph):
        visit(name)


def test_the_flat_layout_names_still_import_as_the_same_modules():
    import importlib
    import sys
    import warnings

    import uav_marl

    for old, new in uav_marl.MOVED.items():
        assert f"uav_marl.{new}" in MODULES, new
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)
            assert importlib.import_module(f"uav_marl.{old}") is importlib.import_module(f"uav_marl.{new}")
    from uav_marl.experiments import PAPER_STEPS, add_commands  # the old module's names, now in its commands
    from uav_marl.experiments.commands import add_commands as commands_add

    assert add_commands is commands_add and "fig7" in PAPER_STEPS
    sys.modules.pop("uav_marl.world")  # imported again, the old path warns
    with pytest.warns(DeprecationWarning, match="uav_marl.sim.world"):
        import uav_marl.world  # noqa: F401


@pytest.mark.parametrize("name,path", list(MODULES.items()), ids=list(MODULES))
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


@pytest.mark.parametrize("name,path", list(MODULES.items()), ids=list(MODULES))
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
