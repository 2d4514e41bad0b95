"""Progress of long computations: tqdm bars on a terminal, plain lines elsewhere.

One helper, :func:`progress`, serves the engines (batched sweeps, boundaries, Pareto levels,
co-design iterations) and the study kinds; ``--quiet`` silences it.
"""

from __future__ import annotations

import os
import weakref

__all__ = ["progress"]


def progress(iterable=None, quiet=False, desc="", total=None, unit="it"):
    """Progress over ``iterable`` (or, with ``iterable=None``, advanced by ``update(n)``).

    The one progress helper of vipopt; every study kind and engine reports through it.

    - ``quiet``: nothing is written.
    - stderr is a terminal: a tqdm bar that is removed when done; bars opened inside another
      one stack below it.
    - stderr is not a terminal (a log file, a pipe, CI): plain lines, never escape codes, such
      as ``sweep: 120/750 points (16 %), 3 s``, prefixed by the bars it runs inside
      (``attitude study 5/7 > feasibility map: ...``). A line is written each time another
      10 % is done, but at most one a second, and at least every 5 s while the count moves;
      a last line says when a bar that ran for a second or more is done. The environment
      variable ``VIPOPT_PROGRESS_SECONDS`` sets the 5 s (the one second is a fifth of it; 0
      writes every 10 % step and the last line of every bar).

    Parameters
    ----------
    iterable : iterable, optional
    quiet : bool
    desc : str
    total : int, optional
        ``len(iterable)`` by default; unknown totals are counted without a percentage.
    unit : str
        What is counted (``"points"``, ``"iterations"``).

    Returns
    -------
    An iterable with ``update(n=1)``, ``close()`` and use as a context manager.
    """
    if total is None and iterable is not None:
        try:
            total = len(iterable)
        except TypeError:
            total = None
    if quiet:
        return _SilentProgress(iterable)
    if _stderr_is_terminal():
        from tqdm import tqdm

        return tqdm(iterable, desc=desc, total=total, leave=False, unit=unit)
    return _PlainProgress(iterable, desc, total, unit)


def _stderr_is_terminal():
    import sys

    try:
        return sys.stderr is not None and sys.stderr.isatty()
    except (AttributeError, ValueError, OSError):  # closed or replaced by an object without isatty
        return False


class _SilentProgress:
    """The progress of a quiet run: iterates and counts, writes nothing."""

    def __init__(self, iterable):
        self.iterable, self.n = iterable, 0

    def __iter__(self):
        return iter(self.iterable)

    def update(self, n=1):
        self.n += n

    def close(self):
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


#: Plain progress bars open now, outermost first (their descriptions prefix an inner bar's lines);
#: weak references, so a bar left open by an error goes away with it.
_PLAIN_OPEN = []


def _open_bars():
    return [b for b in (r() for r in _PLAIN_OPEN) if b is not None and not b.closed]


class _PlainProgress:
    """Progress as plain lines on stderr (see :func:`progress`)."""

    clock = staticmethod(__import__("time").monotonic)

    def __init__(self, iterable, desc, total, unit):
        self.iterable, self.desc, self.total, self.unit = iterable, desc, total, unit
        self.n, self.closed, self.printed = 0, False, False
        try:
            self.every = max(0.0, float(os.environ.get("VIPOPT_PROGRESS_SECONDS", "5")))
        except ValueError:
            self.every = 5.0
        self.start = self.last = self.clock()
        self._step = 0  # tenths of the total reported so far
        _PLAIN_OPEN[:] = [r for r in _PLAIN_OPEN if r() is not None and not r().closed]
        _PLAIN_OPEN.append(weakref.ref(self))

    def __iter__(self):
        try:
            for item in self.iterable:
                yield item
                self.update(1)
        except BaseException:  # an error or a loop left early (GeneratorExit): no 'done' line
            self.close(done=False)
            raise
        self.close()

    def __enter__(self):
        return self

    def __exit__(self, exc_type, *exc):
        self.close(done=exc_type is None)
        return False

    def _position(self):
        """'5/7' for a bar other bars run inside of: the item being worked on."""
        current = self.n if self.total and self.n >= self.total else self.n + 1
        return f"{current}/{self.total}" if self.total else f"{current}"

    def _line(self, now, done=False):
        bars = _open_bars()
        outer = bars[:bars.index(self)] if self in bars else []
        prefix = "".join(f"{p.desc} {p._position()} > " for p in outer if p.desc)
        count = f"{self.n}/{self.total} {self.unit}" if self.total else f"{self.n} {self.unit}"
        if self.total:
            count += f" ({100 * self.n / self.total:.0f} %)"
        elapsed = now - self.start
        tail = f", done in {elapsed:.1f} s" if done else f", {elapsed:.0f} s"
        return f"{prefix}{self.desc}: {count}{tail}"

    def _write(self, now, done=False):
        import sys

        stream = sys.stderr
        if stream is None:
            return
        try:
            stream.write(self._line(now, done) + "\n")
            stream.flush()
        except (OSError, ValueError):  # a closed pipe: progress is never worth a crash
            pass
        self.printed, self.last = True, now

    def update(self, n=1):
        if self.closed:
            return
        self.n += n
        now = self.clock()
        step = int(10 * self.n / self.total) if self.total else 0
        since = now - self.last
        if self.total and self.n >= self.total:
            return  # the last line is close()'s
        if (step > self._step and since >= self.every / 5) or (n and self.every and since >= self.every):
            self._step = max(step, self._step)
            self._write(now)

    def close(self, done=True):
        if self.closed:
            return
        now = self.clock()
        if done and (self.printed or now - self.start >= self.every / 5):
            self._write(now, done=True)
        self.closed = True
        _PLAIN_OPEN[:] = [r for r in _PLAIN_OPEN if r() is not None and not r().closed]
