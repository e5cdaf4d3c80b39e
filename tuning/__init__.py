"""Optuna tuning of every method: samplers (``tuning.samplers``), storage (``tuning.storage``),
pruning (``tuning.pruning``) and studies (``tuning.study``)."""
