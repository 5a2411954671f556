"""Scenario files are read before the first job: their headers (id, type), or a full check
when a header does not read, in parallel when there are many; the outcome (ids, types,
problems, order) is that of the serial scan."""

from __future__ import annotations

import gzip
import json
import shutil

from dualad_cli.experiment.scan import PARALLEL_MIN_FILES, FileCheck, check_files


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


def corrupt_deep_inside(src, dst):
    """A copy of ``src`` whose header is fine but whose first agent's x track holds a string
    (``dualad validate`` names agents[0].x[3])."""
    doc = json.loads(src.read_text())
    doc["agents"][0]["x"][3] = "oops"
    dst.write_text(json.dumps(doc))  # the writer's key order: the header keys come first


def test_the_scan_reads_the_header_of_a_file_and_leaves_its_full_check_to_the_job(two_scenes,
                                                                                   tmp_path):
    from dualad_cli.experiment.scan import full_check, read_header

    bad = tmp_path / "bad.json"
    corrupt_deep_inside(two_scenes / "lead.json", bad)
    assert read_header(bad) == FileCheck("lead", "following_lane_with_lead", ())
    assert read_header(two_scenes / "empty.json") == full_check(two_scenes / "empty.json")
    assert full_check(bad).problems == (f"{bad}: agents[0].x[3]: must be a number",)


def test_a_header_that_does_not_read_gets_the_full_check_before_the_run(two_scenes, tmp_path):
    from dualad_cli.experiment.scan import check_file, full_check, read_header

    doc = json.loads((two_scenes / "lead.json").read_text())
    reordered = tmp_path / "reordered.json"  # another writer's key order: still a valid file
    reordered.write_text(json.dumps({"map": doc["map"], **{k: v for k, v in doc.items() if k != "map"}}))
    gz = tmp_path / "lead.json.gz"
    gz.write_bytes(gzip.compress((two_scenes / "lead.json").read_bytes()))
    assert read_header(reordered) is None and check_file(reordered).id == "lead"
    accented = tmp_path / "accented.json"  # non-ASCII text and a cut after the header
    accented.write_text(json.dumps({**doc, "id": "Straße-é", "tags": ["ü" * 200] * 60},
                                   ensure_ascii=False), encoding="utf-8")
    assert read_header(accented) == full_check(accented) == FileCheck(
        "Straße-é", "following_lane_with_lead", ())
    assert read_header(gz) == FileCheck("lead", "following_lane_with_lead", ())
    for name, text in [("empty_id", '{"format_version": 2, "id": "", "scenario_type": "t",'),
                       ("nan_id", '{"format_version": 2, "id": NaN, "scenario_type": "t",'),
                       ("version", '{"format_version": 99, "id": "a", "scenario_type": "t",'),
                       ("twice", '{"format_version": 2, "id": "a", "id": "b", "x": 1}'),
                       ("cut", '{"format_version": 2, "id": "a'), ("array", "[1, 2]")]:
        f = tmp_path / f"{name}.json"
        f.write_text(text)
        check = check_file(f)
        assert read_header(f) is None and check.id is None, name
        assert check.problems and all(p.startswith(f"{f}: ") for p in check.problems), name
