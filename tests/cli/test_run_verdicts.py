"""`dualad run` verdicts through the CLI: strict exit codes, failures grouped by reason, the
settings checked before any job starts, no ok model row without a model answer (real loopback
servers that are down, refuse, answer HTTP 500, drop the connection or answer prose), plain
progress lines and untruncated tables in a log, and the replay of a run.yaml."""

from __future__ import annotations

import socket

import pytest
import yaml
from typer.testing import CliRunner

from dualad_cli.cli.main import app
from dualad_cli.cli.run import EXIT_JOBS_FAILED, PlainProgress
from dualad_cli.experiment.runner import load_results
from tests.reasoning.httpserver import ChatServer, ok

runner = CliRunner()


def invoke(*args, env=None):
    return runner.invoke(app, [str(a) for a in args], env=env)


def llm_args(scenes, out, cache, llm, *extra):
    return ("run", "-s", scenes, "--planners", "idm", "--modes", "nr", "--workers", 1,
            "--llm", llm, "--llm-model", "qwen", "--cache-dir", cache, "--out", out,
            "--no-progress", "--max-retries", 0, *extra)


def closed_port_url() -> str:
    """A loopback URL nothing listens on: the port was free a moment ago."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    return f"http://127.0.0.1:{port}/v1"


def stopped_server_url() -> str:
    """The URL of a server that ran and was shut down (a model server that went away)."""
    with ChatServer([ok("7")]) as srv:
        url = srv.url
    return url


# --------------------------------------------------------------------------- strict exit codes


def test_a_run_whose_jobs_all_fail_exits_3_and_prints_the_reason_once(two_scenes, tmp_path):
    res = invoke(*llm_args(two_scenes, tmp_path / "o", tmp_path / "cold", "local",
                           "--cache-mode", "only"))
    assert res.exit_code == EXIT_JOBS_FAILED == 3, res.output
    assert "Traceback" not in res.output
    lines = res.stderr.splitlines()
    # one group for the two jobs, counted, then the exit line as the very last line
    assert "2 of 2 jobs failed, 1 distinct reason:" in lines
    reason_lines = [l for l in lines if "LLMCacheMiss" in l]
    assert len(reason_lines) == 1 and reason_lines[0].startswith("  2 x LLMCacheMiss: ")
    assert lines[-1].startswith("exit 3: 2 of 2 jobs failed")
    assert {r["status"] for r in load_results(tmp_path / "o")} == {"failed"}


def test_allow_failures_keeps_exit_0(two_scenes, tmp_path):
    res = invoke(*llm_args(two_scenes, tmp_path / "o", tmp_path / "cold", "local",
                           "--cache-mode", "only", "--allow-failures"))
    assert res.exit_code == 0, res.output
    assert "2 of 2 jobs failed" in res.stderr


def test_one_failed_job_among_good_ones_exits_3_and_a_resume_still_says_so(
        two_scenes, tmp_path, register_planner):
    from dualad_cli.planners.base import build_planner

    def flaky(ctx):
        if ctx.scenario.id == "lead":
            raise RuntimeError("cannot plan here")
        return build_planner("idm", ctx)

    register_planner("flaky", flaky)
    args = ("run", "-s", two_scenes, "--planners", "idm,flaky", "--modes", "nr", "--workers", 1,
            "--out", tmp_path / "o", "--no-progress")
    res = invoke(*args)
    assert res.exit_code == 3, res.output
    assert "1 of 4 jobs failed, 1 distinct reason:" in res.stderr
    assert "1 x RuntimeError: cannot plan here" in res.stderr
    # Nothing left to run, but the folder still holds a failed job of this grid.
    again = invoke(*args)
    assert again.exit_code == 3 and "0 jobs run, 4 already done" in again.stderr


def test_a_bare_run_that_succeeds_exits_0_and_prints_no_failure_block(two_scenes, tmp_path):
    res = invoke("run", "-s", two_scenes, "--planners", "idm", "--modes", "nr", "--workers", 1,
                 "--out", tmp_path / "o", "--no-progress")
    assert res.exit_code == 0, res.output
    assert "failed" not in res.stderr


# --------------------------------------------------------------------------- settings up front


@pytest.mark.parametrize("llm, message", [
    ("foo", "unknown provider 'foo'"),
    ("openai:gpt-4o", "needs an API key in the environment variable OPENAI_API_KEY"),
    ("zhipu", "ZHIPUAI_API_KEY"),
])
def test_a_bad_llm_entry_is_one_error_before_any_job(two_scenes, tmp_path, monkeypatch, llm, message):
    monkeypatch.delenv("OPENAI_API_KEY", raising=False)
    monkeypatch.delenv("ZHIPUAI_API_KEY", raising=False)
    res = invoke("run", "-s", two_scenes, "--planners", "idm", "--modes", "nr", "--workers", 1,
                 "--llm", f"none,{llm}", "--out", tmp_path / "o", "--no-progress")
    assert res.exit_code == 1, res.output
    assert message in res.stderr and "no job was started" in res.stderr
    assert res.stderr.count("error:") == 1 and "Traceback" not in res.output
    assert not (tmp_path / "o" / "results.csv").exists()


def test_a_server_url_needs_the_model_name(two_scenes, tmp_path):
    with ChatServer([ok("7")]) as srv:
        res = invoke("run", "-s", two_scenes, "--planners", "idm", "--modes", "nr",
                     "--llm", srv.url, "--out", tmp_path / "o", "--no-progress")
    assert res.exit_code == 1 and "name the served model with --llm-model" in res.stderr
    assert not srv.requests


@pytest.mark.parametrize("make_url", [closed_port_url, stopped_server_url],
                         ids=["refused", "down"])
def test_a_server_that_does_not_answer_the_probe_is_one_clear_error(two_scenes, tmp_path, make_url):
    url = make_url()
    res = invoke(*llm_args(two_scenes, tmp_path / "o", tmp_path / "cache", url))
    assert res.exit_code == 1, res.output
    assert f"--llm {url}: the server does not answer (connection failed (ConnectError)" in res.stderr
    assert "--cache-mode only" in res.stderr and "Traceback" not in res.output
    assert not (tmp_path / "o" / "results.csv").exists()


def test_cache_only_needs_neither_a_key_nor_a_server(two_scenes, tmp_path, monkeypatch):
    monkeypatch.delenv("OPENAI_API_KEY", raising=False)
    res = invoke(*llm_args(two_scenes, tmp_path / "o", tmp_path / "cold",
                           f"openai:gpt-4o,{closed_port_url()}", "--cache-mode", "only"))
    # The settings pass; every job then misses the cold cache and fails, counted (exit 3).
    assert res.exit_code == 3, res.output
    rows = load_results(tmp_path / "o")
    assert len(rows) == 4 and all("LLMCacheMiss" in r["failure_reason"] for r in rows)


# --------------------------------------------------------------------------- no silent fallback


@pytest.mark.parametrize("script, first_error", [
    ([{"status": 500, "body": '{"error": {"message": "overloaded"}}'}], "HTTP 500"),
    ([{"drop": True}], "connection failed"),
    ([ok("I would slow down a little near the parked car.")], "LLMFormatError: no speed in the reply"),
], ids=["http-500", "dropped-connection", "prose"])
def test_a_model_that_never_answers_usably_fails_the_job_under_robust_parsing(
        two_scenes, tmp_path, script, first_error):
    scene = two_scenes / "lead.json"
    with ChatServer(script) as srv:
        res = invoke(*llm_args(scene, tmp_path / "o", tmp_path / "cache", srv.url,
                               "--parse", "robust"))
        sent = len(srv.requests)
    assert res.exit_code == 3, res.output
    (row,) = load_results(tmp_path / "o")
    calls = int(row["llm_calls"])
    assert row["status"] == "failed" and row["score"] == "" and calls > 0
    assert row["failure_reason"].startswith(
        f"LLMNoAnswer: no model answer: {calls} of {calls} consultations failed; first: ")
    assert first_error in row["failure_reason"] and sent > 0
    assert int(row["llm_failures"]) == calls
    # the summary counts the job as failed, never as an ok model row
    md = (tmp_path / "o" / "summary.md").read_text()
    assert f"| idm | {srv.url} | paper | - |" in md


def test_single_bad_answers_under_robust_parsing_keep_the_job_ok_and_are_counted(
        two_scenes, tmp_path, register_planner):
    from dualad_cli.planners.base import build_planner

    long_name = "idm-registered-under-a-long-name-for-a-wide-table"
    register_planner(long_name, lambda ctx: build_planner("idm", ctx))
    scene = two_scenes / "lead.json"
    prose = ok("no idea")
    with ChatServer([prose, prose, ok("7")]) as srv:  # the first consultation and its retry fail
        res = invoke(*llm_args(scene, tmp_path / "o", tmp_path / "cache", srv.url,
                               "--parse", "robust", "--planners", long_name))
    assert res.exit_code == 0, res.output
    (row,) = load_results(tmp_path / "o")
    assert row["status"] == "ok" and int(row["llm_failures"]) == 1
    assert int(row["llm_format_failures"]) == 1
    summary = (tmp_path / "o" / "summary.csv").read_text().splitlines()
    header = summary[0].split(",")
    cell = dict(zip(header, next(l for l in summary[1:] if ",all," in l).split(",")))
    assert cell["llm_failures"] == "1" and cell["failed"] == "0"
    md = (tmp_path / "o" / "summary.md").read_text()
    assert "NR-CLS llm failures" in md
    # the terminal table shows the count; piped, it is never cut
    label = f"{long_name} + {srv.url} (paper)"
    assert len(label) > 80  # wider than the 80 columns a pipe used to get
    assert label in res.stdout and "llm fail" in res.stdout and "…" not in res.stdout
    for header in ("NR-CLS", "delta", "n/failed"):
        assert header in res.stdout


def test_faithful_parsing_still_fails_at_the_first_bad_answer(two_scenes, tmp_path):
    with ChatServer([ok("about seven")]) as srv:
        res = invoke(*llm_args(two_scenes / "lead.json", tmp_path / "o", tmp_path / "cache",
                               srv.url, "--parse", "faithful"))
    assert res.exit_code == 3
    (row,) = load_results(tmp_path / "o")
    assert row["failure_reason"].startswith("LLMFormatError")


# --------------------------------------------------------------------------- output in a log


def test_plain_progress_lines_in_a_log(two_scenes, tmp_path):
    # CliRunner's stderr is not a terminal: no bar, plain lines, the last one at 100 %.
    res = invoke("run", "-s", two_scenes, "--planners", "idm,log-replay", "--modes", "nr",
                 "--workers", 1, "--out", tmp_path / "o")
    assert res.exit_code == 0, res.output
    assert "running 4 jobs" in res.stderr
    last = [l for l in res.stderr.splitlines() if l.startswith("jobs ")][-1]
    assert last.startswith("jobs 4/4 (100%), ") and "jobs/s" in last and "ETA 0:00:00" in last
    assert "━" not in res.stderr and "\x1b[" not in res.stderr
    quiet = invoke("run", "-s", two_scenes, "--planners", "idm", "--modes", "nr", "--workers", 1,
                   "--out", tmp_path / "q", "--no-progress")
    assert "jobs 2/2" not in quiet.stderr and "running" not in quiet.stderr


def test_plain_progress_prints_at_most_once_per_interval_and_always_the_last_job():
    now = [0.0]
    lines: list[str] = []
    p = PlainProgress(interval_s=10.0, clock=lambda: now[0], emit=lines.append)
    p.on_start(10, 8)
    for done in range(1, 9):
        now[0] += 3.0  # a job every 3 s
        p.progress(done, 8, {})
    assert lines[0] == "resuming: 2 of 10 jobs already done" and lines[1] == "running 8 jobs"
    jobs = [l for l in lines if l.startswith("jobs ")]
    # lines at 12 s (4 jobs), 24 s (8 jobs: the last one, printed whatever the interval)
    assert jobs == ["jobs 4/8 (50%), 0.33 jobs/s, elapsed 0:00:12, ETA 0:00:12",
                    "jobs 8/8 (100%), 0.33 jobs/s, elapsed 0:00:24, ETA 0:00:00"]


# --------------------------------------------------------------------------- run.yaml replay


def test_run_yaml_replays_the_grid(two_scenes, tmp_path):
    first = tmp_path / "first"
    res = invoke("run", "-s", two_scenes, "--planners", "idm,log-replay", "--modes", "nr",
                 "--llm", "none,rules", "--seed", 3, "--workers", 1, "--out", first, "--no-progress")
    assert res.exit_code == 0, res.output
    record = first / "run.yaml"
    # into its own folder: a resume with nothing left to do
    again = invoke("run", "--config", record, "--no-progress")
    assert again.exit_code == 0, again.output
    assert "0 jobs run, 8 already done" in again.stderr
    # into another folder: the same jobs, the same scores, the same fingerprint
    other = tmp_path / "other"
    replay = invoke("run", "--config", record, "--out", other, "--no-progress")
    assert replay.exit_code == 0, replay.output
    key = ("scenario_id", "planner", "llm", "encoder", "mode")
    a = {tuple(r[k] for k in key): r["score"] for r in load_results(first)}
    b = {tuple(r[k] for k in key): r["score"] for r in load_results(other)}
    assert a == b and len(a) == 8
    rec_a, rec_b = (yaml.safe_load((d / "run.yaml").read_text()) for d in (first, other))
    assert rec_a["fingerprint"] == rec_b["fingerprint"] and rec_b["fingerprint"]["seed"] == 3
    assert compare_exit(first, other) == 0


def compare_exit(a, b) -> int:
    return invoke("compare", a, b).exit_code


def test_an_edited_run_yaml_is_refused(two_scenes, tmp_path):
    first = tmp_path / "first"
    assert invoke("run", "-s", two_scenes, "--planners", "idm", "--modes", "nr", "--workers", 1,
                  "--out", first, "--no-progress").exit_code == 0
    rec = yaml.safe_load((first / "run.yaml").read_text())
    rec["seed"] = 9
    (first / "run.yaml").write_text(yaml.safe_dump(rec))
    res = invoke("run", "--config", first / "run.yaml", "--out", tmp_path / "x", "--no-progress")
    assert res.exit_code == 1
    assert "fingerprint" in res.stderr and "seed: recorded 0, rebuilt 9" in res.stderr


def test_the_recorded_description_follows_the_models_that_ran(two_scenes, tmp_path):
    exp = tmp_path / "exp.yaml"
    exp.write_text(f"description: bare idm\nscenarios: [{two_scenes / 'empty.json'}]\n"
                   "planners: [idm]\nllms: [none]\nmodes: [nr]\n")
    res = invoke("run", "--config", exp, "--llm", "none,rules", "--workers", 1,
                 "--out", tmp_path / "o", "--no-progress")
    assert res.exit_code == 0, res.output
    rec = yaml.safe_load((tmp_path / "o" / "run.yaml").read_text())
    assert rec["description"] == "bare idm (run with llms none, rules)"
    same = invoke("run", "--config", exp, "--workers", 1, "--out", tmp_path / "p", "--no-progress")
    assert same.exit_code == 0
    assert yaml.safe_load((tmp_path / "p" / "run.yaml").read_text())["description"] == "bare idm"
