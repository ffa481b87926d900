"""The one base class of the mistakes a user can put right: a bad option, calibration, cycle, DBC,
trace or run directory, a bus that is not there.

Each module raises its own error class (`config.ConfigError`, `bus.codec.ContractError`, ...),
derived from `UserError` as well as from the built-in class it always had, so that the commands
print its message as one line and exit with status 2, never a traceback, and catch it without
importing every module that may raise one (a process imports only what its verb uses).
"""


class UserError(Exception):
    """A mistake the user can correct, said in one line by its message."""
