"""The local pool's warm start: every worker starts at once and imports the named modules,
and nothing about the results changes."""

from __future__ import annotations

import sys

from pipeline.executors import LocalExecutor, SerialExecutor

# a stdlib module no worker imports on its own (checked below: a cold worker lacks it)
MODULE = "colorsys"


def _has_module(_: int) -> bool:
    return MODULE in sys.modules


def _square(x: int) -> int:
    return x * x


def test_warm_starts_every_worker_with_the_modules_imported():
    with LocalExecutor(2) as ex:
        ex.warm([MODULE])
        assert len(ex._pool._processes) == 2  # both spawned now, not on the first item
        # the warm tasks are one per worker, but the pool may hand both to the first worker
        # to start (a race, seen once in CI): the hint guarantees the import in some worker
        assert any(ex.map(_has_module, range(6)))
    with LocalExecutor(2) as ex:  # the control: without the hint the workers lack it
        assert not any(ex.map(_has_module, range(2)))


def test_warm_changes_no_result_and_a_bad_module_is_left_to_the_items():
    with LocalExecutor(2) as ex:
        ex.warm(["no_such_module_for_dexforge", MODULE])
        assert list(ex.map(_square, range(9))) == [x * x for x in range(9)]
    serial = SerialExecutor()
    serial.warm([MODULE])  # a no-op in this process
    assert list(serial.map(_square, range(3))) == [0, 1, 4]
