"""Runs under hostile settings: set-file paths, YAML bounds, value ranges, the folder lock,
workers whose parent dies."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

from dualad_cli.cli.main import app
from dualad_cli.errors import DualadError
from dualad_cli.experiment.config import load_experiment
from dualad_cli.experiment.results import results_lock
from dualad_cli.experiment.scenario_sets import load_set_file, resolve_scenarios

runner = CliRunner()


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args])


def _set(path: Path, entries: str) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("dualad_scenario_set: 1\nname: s\nscenarios:\n" + entries)
    return path


# ------------------------------------------------------------------- set-file paths
@pytest.mark.parametrize("entry", ["../../../../../../etc/passwd", "/etc/passwd",
                                   "../outside.json", "/abs/outside.json"])
def test_set_files_may_not_name_files_outside_their_folder(tmp_path, entry):
    (tmp_path / "outside.json").write_text('{"secret": "root:x:0:0"}')
    entry = entry.replace("/abs/", f"{tmp_path}/")
    s = _set(tmp_path / "sets" / "s.yaml", f"  - {{id: a, path: {json.dumps(entry)}}}\n")
    with pytest.raises(DualadError, match=r"s\.yaml: scenarios\[0\]\.path: ") as info:
        resolve_scenarios([s])
    assert "root:" not in str(info.value)


def test_a_set_file_may_name_files_below_it_and_outside_only_with_the_flag(tmp_path):
    (tmp_path / "sets" / "sub").mkdir(parents=True)
    (tmp_path / "sets" / "sub" / "a.json").write_text("{}")
    (tmp_path / "data").mkdir()
    (tmp_path / "data" / "b.json").write_text("{}")
    s = _set(tmp_path / "sets" / "s.yaml", "  - {id: a, path: sub/a.json}\n")
    assert resolve_scenarios([s]).files == ((tmp_path / "sets" / "sub" / "a.json").resolve(),)
    s = _set(tmp_path / "sets" / "t.yaml", "  - {id: b, path: ../data/b.json}\n")
    with pytest.raises(DualadError, match="--allow-outside-set-paths"):
        resolve_scenarios([s])
    assert resolve_scenarios([s], allow_outside=True).files == ((tmp_path / "data" / "b.json").resolve(),)


def test_a_symlink_out_of_the_set_folder_is_refused(tmp_path):
    (tmp_path / "secret.json").write_text("{}")
    (tmp_path / "sets").mkdir()
    (tmp_path / "sets" / "link.json").symlink_to(tmp_path / "secret.json")
    s = _set(tmp_path / "sets" / "s.yaml", "  - {id: a, path: link.json}\n")
    with pytest.raises(DualadError, match="outside the set file's folder"):
        resolve_scenarios([s])


# ------------------------------------------------------------------- YAML bounds and types
LAUGHS = "a: &a [x,x,x,x,x,x,x,x,x]\n" + "".join(
    f"{c}: &{c} [{', '.join(['*' + p] * 9)}]\n" for p, c in zip("abcdefgh", "bcdefghi"))


@pytest.mark.parametrize("text, match", [
    (LAUGHS + "description: *i\n", "aliases"),
    ("seed: abc\n", "seed: expected an integer"),
    ("seed: [1]\n", "seed: expected an integer"),
    ("max_retries: -1\n", "max_retries=-1"),
    ("requests_per_minute: -5\n", "requests_per_minute=-5"),
    ("temperature: .nan\n", "temperature=nan"),
    ("timeout_s: .inf\n", "timeout_s=inf"),
    ("planners: [idm, idm]\n", "idm listed more than once"),
    ("[" * 1500 + "]" * 1500 + "\n", "nested too deeply|not valid YAML|top level"),
])
def test_bad_experiment_files_are_one_clean_error_naming_the_file(tmp_path, text, match):
    f = tmp_path / "e.yaml"
    f.write_text(text)
    t0 = time.monotonic()
    with pytest.raises(DualadError, match=match) as info:
        load_experiment(f)
    assert str(f) in str(info.value) and time.monotonic() - t0 < 30


@pytest.mark.parametrize("body, match", [
    ("seed: abc\nscenarios: []\n", "seed: expected an integer"),
    ("seed: [1]\nscenarios: []\n", "seed: expected an integer"),
    ("name: [1, 2]\nscenarios: []\n", "name: expected text"),
    ("scenarios:\n  - {id: [1], path: a.json}\n", r"scenarios\[0\]\.id: expected a string"),
    ("scenarios:\n  - {id: a, score: .nan}\n", "finite number"),
    (LAUGHS.replace("a:", "x:", 1).replace("*a", "*x").replace("&a", "&x") + "scenarios: *b\n",
     "aliases"),
])
def test_bad_set_files_are_one_clean_error_naming_the_file(tmp_path, body, match):
    f = tmp_path / "s.yaml"
    f.write_text("dualad_scenario_set: 1\n" + body)
    with pytest.raises(DualadError, match=match) as info:
        load_set_file(f)
    assert str(f) in str(info.value)


# ------------------------------------------------------------------- CLI values
@pytest.mark.parametrize("args, code", [
    (("--llm", "rules", "--temperature", "nan"), 1), (("--llm", "rules", "--temperature", "inf"), 1),
    (("--llm", "rules", "--temperature", "-1"), 1), (("--llm", "rules", "--timeout", "nan"), 1),
    (("--llm", "rules", "--max-tokens", "-5"), 1), (("--llm", "rules", "--requests-per-minute", "-1"), 1),
    (("--llm", "rules", "--max-retries", "-1"), 1), (("--planners", ""), 2),
    (("--planners", "idm,idm"), 1), (("--llm", "none,none"), 1),
])
def test_bad_cli_values_are_refused_before_any_job(two_scenes, tmp_path, args, code):
    res = invoke("run", "-s", two_scenes, "--modes", "nr", "--workers", 1, "--no-progress",
                 "--out", tmp_path / "out", *args)
    assert res.exit_code == code, res.output
    assert isinstance(res.exception, SystemExit)
    assert not (tmp_path / "out" / "results.csv").exists()


def test_out_naming_an_existing_file_is_a_clean_error(two_scenes, tmp_path):
    (tmp_path / "f").write_text("x")
    res = invoke("run", "-s", two_scenes, "--planners", "idm", "--out", tmp_path / "f")
    assert res.exit_code == 1 and "is a file" in res.output


# ------------------------------------------------------------------- the results-folder lock
def test_a_second_run_on_a_locked_results_folder_is_refused(two_scenes, tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    # The lock is per open file description: another process, or this one through
    # another open(), is refused while it is held.
    with results_lock(out):
        res = invoke("run", "-s", two_scenes, "--planners", "idm", "--modes", "nr",
                     "--workers", 1, "--out", out, "--no-progress")
        assert res.exit_code == 1, res.output
        assert "another dualad run is writing to this results folder" in res.output
        assert not (out / "results.csv").exists()
    res = invoke("run", "-s", two_scenes, "--planners", "idm", "--modes", "nr",
                 "--workers", 1, "--out", out, "--no-progress")
    assert res.exit_code == 0, res.output


# ------------------------------------------------------------------- orphaned workers
def _children(pid: int) -> list[int]:
    kids = []
    for p in Path("/proc").iterdir():
        if p.name.isdigit():
            try:
                if int((p / "stat").read_text().rsplit(")", 1)[1].split()[1]) == pid:
                    kids.append(int(p.name))
            except (OSError, IndexError, ValueError):
                pass
    return kids


def _alive(pid: int) -> bool:
    try:
        return (Path("/proc") / str(pid) / "stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM])
def test_pool_workers_exit_when_the_main_process_dies(tmp_path, sig):
    """A pool whose jobs sleep; the main process is killed; its workers must go too."""
    script = tmp_path / "main.py"
    script.write_text(textwrap.dedent("""
        import time, sys
        from dualad_cli.experiment.executors import LocalPool, drain
        from dualad_cli.experiment.config import RunConfig

        def slow(job, cfg, resources):
            time.sleep(60)
            return {}

        if __name__ == "__main__":
            drain(LocalPool(2, fn=slow).run(list(range(4)), RunConfig()), lambda row: None)
    """))
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[2]))
    p = subprocess.Popen([sys.executable, str(script)], cwd=tmp_path, env=env,
                         start_new_session=True)
    kids: list[int] = []
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            kids = [k for k in _children(p.pid)
                    if "spawn_main" in (Path("/proc") / str(k) / "cmdline").read_text(errors="replace")]
            if len(kids) >= 2:
                break
            time.sleep(0.2)
        assert len(kids) >= 2, "the pool did not start"
        time.sleep(1.0)  # let the workers run their initializer
        os.kill(p.pid, sig)
        p.wait(timeout=30)
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and any(_alive(k) for k in kids):
            time.sleep(0.1)
        assert not [k for k in kids if _alive(k)]
    finally:
        if p.poll() is None:
            p.kill()
        for k in kids:
            if _alive(k):
                os.kill(k, signal.SIGKILL)


def test_a_key_in_the_llm_url_never_reaches_the_terminal_or_the_results(two_scenes, tmp_path):
    from typer.testing import CliRunner

    from dualad_cli.cli.main import app

    out = tmp_path / "out"
    for url in ("http://user:sk-SECRET-1@127.0.0.1:9/v1", "http://127.0.0.1:9/v1?api_key=sk-SECRET-1"):
        res = CliRunner().invoke(app, ["run", "-s", str(two_scenes), "--planners", "idm",
                                       "--modes", "nr", "--llm", url, "--out", str(out),
                                       "--workers", "1", "--no-progress"])
        assert res.exit_code == 1 and "DUALAD_LLM_API_KEY" in res.output
        assert "SECRET" not in res.output
        assert not out.exists() or not any("SECRET" in p.read_text(errors="replace")
                                           for p in out.rglob("*") if p.is_file())
