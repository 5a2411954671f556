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


def test_a_rerun_checks_only_the_files_that_changed(two_scenes, tmp_path, monkeypatch):
    from dualad_cli.experiment import scan

    files = [tmp_path / "a.json", tmp_path / "b.json", tmp_path / "bad.json"]
    shutil.copyfile(two_scenes / "lead.json", files[0])
    shutil.copyfile(two_scenes / "empty.json", files[1])
    files[2].write_text("{}")
    memo_path = tmp_path / "out" / scan.MEMO_FILE
    memo_path.parent.mkdir()
    memo = scan.ScanMemo(memo_path)
    first = check_files(files, 1, memo)
    memo.save()

    calls: list[str] = []
    real = scan.check_file
    monkeypatch.setattr(scan, "check_file", lambda f: calls.append(str(f)) or real(f))
    assert check_files(files, 1, scan.ScanMemo(memo_path)) == first and calls == []
    shutil.copyfile(two_scenes / "empty.json", files[0])  # a.json now holds another scene
    again = check_files(files, 1, scan.ScanMemo(memo_path))
    assert calls == [str(files[0])] and again[0].id == "empty" and again[1:] == first[1:]


def test_a_memo_of_other_checking_code_is_ignored(two_scenes, tmp_path, monkeypatch):
    import json

    from dualad_cli.experiment import scan

    f = tmp_path / "a.json"
    shutil.copyfile(two_scenes / "lead.json", f)
    memo_path = tmp_path / scan.MEMO_FILE
    stat = f.stat()
    memo_path.write_text(json.dumps({"checker": "older", "files": {
        str(f): [[stat.st_size, stat.st_mtime_ns, stat.st_ino], "forged", "t", []]}}))
    assert check_files([f], 1, scan.ScanMemo(memo_path))[0].id == "lead"
