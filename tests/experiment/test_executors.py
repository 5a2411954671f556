"""Executors and ``drain``: every row an executor yields is stored, even when storing one fails."""

from __future__ import annotations

import pytest

from dualad_cli.experiment.config import RunConfig
from dualad_cli.experiment.executors import LocalPool, SerialExecutor, drain, local_executor


def echo(job, cfg, resources):
    return {"scenario_id": str(job)}


def interruptible(jobs):
    """An executor's generator as the pool behaves: an exception thrown in at a yield stops the
    work, the rows of jobs already finished elsewhere still come, then the exception."""
    try:
        for j in jobs:
            yield {"scenario_id": j}
    except BaseException:
        yield {"scenario_id": "finished-meanwhile"}
        raise


def test_an_interrupt_while_a_row_is_stored_still_stores_the_rows_finished_meanwhile():
    stored: list[str] = []

    def sink(row):
        stored.append(row["scenario_id"])
        if row["scenario_id"] == "b":
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        drain(interruptible(["a", "b", "c"]), sink)
    assert stored == ["a", "b", "finished-meanwhile"]


def test_the_serial_executor_stops_at_the_interrupt():
    stored: list[str] = []

    def sink(row):
        stored.append(row["scenario_id"])
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        drain(SerialExecutor(echo).run([1, 2, 3], RunConfig()), sink)
    assert stored == ["1"]


def test_one_worker_runs_in_process_more_use_a_pool():
    assert isinstance(local_executor(1), SerialExecutor)
    assert local_executor(3) == LocalPool(3)
    rows: list[dict] = []
    drain(local_executor(1, echo).run([1, 2], RunConfig()), rows.append)
    assert rows == [{"scenario_id": "1"}, {"scenario_id": "2"}]
