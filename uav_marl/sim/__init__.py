"""The simulator, batch-first and free of any RL library: the scenario (``config``), the grid and its
moves (``grid``), the paper's maps and the Bayes filter (``belief``), rewards and metrics, the world
and its step (``world``), episodes over any controller (``rollout``) and rendering (``render``)."""
