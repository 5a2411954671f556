"""Hand-written results rows for table and selection tests."""

from __future__ import annotations


def row(scenario_id, score, *, planner="idm", llm="none", mode="r", status="ok",
        scenario_type="t", encoder="none", scenario_file=None):
    return {"scenario_id": scenario_id, "scenario_type": scenario_type, "planner": planner,
            "llm": llm, "encoder": encoder, "mode": mode, "status": status,
            "failure_reason": "" if status == "ok" else "boom",
            "score": "" if score is None else repr(float(score)),
            "scenario_file": scenario_file or f"/data/{scenario_id}.json"}
