"""Every method by name: the registry's mechanism (``registry``: ``register``, ``get``, plugins) and
the built-in catalogue it holds once this package is imported (``catalogue``)."""

from uav_marl.methods import catalogue, registry  # noqa: F401  (the built-ins are registered on import)

# Then the user's plugins (``UAV_MARL_PLUGINS``), after the built-ins, so that their names reach the
# command line and its worker processes; what failed is kept for the command line to refuse on.
registry.PLUGIN_ERRORS.extend(registry.load_plugins(strict=False))
if registry.PLUGIN_ERRORS:
    import warnings

    from uav_marl.common.errors import PluginWarning

    for _message in registry.PLUGIN_ERRORS:
        warnings.warn(_message, PluginWarning, stacklevel=2)
