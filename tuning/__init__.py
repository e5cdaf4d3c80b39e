"""Optuna tuning of every method: samplers (``tuning.samplers``) and studies (``tuning.study``)."""
