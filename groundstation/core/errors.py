"""The one exception type that reaches the user as a one-line message (exit status 2)."""


class UserError(Exception):
    """Bad input from outside (file, CLI argument, bus message): shown as one line, no traceback."""


class ConfigError(UserError):
    """A config or scenario file that breaks its schema; the message names file and field."""
