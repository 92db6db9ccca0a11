"""Errors a user can fix; the command line prints them on one line and exits with status 2."""


class UserError(Exception):
    """Bad input: a missing or malformed file, an out-of-range argument, an unwritable path."""

    exit_code = 2


class Interrupted(UserError):
    """Ctrl-C / SIGTERM on a long job; progress was saved. Exit status 130, like the shell's."""

    exit_code = 130


def positive_float(text: str) -> float:
    """argparse type for a finite number > 0 (e.g. --temperature)."""
    import argparse
    import math

    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number, got '{text}'") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text}")
    return value


def seed_arg(text: str) -> int:
    """argparse type for --seed: a non-negative integer (numpy seeds cannot be negative)."""
    import argparse

    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"seed must be an integer, got '{text}'") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"seed must be >= 0, got {value}")
    return value
