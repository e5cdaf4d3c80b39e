"""The paper's experiments and the studies beyond it: the ``experiment`` command and its
one-command paper run (``commands``), convergence (Fig. 4), the ablation, the ceiling, the figures
and the report tables."""
