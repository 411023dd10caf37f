"""The progress bar of a long call: one step per named stage, every stage declared up front, so
that the bar reaches 100 % when the last stage ends and not before. Warnings raised while the bar
is drawn are held until it closes: printed mid-bar they would share its line."""

from __future__ import annotations

import warnings
from contextlib import contextmanager
from typing import Any, Iterator, Sequence

from tqdm.auto import tqdm

__all__ = ["Stages"]

# No remaining-time estimate: the stages differ in cost by orders of magnitude (the first residual check
# imports scipy.stats), so tqdm's rate would mislead; the postfix names the stage running.
_FORMAT = "{l_bar}{bar}| {n_fmt}/{total_fmt} stages [{elapsed}{postfix}]"


class Stages:
    """A tqdm bar on stderr over ``labels``, drawn at every stage (``enabled=False``: nothing drawn).

    ``with bar.stage(label):`` runs one stage: the bar shows ``label`` while it runs and counts it
    when it ends; stages run in the declared order, so a caller can declare its own stages after
    those of a call it passes the bar to (``identify(..., progress=bar)``). Use it as a context
    manager: it closes the bar, then shows the warnings raised meanwhile (the active filters applied
    them when raised)."""

    def __init__(self, labels: Sequence[str], *, desc: str, enabled: bool = True) -> None:
        self.labels = tuple(labels)
        self._done = 0
        self._catch: warnings.catch_warnings | None = None
        self._held: list[warnings.WarningMessage] = []
        self._bar = tqdm(total=len(self.labels), desc=desc, disable=not enabled, mininterval=0, bar_format=_FORMAT)

    @property
    def shown(self) -> bool:
        """Whether the bar is drawn."""
        return not self._bar.disable

    @contextmanager
    def stage(self, *labels: str) -> Iterator[None]:
        """Run the next declared stage (several labels: the next few, run as one block)."""
        upcoming = self.labels[self._done:self._done + len(labels)]
        assert labels and labels == upcoming, (labels, self.labels, self._done)
        self._bar.set_postfix_str(", ".join(labels))
        yield
        self._done += len(labels)
        if self._done == len(self.labels):
            self._bar.set_postfix_str("done", refresh=False)
        self._bar.update(len(labels))

    def __enter__(self) -> "Stages":
        if self.shown:
            self._catch = warnings.catch_warnings(record=True)
            self._held = self._catch.__enter__()
        return self

    def __exit__(self, *exc: Any) -> None:
        self._bar.close()
        if self._catch is not None:
            self._catch.__exit__(*exc)
            for w in self._held:  # through showwarning, not warn: the filters ("once" among them) have already run
                warnings.showwarning(w.message, w.category, w.filename, w.lineno, w.file, w.line)
