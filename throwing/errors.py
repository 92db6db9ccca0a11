"""Errors a user can fix; the command line prints them on one line and exits with status 2."""


class UserError(Exception):
    """Bad input: a missing or malformed file, an out-of-range argument, an unwritable path."""

    exit_code = 2
