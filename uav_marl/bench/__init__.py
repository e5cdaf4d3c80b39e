"""One evaluation harness for every controller: episode tasks and predictors (``harness``), the
episodes CSV (``store``), processes and Dask (``runner``), aggregates (``stats``), Fig. 7
(``plots``), and the ``evaluate`` and ``benchmark`` commands (``commands``)."""

#: Where the flat layout's ``uav_marl.evaluation`` names are defined now (``uav_marl.evaluation`` is
#: this package: ``from uav_marl.evaluation import summarize`` finds ``stats.summarize``).
_PARTS = ("commands", "harness", "store", "runner", "stats", "plots")


def __getattr__(name: str):
    import importlib

    if not name.startswith("_"):
        for part in _PARTS:
            module = importlib.import_module(f"{__name__}.{part}")
            if name in vars(module):
                return getattr(module, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
