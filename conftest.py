"""Workspace-wide pytest configuration (every package's tests and ``tests/``).

Hypothesis: the property tests run under the ``bihap`` profile, which is deterministic
(``derandomize``: the same examples every run, so a failure in CI reproduces on the next run
and a passing suite stays passing) and has no per-example deadline (a loaded 2-core CI machine
stalls a single example for longer than Hypothesis' default 200 ms, which would fail the test
for its timing alone). To hunt for new counterexamples, run with the ``explore`` profile:
``./bihap test --hypothesis-profile=explore <paths>`` (a new random seed every run).
"""
from __future__ import annotations

from hypothesis import settings

settings.register_profile("bihap", derandomize=True, deadline=None)
settings.register_profile("explore", deadline=None)
settings.load_profile("bihap")
