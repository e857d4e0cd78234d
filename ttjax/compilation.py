"""Counting JAX's traces and XLA compilations by function, through JAX's public monitoring events
(``jax.monitoring``): to show that a setting is data (it runs through an existing program, no new trace) and to
report where a command's time goes without timing it (counts do not depend on the machine's load).

A trace is JAX turning a Python function into a program for new argument shapes, dtypes or static values; it
happens in every process (the persistent compilation cache keeps the XLA compile, not the trace). See
docs/estimation.md#fit-time.
"""

from __future__ import annotations

import collections
import contextlib
import dataclasses
from collections.abc import Callable, Iterator

import jax.monitoring

__all__ = ["Compilations", "count_compilations"]

_TRACE = "/jax/core/compile/jaxpr_trace_duration"
_LOWER = "/jax/core/compile/jaxpr_to_mlir_module_duration"
_COMPILE = "/jax/core/compile/backend_compile_duration"


@dataclasses.dataclass
class Compilations:
    """What JAX traced and compiled inside :func:`count_compilations`.

    Attributes:
      traces: {function name: number of traces}; lowerings and compiles: {program name ("jit(name)"): count}
        (a compile that the persistent cache answers still counts; ``seconds`` says how long it took).
      seconds: {"trace", "lower", "compile": total seconds of each stage} (load-dependent).
    """

    traces: collections.Counter = dataclasses.field(default_factory=collections.Counter)
    lowerings: collections.Counter = dataclasses.field(default_factory=collections.Counter)
    compiles: collections.Counter = dataclasses.field(default_factory=collections.Counter)
    seconds: dict[str, float] = dataclasses.field(default_factory=lambda: {"trace": 0.0, "lower": 0.0, "compile": 0.0})

    def traces_of(self, fn: Callable) -> int:
        """How often ``fn`` (a ``jax.jit`` function, or a plain one traced inside another) was traced."""
        return self.traces[getattr(fn, "__name__", str(fn))]

    def record(self, event: str, seconds: float, **kwargs) -> None:
        """The listener of JAX's duration events: count a trace, lowering or compile of ``kwargs["fun_name"]``."""
        name = str(kwargs.get("fun_name", "?"))
        for key, stage, counter in (
            (_TRACE, "trace", self.traces),
            (_LOWER, "lower", self.lowerings),
            (_COMPILE, "compile", self.compiles),
        ):
            if event == key:
                counter[name] += 1
                self.seconds[stage] += float(seconds)


@contextlib.contextmanager
def count_compilations() -> Iterator[Compilations]:
    """Count the traces, lowerings and XLA compilations inside the block, by function name::

        with count_compilations() as seen:
            run_filter(trials, params, other_config)
        assert seen.traces_of(filter_batch) == 0    # the config is data: no new program

    Counts every thread of the process (run nothing else meanwhile to attribute them)."""
    seen = Compilations()
    jax.monitoring.register_event_duration_secs_listener(seen.record)
    try:
        yield seen
    finally:
        jax.monitoring.unregister_event_duration_listener(seen.record)
