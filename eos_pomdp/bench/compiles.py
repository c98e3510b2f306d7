"""Counting JAX compilations, from JAX's own compile events.

Every XLA compilation JAX asks for (a function, or an eager operation, met with new shapes, dtypes or static
arguments) records the event ``/jax/core/compile/backend_compile_duration``, whether the persistent compilation
cache then serves it or XLA compiles it anew; a call served by a function's in-memory cache records none. So the
count is what a new scene costs in compilations whatever the state of the disk cache::

    with CompileCounter() as counter:
        plan(belief, key)
    counter.count, counter.by_name.most_common(5)
"""

from __future__ import annotations

import collections

import jax

#: The event JAX records around every backend compilation (``jax._src.dispatch.BACKEND_COMPILE_EVENT``).
BACKEND_COMPILE_EVENT = "/jax/core/compile/backend_compile_duration"


class CompileCounter:
    """Counts the compilations made while it is active (a ``with`` block, or :meth:`start`/:meth:`stop`).

    ``count``: compilations; ``seconds``: their total duration (s); ``by_name``: a :class:`collections.Counter`
    of the compiled functions' names (``jit_<name>``; eager operations appear under their primitive's name)."""

    def __init__(self):
        self.count = 0
        self.seconds = 0.0
        self.by_name: collections.Counter[str] = collections.Counter()
        self._active = False

    def _listen(self, event: str, duration: float, **kwargs) -> None:
        if event == BACKEND_COMPILE_EVENT:
            self.count += 1
            self.seconds += duration
            self.by_name[str(kwargs.get("fun_name", "?"))] += 1

    def start(self) -> CompileCounter:
        if not self._active:
            jax.monitoring.register_event_duration_secs_listener(self._listen)
            self._active = True
        return self

    def stop(self) -> None:
        if self._active:
            jax.monitoring.unregister_event_duration_listener(self._listen)
            self._active = False

    def take(self) -> tuple[int, float, dict[str, int]]:
        """``(count, seconds, by_name)`` since the last :meth:`take` (or the start), and reset to zero."""
        out = (self.count, self.seconds, dict(self.by_name))
        self.count, self.seconds, self.by_name = 0, 0.0, collections.Counter()
        return out

    def __enter__(self) -> CompileCounter:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()


__all__ = ["BACKEND_COMPILE_EVENT", "CompileCounter"]
