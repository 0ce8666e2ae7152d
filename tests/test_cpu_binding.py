"""`--cpu-binding`: which CPUs a launch binds its children to (the rule; the real binding of
every thread of a running launch is tested in test_distributed.py)."""

from __future__ import annotations

import pytest

from zenswarm.launch import supervisor
from zenswarm.launch.supervisor import binding_cpus


@pytest.fixture
def two_cpus(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(supervisor, "usable_cpus", lambda: (0, 1))


@pytest.mark.usefixtures("two_cpus")
@pytest.mark.parametrize(
    ("binding", "n_processes", "cpus"),
    [
        ("auto", 12, (0, 1)),  # oversubscribed (paper-4 on 2 cores): bind
        ("auto", 2, ()),  # a CPU for each: leave them free (several launches may share the machine)
        ("round-robin", 2, (0, 1)),
        ("none", 12, ()),
    ],
)
def test_the_binding_rule(binding: supervisor.Binding, n_processes: int, cpus: tuple[int, ...]) -> None:
    assert binding_cpus(binding, n_processes) == cpus


@pytest.mark.usefixtures("two_cpus")
def test_auto_leaves_processes_of_uneven_work_free_and_round_robin_binds_them() -> None:
    """Under spatial interest a process's work follows where its UAVs fly: pinned, one core idles
    while the other queues (1000 UAVs: 1.6-1.7 ticks/s bound, 2.1-2.2 free)."""
    assert binding_cpus("auto", 13, uneven=True) == ()
    assert binding_cpus("round-robin", 13, uneven=True) == (0, 1)


def test_no_binding_where_the_platform_cannot_bind(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delattr(supervisor.os, "sched_setaffinity")
    assert supervisor.usable_cpus() == ()
    assert binding_cpus("auto", 100) == ()
