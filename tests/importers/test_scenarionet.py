"""ScenarioNet pickles: read safely, nuScenes quirks fixed and recorded."""

from __future__ import annotations

import os
import pickle

import numpy as np
import pytest

from dualad_cli.errors import DualadError
from dualad_cli.scenario.importers import scenarionet
from tests.importers.conftest import require


class _Exploit:
    """Unpickling this would run a shell command."""

    def __reduce__(self):
        return (os.system, ("touch /tmp/dualad-pickle-exploit-ran",))


def test_a_pickle_that_would_run_code_is_refused_and_named(tmp_path):
    bad = tmp_path / "evil.pkl"
    bad.write_bytes(pickle.dumps({"tracks": {}, "map_features": {}, "x": _Exploit()}))
    with pytest.raises(DualadError, match=r"evil\.pkl.*refused to load (posix|os)\.system"):
        scenarionet.import_file(bad)
    assert not os.path.exists("/tmp/dualad-pickle-exploit-ran")


def test_numpy_arrays_and_builtin_containers_are_rebuilt(tmp_path):
    f = tmp_path / "ok.pkl"
    data = {"tracks": {"a": {"state": {"x": np.arange(3.0)}}}, "map_features": {},
            "meta": (1, [2.0], {"k": np.float64(3.5)})}
    f.write_bytes(pickle.dumps(data))
    back = scenarionet.safe_load(f)
    assert np.array_equal(back["tracks"]["a"]["state"]["x"], np.arange(3.0))
    assert back["meta"][2]["k"] == 3.5


def test_a_truncated_pickle_names_the_file(tmp_path):
    src = require("nuscenes_scenarionet") / "sd_nuscenes_v1.0-mini_scene-0757.pkl"
    cut = tmp_path / "cut.pkl"
    cut.write_bytes(src.read_bytes()[:5000])
    with pytest.raises(DualadError, match=r"cut\.pkl: .*(truncated|cannot read)"):
        scenarionet.import_file(cut)


def test_a_pickle_that_is_not_a_scenario_is_refused(tmp_path):
    f = tmp_path / "list.pkl"
    f.write_bytes(pickle.dumps([1, 2, 3]))
    with pytest.raises(DualadError, match="not a ScenarioNet scenario"):
        scenarionet.import_file(f)


def test_nuscenes_ego_size_swap_is_fixed_and_recorded():
    sc = scenarionet.import_file(require("nuscenes_scenarionet")
                                 / "sd_nuscenes_v1.0-mini_scene-0061.pkl")
    defaults = dict(sc.source.defaults)
    assert "swapped in the source (1.73 x 4.08)" in defaults["ego.length,ego.width"]
    assert sc.ego.params.length == pytest.approx(4.08)
    assert sc.ego.params.width == pytest.approx(1.73)
    assert sc.source.license.startswith("CC BY-NC-SA 4.0")
    assert "ego" not in sc.agents.ids, "the ego's own track is not an agent"
    # No real speed limits in nuScenes: the stated default is used and recorded.
    assert "map.lanes.speed_limit" in defaults
    assert {l.speed_limit for l in sc.map.lanes} == {50.0 / 3.6}
    # No connectivity in the source: derived geometrically, and most lanes are connected.
    assert "map.lanes.successors" in defaults
    assert np.mean([bool(l.successors) for l in sc.map.lanes]) > 0.7


def test_max_seconds_cuts_a_20_s_nuscenes_log_to_15_s():
    from dualad_cli.scenario.importers.common import ImportConfig

    sc = scenarionet.import_file(require("nuscenes_scenarionet")
                                 / "sd_nuscenes_v1.0-mini_scene-0655.pkl",
                                 ImportConfig(max_seconds=15.0))
    assert sc.num_steps == 151 and sc.timestamps[-1] == pytest.approx(15.0)
