"""One evaluation harness for every controller: episode tasks and predictors (``harness``), the
episodes CSV (``store``), processes and Dask (``runner``), aggregates (``stats``), Fig. 7
(``plots``), and the ``evaluate`` and ``benchmark`` commands (``commands``)."""
