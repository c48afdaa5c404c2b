"""The one exception type the CLI turns into ``Error: …`` and exit code 1."""


class SandwarpError(Exception):
    """Bad user input or an unrecoverable condition the user can fix (message is one line)."""
