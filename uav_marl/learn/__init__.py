"""Training a learned method: what a run is and its folder (``runs``), SB3 callbacks
(``callbacks``), cloning and DAgger (``imitation``), the policy-improvement step (``improve``) and
the ``train`` command (``train``)."""
