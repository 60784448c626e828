"""How a long job reports how far it is (the CLI shows it; the pipeline does not print)."""

from __future__ import annotations

from collections.abc import Callable, Mapping


class Progress:
    """What a long job reports: ``step(name)`` as each file (or figure) is done, ``tick(name,
    startups, t_s)`` as a file's start-ups come (count so far, time into the recording)."""

    def total(self, n: int) -> None:
        """The number of steps, once it is known (figures to draw)."""

    def step(self, name: str) -> None:
        pass

    def tick(self, name: str, startups: int, t_s: float) -> None:
        pass


class Meter(Progress):
    """Progress as a fraction of the whole job, for a bar with a time remaining.

    Each file weighs its size in bytes (a figure weighs 1); within a file, the time into the
    recording over the time it spans (:func:`amtlog.io.span.recorded_span_s`) moves the bar
    as its start-ups come, so one long file does not read 0 % until it is done.
    ``show(done, total, label)`` is called on every change (``done`` and ``total`` in the
    weights' unit).
    """

    def __init__(
        self,
        show: Callable[[float, float, str], None],
        weights: Mapping[str, float] | None = None,
        spans_s: Mapping[str, float | None] | None = None,
    ) -> None:
        self._show = show
        self._weights = dict(weights or {})
        self._spans = dict(spans_s or {})
        self._total = float(sum(self._weights.values()))
        self._done = 0.0  # of the finished steps
        self._part: dict[str, float] = {}  # of the steps under way
        self._steps = 0

    @property
    def done(self) -> float:
        return self._done + sum(self._part.values())

    def total(self, n: int) -> None:
        self._total = float(n) if not self._weights else self._total
        self._show(self.done, self._total, "")

    def step(self, name: str) -> None:
        self._part.pop(name, None)
        self._done += self._weights.get(name, 1.0)
        self._steps += 1
        self._show(self.done, self._total, name)

    def tick(self, name: str, startups: int, t_s: float) -> None:
        span = self._spans.get(name)
        w = self._weights.get(name, 1.0)
        if span:
            # never back: a start-up may end past the block read last
            frac = min(max(t_s / span, 0.0), 0.999)
            self._part[name] = max(self._part.get(name, 0.0), w * frac)
            where = f"{_hours(t_s, span)}/{_hours(span, span)}"
        else:
            where = f"{_hours(t_s, t_s)} in"
        from amtlog.fmt import plural

        self._show(self.done, self._total, f"{name}: {plural(startups, 'start-up')}, {where}")


def _hours(t_s: float, scale_s: float) -> str:
    return f"{t_s:.0f} s" if scale_s < 600 else f"{t_s / 3600:.2f} h"
