"""The three kinds of error this project raises, one type each.

``auv-hil`` (``auv_hil.cli.main``) prints any of them as one line naming what went wrong and exits
with status 2, without a traceback.
"""


class ConfigError(ValueError):
    """A configuration file, flag or value is wrong; the message names the file and the key."""


class ServiceError(RuntimeError):
    """A run could not go on: a child process died or never answered, a socket was closed, an
    output could not be written."""


class NumericalError(ArithmeticError):
    """A model evaluation cannot proceed (non-finite state or wrench, singular kinematics)."""
