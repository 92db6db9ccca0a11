"""Progress bars: the one place every tqdm bar of the project is made.

On a terminal a bar is tqdm's usual live bar on stderr. When stderr is not a terminal (a log
file, a pipe, CI) the bar prints whole lines, at most one every :data:`LOG_INTERVAL` seconds,
plus the first and the final state, so ``throwing data ... 2> log`` leaves a short readable log
instead of thousands of carriage-return updates. ``quiet=True`` (each command's ``--quiet``)
prints nothing; the returned bar still accepts ``update`` / ``set_postfix`` / ``close``.
"""

from __future__ import annotations

import sys

#: Seconds between two lines of a bar when stderr is not a terminal.
LOG_INTERVAL = 10.0
#: Width of a bar's line in a log.
LOG_COLUMNS = 100


class _Lines:
    """A file for tqdm that turns each carriage-return redraw into one line of its own."""

    def __init__(self, stream):
        self.stream = stream

    def write(self, s):
        s = s.replace("\r", "").rstrip()
        if s:
            self.stream.write(s + "\n")

    def flush(self):
        self.stream.flush()


def _log_bar_class():
    from tqdm import tqdm

    class LogBar(tqdm):
        """A bar for logs: a line only from an update LOG_INTERVAL s after the last one. A new
        postfix or description waits for the next line (tqdm redraws on every set_postfix by
        default), and no monitor thread forces extra redraws of a slow bar."""

        monitor_interval = 0

        def set_postfix(self, ordered_dict=None, refresh=True, **kwargs):
            super().set_postfix(ordered_dict, refresh=False, **kwargs)

        def set_postfix_str(self, s="", refresh=True):
            super().set_postfix_str(s, refresh=False)

        def set_description(self, desc=None, refresh=True):
            super().set_description(desc, refresh=False)

    return LogBar


def is_terminal(stream=None) -> bool:
    """Whether `stream` (default stderr) is an interactive terminal."""
    stream = sys.stderr if stream is None else stream
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):  # closed or not a real file
        return False


def bar(total=None, *, desc=None, unit="it", initial=0, quiet=False, leave=True, file=None, **kw):
    """A tqdm progress bar on stderr (or `file`); see the module docstring for its log mode.

    Args: total / desc / unit / initial / leave and any other keyword: as for ``tqdm.tqdm``;
    quiet: print nothing at all.
    """
    from tqdm import tqdm

    stream = sys.stderr if file is None else file
    if quiet:  # no monitor thread for a bar that never draws (tqdm starts one per process otherwise)
        return type("QuietBar", (tqdm,), {"monitor_interval": 0})(total=total, initial=initial, disable=True, **kw)
    if is_terminal(stream):
        return tqdm(total=total, desc=desc, unit=unit, initial=initial, leave=leave, file=stream, **kw)
    for k in ("dynamic_ncols", "mininterval", "maxinterval", "miniters", "ncols", "ascii"):  # the log's own
        kw.pop(k, None)
    # A log keeps the final state (leave), and lines at most every LOG_INTERVAL seconds.
    return _log_bar_class()(total=total, desc=desc, unit=unit, initial=initial, leave=True, file=_Lines(stream),
                            mininterval=LOG_INTERVAL, miniters=1, ncols=LOG_COLUMNS, ascii=True, **kw)
