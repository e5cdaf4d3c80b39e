"""The paper's experiments and the studies beyond it: the ``experiment`` command and its
one-command paper run (``commands``), convergence (Fig. 4), the ablation, the ceiling, the figures
and the report tables."""


def __getattr__(name: str):
    """The flat layout's ``uav_marl.experiments`` module is ``commands`` now: its names are found
    there (``from uav_marl.experiments import add_commands`` still works)."""
    import importlib

    module = importlib.import_module(f"{__name__}.commands")
    if not name.startswith("_") and name in vars(module):
        return getattr(module, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
