"""How a long job reports how far it is (the CLI shows it; the pipeline does not print)."""

from __future__ import annotations


class Progress:
    """What a long job reports: ``step(name)`` as each file (or figure) is done, ``tick(name,
    startups, t_s)`` as a file's start-ups come (count so far, time into the recording)."""

    def total(self, n: int) -> None:
        """The number of steps, once it is known (figures to draw)."""

    def step(self, name: str) -> None:
        pass

    def tick(self, name: str, startups: int, t_s: float) -> None:
        pass
