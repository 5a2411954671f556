"""`idm` and `pdm-closed` drive like the originals: nuPlan's IDMPlanner and tuplan_garage's
PDMClosedPlanner, whose closed-loop rollouts (non-reactive, nuPlan's controller, same scenarios)
are in ../shared/reference/original-planners.

On the suite scenarios the rear axle stays within 0.1 m of the original's at every step; on
every scenario, real logs included, the CLS is within 0.01 of the original's. The remaining
differences, each explained in docs/planners.md, are listed in KNOWN as strict expected failures:
fixing one makes its test pass and the strict mark fails it, so the list stays true.
"""

from __future__ import annotations

import pytest

from tests.planners.originals import REFERENCE, compare, load, reference_ids, scenario_files

pytestmark = [pytest.mark.slow,
              pytest.mark.skipif(not REFERENCE.is_dir(),
                                 reason=f"original planners' rollouts not found at {REFERENCE.resolve()}")]

POSITION_TOL_M = 0.1
CLS_TOL = 0.01

#: (planner, scenario id, check) -> why it still differs (docs/planners.md, "Remaining differences").
KNOWN: dict[tuple[str, str, str], str] = {}


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    return scenario_files(tmp_path_factory.mktemp("original-planners"))


def _cases():
    out = []
    for planner in ("idm", "pdm-closed"):
        for sid in reference_ids(planner):
            checks = ("position", "cls") if sid.startswith("synth-") else ("cls",)
            for check in checks:
                reason = KNOWN.get((planner, sid, check))
                marks = [pytest.mark.xfail(strict=True, reason=reason)] if reason else []
                out.append(pytest.param(planner, sid, check, marks=marks, id=f"{planner}-{sid}-{check}"))
    return out


_RESULTS: dict[tuple[str, str], object] = {}


def _compared(planner: str, sid: str, files):
    key = (planner, sid)
    if key not in _RESULTS:
        if sid not in files:
            pytest.skip(f"{sid}: the scenario is not in ../shared (suite-seed5 or data)")
        _RESULTS[key] = compare(planner, planner, load(files[sid]))
    return _RESULTS[key]


@pytest.mark.parametrize(("planner", "sid", "check"), _cases())
def test_drives_like_the_original(planner, sid, check, files):
    c = _compared(planner, sid, files)
    if check == "position":
        assert c.max_position_diff < POSITION_TOL_M, (
            f"{planner} on {sid}: {c.max_position_diff:.3f} m from the original "
            f"(first > 0.1 m at sample {c.first_diff_step})")
    else:
        assert abs(c.cls_ours - c.cls_original) <= CLS_TOL, (
            f"{planner} on {sid}: CLS {c.cls_ours:.3f}, original {c.cls_original:.3f}")
