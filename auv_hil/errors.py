"""Exception types raised at the edges (configuration files, wire input, numerics)."""


class ConfigError(ValueError):
    """A configuration file or value is wrong; the message names the file and the key."""


class ModelError(ArithmeticError):
    """A model evaluation cannot proceed (non-finite state, singular kinematics)."""
