"""Errors the command line reports in one line with exit status 2."""


class UsageError(ValueError):
    """Bad input (a command-line flag, a run folder in the way): reported by the command line in
    one line, exit status 2, nothing written. A ``ValueError``, like every bad-input error of the
    library."""


class PluginWarning(UserWarning):
    """A module named in ``UAV_MARL_PLUGINS`` could not be loaded (``uav_marl.methods.registry``)."""
