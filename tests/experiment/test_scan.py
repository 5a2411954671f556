"""Scenario files are checked before the first job, in parallel when there are many: the
outcome (ids, types, problems, order) is that of the serial scan."""

from __future__ import annotations

import shutil

from dualad_cli.experiment.scan import PARALLEL_MIN_FILES, check_files


def test_a_parallel_scan_gives_the_serial_outcome_in_file_order(two_scenes, tmp_path):
    files = []
    for i in range(PARALLEL_MIN_FILES + 2):
        src = two_scenes / ("lead.json" if i % 2 else "empty.json")
        files.append(tmp_path / f"{i:03d}.json")
        shutil.copyfile(src, files[-1])
    (tmp_path / "005.json").write_text('{"not": "a scenario"}')
    serial = check_files(files, workers=1)
    assert check_files(files, workers=2) == serial
    assert [c.id for c in serial[:4]] == ["empty", "lead", "empty", "lead"]
    bad = serial[5]
    assert bad.id is None and bad.problems and all(p.startswith(str(files[5])) for p in bad.problems)
