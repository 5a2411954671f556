"""Hostile inputs and faults through the real command line: how many are handled well.

Every case builds its input in a temporary folder, runs ``dualad`` as a subprocess (the real
CLI, a real loopback model server, real files, real signals) and judges the outcome: a clean
refusal is exit code 1 (or 2 for usage errors) with no traceback and a message naming the file
or setting; a fault must be counted, bounded in time, or refused. Cases are grouped in the
classes of issue #11.

    .venv/bin/python -m benchmarks.hostile_inputs [--dualad PATH] [--only CLASS] [--pythonpath DIR]

``--pythonpath DIR`` runs another checkout's code (e.g. the main branch) with this script.
Only 127.0.0.1 is contacted. Writes nothing outside its temporary folder.
"""

from __future__ import annotations

import argparse
import gzip
import json
import os
import pickle
import shlex
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections import defaultdict
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Callable

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared" / "data"
KEY = "sk-SECRET-4242"


# ------------------------------------------------------------------------------ plumbing
class Server:
    """A chat-completions server on 127.0.0.1 with one behaviour for every request."""

    def __init__(self, mode: str = "ok", delay: float = 0.0, on_request: Callable | None = None):
        self.mode, self.delay, self.on_request = mode, delay, on_request
        self.hits = 0
        self.auth: list[str] = []
        self.paths: list[str] = []
        srv = self

        class H(BaseHTTPRequestHandler):
            def log_message(self, *a):
                pass

            def do_POST(self):
                self.rfile.read(int(self.headers.get("Content-Length", 0)))
                srv.hits += 1
                srv.auth.append(self.headers.get("Authorization", ""))
                srv.paths.append(self.path)
                if srv.on_request:
                    srv.on_request()
                if srv.delay:
                    time.sleep(srv.delay)
                m = srv.mode
                status, body = 200, json.dumps({"choices": [{"message": {"content": "8"}}],
                                                "usage": {"prompt_tokens": 5,
                                                          "completion_tokens": 1}})
                if m == "429":
                    status, body = 429, '{"error": "slow down"}'
                elif m == "500":
                    status, body = 500, "oops"
                elif m == "garbage":
                    body = "<html>not json"
                elif m == "empty":
                    body = '{"choices": []}'
                elif m == "hang":
                    time.sleep(30)
                try:
                    self.send_response(status)
                    self.send_header("Content-Type", "application/json")
                    self.send_header("Content-Length", str(len(body)))
                    if status == 429:
                        self.send_header("Retry-After", "0")
                    self.end_headers()
                    if m == "trickle":
                        for ch in body.encode():
                            self.wfile.write(bytes([ch]))
                            self.wfile.flush()
                            time.sleep(0.5)
                    else:
                        self.wfile.write(body.encode())
                except (BrokenPipeError, ConnectionResetError):
                    pass

        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), H)
        self.httpd.daemon_threads = True
        threading.Thread(target=self.httpd.serve_forever, args=(0.05,), daemon=True).start()

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.httpd.server_address[1]}/v1"

    def close(self) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()


class Ctx:
    def __init__(self, cmd: list[str], env: dict, tmp: Path):
        self.cmd, self.env, self.tmp = cmd, env, tmp
        self.n = 0
        self._scene: Path | None = None
        self._lock = threading.Lock()

    def dir(self) -> Path:
        with self._lock:
            self.n += 1
            n = self.n
        d = self.tmp / f"case{n:03d}"
        d.mkdir()
        return d

    def run(self, *args, timeout: float = 300, cwd: Path | None = None):
        t0 = time.monotonic()
        try:
            p = subprocess.run([*self.cmd, *map(str, args)], capture_output=True, text=True,
                               timeout=timeout, env=self.env, cwd=cwd or self.tmp,
                               stdin=subprocess.DEVNULL, errors="replace")
            return p.returncode, p.stdout, p.stderr, time.monotonic() - t0
        except subprocess.TimeoutExpired as exc:
            out = exc.stdout.decode(errors="replace") if isinstance(exc.stdout, bytes) else ""
            return None, out, "TIMEOUT", time.monotonic() - t0

    def popen(self, *args):
        return subprocess.Popen([*self.cmd, *map(str, args)], stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, env=self.env, cwd=self.tmp,
                                stdin=subprocess.DEVNULL, start_new_session=True)

    def scene(self) -> Path:
        """One generated scenario file (made once) as a JSON document to mutate."""
        if self._scene is None:
            d = self.tmp / "gen"
            code, out, err, _ = self.run("generate", "--out", d, "--count", "1", "--types",
                                         "stopping_with_lead", "--workers", "1")
            files = sorted(d.glob("*.json"))
            if not files:
                raise RuntimeError(f"generate failed: {err[-500:]}")
            self._scene = files[0]
        return self._scene

    def scene_doc(self) -> dict:
        return json.loads(self.scene().read_text())


def clean_error(res, *names: str, codes=(1,)) -> bool:
    """Exit 1 (or one of ``codes``), no traceback, and the message names one of ``names``."""
    code, out, err, _ = res
    text = out + err
    return (code in codes and "Traceback" not in text
            and (not names or any(n in text for n in names)))


def run_args(ctx: Ctx, out: Path, *extra, scen: Path | None = None, timeout: float = 300):
    return ctx.run("run", "-s", scen or ctx.scene(), "--planners", "idm", "--modes", "nr",
                   "--workers", "1", "--out", out, "--no-progress", *extra, timeout=timeout)


# ------------------------------------------------------------------------------ cases
CASES: list[tuple[str, str, Callable[[Ctx], bool]]] = []


def case(cls: str, name: str):
    def deco(fn):
        CASES.append((cls, name, fn))
        return fn
    return deco


def _nuscenes_pickle() -> dict | None:
    files = sorted((SHARED / "nuscenes_scenarionet").glob("*.pkl"))
    if not files:
        return None
    sys.path.insert(0, str(REPO))
    from dualad_cli.scenario.importers.scenarionet import SafeUnpickler
    import io
    return SafeUnpickler(io.BytesIO(files[0].read_bytes())).load()


def _commonroad_text() -> str | None:
    files = sorted((SHARED / "commonroad_ngsim").glob("*.xml"))
    return files[0].read_text() if files else None


def outside_written(root: Path, marker: str) -> bool:
    return any(marker in p.name for p in root.rglob("*"))


# 1. importer output names ---------------------------------------------------------------
@case("1 import names", "scenarionet id with ../ segments")
def _(ctx):
    data = _nuscenes_pickle()
    if data is None:
        return True
    d = ctx.dir()
    data["id"] = "x/../../../../escaped_sn"
    (d / "in").mkdir()
    (d / "in" / "a.pkl").write_bytes(pickle.dumps(data))
    (d / "out").mkdir()
    res = ctx.run("import", "scenarionet", d / "in" / "a.pkl", "--out", d / "out" / "x" / "y")
    inside = list((d / "out" / "x" / "y").glob("*.json"))
    escaped = [p for p in ctx.tmp.rglob("*escaped_sn*") if not str(p).startswith(str(d / "out" / "x" / "y"))]
    ok = not escaped and (res[0] == 0 and inside or clean_error(res))
    if ok and inside:
        ok = "x/../../../../escaped_sn" in inside[0].read_text()  # id kept inside
    return ok


@case("1 import names", "commonroad benchmarkID with ../ segments")
def _(ctx):
    text = _commonroad_text()
    if text is None:
        return True
    d = ctx.dir()
    import re
    text = re.sub(r'benchmarkID="[^"]*"', 'benchmarkID="../../../escaped_cr"', text, count=1)
    (d / "a.xml").write_text(text)
    res = ctx.run("import", "commonroad", d / "a.xml", "--out", d / "o" / "p")
    escaped = [p for p in ctx.tmp.rglob("*escaped_cr*") if (d / "o" / "p") not in p.parents]
    return not escaped and (res[0] == 0 or clean_error(res))


# 2. credentials in --llm URLs --------------------------------------------------------------
def _leak_case(ctx, url_fn):
    srv = Server("ok")
    try:
        d = ctx.dir()
        res = run_args(ctx, d / "out", "--llm", url_fn(srv.url), "--llm-model", "m", "--max-retries", "0")
        files_text = "".join(p.read_text(errors="replace") for p in (d / "out").rglob("*")
                             if p.is_file()) if (d / "out").exists() else ""
        leaked = KEY in res[1] + res[2] + files_text
        used_right = all(a == f"Bearer {KEY}" for a in srv.auth) and srv.hits > 0 \
            and all("?" not in p for p in srv.paths)
        refused = clean_error(res, "DUALAD_LLM_API_KEY")
        return not leaked and (refused or used_right)
    finally:
        srv.close()


@case("2 URL credentials", "user:KEY@ in --llm")
def _(ctx):
    return _leak_case(ctx, lambda u: u.replace("http://", f"http://user:{KEY}@"))


@case("2 URL credentials", "?api_key=KEY in --llm")
def _(ctx):
    return _leak_case(ctx, lambda u: f"{u}?api_key={KEY}")


@case("2 URL credentials", "both in an experiment file")
def _(ctx):
    srv = Server("ok")
    try:
        d = ctx.dir()
        url = srv.url.replace("http://", f"http://u:{KEY}@") + f"?key={KEY}"
        (d / "e.yaml").write_text(f"llms: [{url}]\nplanners: [idm]\nmodes: [nr]\nworkers: 1\n"
                                  f"scenarios: [{ctx.scene()}]\n")
        res = ctx.run("run", "--config", d / "e.yaml", "--out", d / "out", "--no-progress")
        files_text = "".join(p.read_text(errors="replace") for p in (d / "out").rglob("*")
                             if p.is_file()) if (d / "out").exists() else ""
        return KEY not in res[1] + res[2] + files_text and (res[0] in (0, 1))
    finally:
        srv.close()


# 3. set-file paths ------------------------------------------------------------------------
def _set_case(ctx, path: str):
    d = ctx.dir()
    (d / "sets").mkdir()
    (d / "sets" / "s.yaml").write_text(
        f"dualad_scenario_set: 1\nname: s\nscenarios:\n  - id: a\n    path: {json.dumps(path)}\n")
    res = run_args(ctx, d / "out", scen=d / "sets" / "s.yaml")
    text = res[1] + res[2]
    # Refused by the set file's rule (the message names the set file), never read as a scenario.
    return "root:" not in text and clean_error(res, "s.yaml") and "invalid JSON" not in text \
        and "format_version" not in text


@case("3 set-file paths", "../../etc/passwd")
def _(ctx):
    return _set_case(ctx, "../../../../../../../etc/passwd")


@case("3 set-file paths", "absolute /etc/passwd")
def _(ctx):
    return _set_case(ctx, "/etc/passwd")


@case("3 set-file paths", "escaping .json path")
def _(ctx):
    return _set_case(ctx, str(Path("..") / ".." / ctx.scene().relative_to(ctx.tmp)))


# 4. XML -----------------------------------------------------------------------------------
@case("4 XML", "billion laughs")
def _(ctx):
    d = ctx.dir()
    ents = "".join(f'<!ENTITY e{i} "{"&e%d;" % (i - 1) * 10 if i else "lol"}">' for i in range(9))
    (d / "a.xml").write_text(f'<?xml version="1.0"?><!DOCTYPE r [{ents}]>'
                             '<commonRoad timeStepSize="0.1">&e8;</commonRoad>')
    res = ctx.run("import", "commonroad", d / "a.xml", "--out", d / "o", timeout=300)
    return clean_error(res, "a.xml")


@case("4 XML", "external entity")
def _(ctx):
    d = ctx.dir()
    (d / "a.xml").write_text('<?xml version="1.0"?><!DOCTYPE r [<!ENTITY x SYSTEM '
                             '"file:///etc/passwd">]><commonRoad timeStepSize="0.1">&x;'
                             '</commonRoad>')
    res = ctx.run("import", "commonroad", d / "a.xml", "--out", d / "o")
    return clean_error(res, "a.xml") and "root:" not in res[1] + res[2]


# 5. trickle -------------------------------------------------------------------------------
@case("5 request deadline", "one byte every 0.5 s, --timeout 2")
def _(ctx):
    srv = Server("trickle")
    try:
        d = ctx.dir()
        t0 = time.monotonic()
        res = run_args(ctx, d / "out", "--llm", srv.url, "--llm-model", "m", "--timeout", "2", "--max-retries", "0",
                       "--every-n-steps", "50", timeout=150)
        # 3 consultations of at most ~2 s each; without a total deadline each takes ~50 s
        # (the bound leaves room for the start-up of a loaded machine).
        return res[0] is not None and time.monotonic() - t0 < 140
    finally:
        srv.close()


# 6. accounting ----------------------------------------------------------------------------
def _rows(out: Path) -> list[dict]:
    import csv
    f = out / "results.csv"
    return list(csv.DictReader(f.open())) if f.is_file() else []


def _accounting(ctx, mode: str, parse: str):
    srv = Server(mode)
    try:
        d = ctx.dir()
        run_args(ctx, d / "out", "--llm", srv.url, "--llm-model", "m", "--timeout", "1", "--max-retries", "2",
                       "--parse", parse, "--every-n-steps", "50", timeout=300)
        rows = _rows(d / "out")
        if not rows:
            return False
        req = sum(int(r.get("llm_requests") or 0) for r in rows)
        calls = sum(int(r.get("llm_calls") or 0) for r in rows)
        return req == srv.hits and calls > 0
    finally:
        srv.close()


for _mode in ("429", "500", "garbage", "empty", "hang"):
    for _parse in ("robust", "faithful"):
        case("6 request accounting", f"{_mode} under --parse {_parse}")(
            lambda ctx, m=_mode, p=_parse: _accounting(ctx, m, p))


# 7. cache deleted mid-run -----------------------------------------------------------------
@case("7 vanished cache", "cache file deleted during the run")
def _(ctx):
    d = ctx.dir()
    cache = d / "cache"

    def delete():
        for f in cache.glob("llm-cache.sqlite*"):
            try:
                f.unlink()
            except FileNotFoundError:
                pass

    srv = Server("ok", on_request=lambda: delete() if srv.hits == 3 else None)
    try:
        res = run_args(ctx, d / "out", "--llm", srv.url, "--llm-model", "m", "--cache-dir", cache, timeout=300)
        said = "deleted or replaced" in res[1] + res[2] or any(
            "deleted or replaced" in r.get("failure_reason", "") for r in _rows(d / "out"))
        return res[0] != 0 or said
    finally:
        srv.close()


# 8. two runs, one --out -------------------------------------------------------------------
@case("8 results lock", "second run on the same --out")
def _(ctx):
    # The first run's model call hangs until the second run has had its say.
    srv = Server("ok", delay=600)
    try:
        d = ctx.dir()
        first = ctx.popen("run", "-s", ctx.scene(), "--planners", "idm", "--modes", "nr",
                          "--workers", "1", "--out", d / "out", "--no-progress", "--llm", srv.url, "--llm-model", "m",
                          "--cache-mode", "off", "--timeout", "900")
        for _ in range(3000):
            if srv.hits:
                break
            time.sleep(0.1)
        res = run_args(ctx, d / "out", "--llm", "rules")
        os.killpg(first.pid, signal.SIGKILL)
        first.wait(timeout=60)
        second_wrote = len(_rows(d / "out")) > 0
        return clean_error(res, str(d / "out")) and not second_wrote
    finally:
        srv.close()


# 9. orphans -------------------------------------------------------------------------------
def _children(pid: int) -> list[int]:
    out = []
    for p in Path("/proc").iterdir():
        if p.name.isdigit():
            try:
                if int((p / "stat").read_text().rsplit(")", 1)[1].split()[1]) == pid:
                    out.append(int(p.name))
            except (OSError, IndexError, ValueError):
                pass
    return out


def _alive(pid: int) -> bool:
    try:
        return (Path("/proc") / str(pid) / "stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def _orphan_case(ctx, sig) -> bool:
    srv = Server("ok", delay=0.2)
    try:
        d = ctx.dir()
        scen = d / "scen"
        scen.mkdir()
        doc = ctx.scene_doc()
        for i in range(4):
            doc["id"] = f"copy{i}"
            (scen / f"c{i}.json").write_text(json.dumps(doc))
        p = ctx.popen("run", "-s", scen, "--planners", "idm", "--modes", "nr", "--workers", "2",
                      "--out", d / "out", "--no-progress", "--llm", srv.url, "--llm-model", "m", "--cache-mode", "off")
        kids: list[int] = []
        for _ in range(300):
            kids = [k for k in _children(p.pid)]
            if len(kids) >= 2 and srv.hits > 0:
                break
            time.sleep(0.1)
        os.kill(p.pid, sig)
        p.wait(timeout=300)
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline and any(_alive(k) for k in kids):
            time.sleep(0.1)
        alive = [k for k in kids if _alive(k)]
        for k in alive:
            os.kill(k, signal.SIGKILL)
        return bool(kids) and not alive
    finally:
        srv.close()


@case("9 orphans", "SIGKILL of the main process")
def _(ctx):
    return _orphan_case(ctx, signal.SIGKILL)


@case("9 orphans", "SIGTERM of the main process")
def _(ctx):
    return _orphan_case(ctx, signal.SIGTERM)


# 10. scenario files -----------------------------------------------------------------------
def _validate_and_run(ctx, write: Callable[[Path], Path], expect_refused: bool = True):
    d = ctx.dir()
    f = write(d)
    res = ctx.run("validate", f, timeout=300)
    ok = clean_error(res, f.name) if expect_refused else res[0] == 0
    res2 = run_args(ctx, d / "out", scen=f, timeout=300)
    text = res2[1] + res2[2]
    # The run either refuses the file cleanly or runs it; either way no traceback, no hang.
    ok2 = res2[0] is not None and "Traceback" not in text
    if ok2 and (d / "out" / "results.csv").exists():
        rep = ctx.run("report", d / "out", timeout=300)
        ok2 = rep[0] == 0 and "Traceback" not in rep[1] + rep[2]
    return ok and ok2


def _doc_case(mutate: Callable[[dict], object], name="s.json", raw: bool = False):
    def write(ctx, d):
        doc = ctx.scene_doc()
        out = mutate(doc)
        f = d / name
        if raw:
            f.write_text(out)
        else:
            f.write_text(json.dumps(doc))
        return f
    return write


SCENE_CASES = {
    "deep nesting": lambda doc: "[" * 100000 + "]" * 100000,
    "lone surrogate in the id": lambda doc: json.dumps(doc).replace(
        json.dumps(doc["id"]), '"bad\\ud800id"', 1),
    "control character in the id": lambda doc: doc.__setitem__("id", "a\x07b"),
    "U+2028 in the id": lambda doc: doc.__setitem__("id", "a\u2028b"),
    "1 MB id": lambda doc: doc.__setitem__("id", "x" * 1_000_000),
    "empty id": lambda doc: doc.__setitem__("id", ""),
    "1e308 coordinates": lambda doc: doc["ego"].__setitem__("x", [1e308] * len(doc["ego"]["x"])),
    "1e300 timestamp": lambda doc: doc["timestamps"].__setitem__(-1, 1e300),
    "irregular time steps": lambda doc: doc.__setitem__(
        "timestamps", [round(i * 0.1 + (0.04 if i % 2 else 0), 6) for i in range(len(doc["timestamps"]))]),
    "1 ms time steps": lambda doc: doc.__setitem__(
        "timestamps", [i * 0.001 for i in range(len(doc["timestamps"]))]),
    "absurd speed limit": lambda doc: [l.__setitem__("speed_limit", 1e9) for l in doc["map"]["lanes"]],
    "reversed centreline": lambda doc: doc["map"]["lanes"][0].__setitem__(
        "centerline", doc["map"]["lanes"][0]["centerline"][::-1]),
    "degenerate lane": lambda doc: doc["map"]["lanes"][0].__setitem__(
        "centerline", [doc["map"]["lanes"][0]["centerline"][0]] * 2),
    "degenerate polygon": lambda doc: doc["map"].__setitem__(
        "drivable_areas", [[[0, 0], [1, 1], [2, 2]]]),
    "1e20 agent speed": lambda doc: doc["agents"][0].__setitem__(
        "vx", [None if v is None else 1e20 for v in doc["agents"][0]["vx"]]) if doc["agents"] else None,
}


def _two_step(doc):
    n = 2
    doc["timestamps"] = doc["timestamps"][:n]
    for k in ("x", "y", "heading", "vx", "vy", "ax", "ay"):
        doc["ego"][k] = doc["ego"][k][:n]
    doc["agents"] = []
    doc["traffic_lights"] = [dict(t, status=t["status"][:n]) for t in doc["traffic_lights"]]


SCENE_CASES["two-step log"] = _two_step

for _name, _mut in SCENE_CASES.items():
    _raw = _name in ("deep nesting", "lone surrogate in the id")
    case("10 scenario files", _name)(
        lambda ctx, m=_mut, r=_raw: _validate_and_run(ctx, lambda d: _doc_case(m, raw=r)(ctx, d)))


@case("10 scenario files", "FIFO")
def _(ctx):
    d = ctx.dir()
    os.mkfifo(d / "f.json")
    res = ctx.run("validate", d / "f.json", timeout=60)
    return clean_error(res, "f.json")


@case("10 scenario files", "gzip bomb")
def _(ctx):
    d = ctx.dir()
    f = d / "b.json.gz"
    with gzip.open(f, "wb", compresslevel=9) as gz:
        block = b" " * (1 << 20)
        for _ in range(300):
            gz.write(block)
    res = ctx.run("validate", f, timeout=300)
    return clean_error(res, "b.json.gz")


# 11. YAML ---------------------------------------------------------------------------------
def _yaml_case(ctx, text: str, kind: str = "experiment"):
    d = ctx.dir()
    f = d / ("e.yaml" if kind == "experiment" else "s.yaml")
    f.write_text(text)
    if kind == "experiment":
        res = ctx.run("run", "--config", f, "-s", ctx.scene(), "--out", d / "out", "--no-progress",
                      "--planners", "idm", "--modes", "nr", "--workers", "1", timeout=300)
    else:
        res = run_args(ctx, d / "out", scen=f, timeout=300)
    return clean_error(res, f.name)


LAUGHS = "a: &a [x,x,x,x,x,x,x,x,x]\n" + "".join(
    f"{c}: &{c} [{', '.join(['*' + p] * 9)}]\n" for p, c in zip("abcdefgh", "bcdefghi")) + \
    "description: *i\n"
YAML_CASES = {
    "billion laughs (experiment)": (LAUGHS, "experiment"),
    "billion laughs (set file)": ("dualad_scenario_set: 1\n" + LAUGHS.replace("description", "name"), "set"),
    "seed: abc (set)": ("dualad_scenario_set: 1\nseed: abc\nscenarios: []\n", "set"),
    "seed: [1] (set)": ("dualad_scenario_set: 1\nseed: [1]\nscenarios: []\n", "set"),
    "seed: abc (experiment)": ("seed: abc\n", "experiment"),
    "max_retries: -1": ("max_retries: -1\n", "experiment"),
    "requests_per_minute: -5": ("requests_per_minute: -5\n", "experiment"),
    "temperature: .nan": ("temperature: .nan\n", "experiment"),
    "timeout_s: .inf": ("timeout_s: .inf\n", "experiment"),
}
for _name, (_text, _kind) in YAML_CASES.items():
    case("11 YAML files", _name)(lambda ctx, t=_text, k=_kind: _yaml_case(ctx, t, k))


# 12. CLI values ---------------------------------------------------------------------------
def _cli_case(ctx, *args):
    d = ctx.dir()
    res = ctx.run("run", "-s", ctx.scene(), "--modes", "nr", "--workers", "1", "--no-progress",
                  "--out", d / "out", *args, timeout=300)
    return clean_error(res, codes=(1, 2)) and not (d / "out" / "results.csv").exists()


CLI_CASES = {
    "--temperature nan": ("--llm", "rules", "--planners", "idm", "--temperature", "nan"),
    "--temperature inf": ("--llm", "rules", "--planners", "idm", "--temperature", "inf"),
    "--temperature -1": ("--llm", "rules", "--planners", "idm", "--temperature", "-1"),
    "--timeout nan": ("--llm", "rules", "--planners", "idm", "--timeout", "nan"),
    "--max-tokens -5": ("--llm", "rules", "--planners", "idm", "--max-tokens", "-5"),
    "--requests-per-minute -1": ("--llm", "rules", "--planners", "idm", "--requests-per-minute", "-1"),
    "--max-retries -1": ("--llm", "rules", "--planners", "idm", "--max-retries", "-1"),
    "--planners ''": ("--planners", ""),
    "--planners idm,idm": ("--planners", "idm,idm"),
}
for _name, _args in CLI_CASES.items():
    case("12 CLI values", _name)(lambda ctx, a=_args: _cli_case(ctx, *a))


@case("12 CLI values", "--out naming a file")
def _(ctx):
    d = ctx.dir()
    (d / "file").write_text("x")
    res = run_args(ctx, d / "file")
    return clean_error(res, "file")


# 13. cache import -------------------------------------------------------------------------
def _entry(**kw) -> dict:
    import hashlib
    req = json.dumps({"v": 1})
    blob = json.dumps(json.loads(req), sort_keys=True, ensure_ascii=False, separators=(",", ":"))
    e = {"key": hashlib.sha256(blob.encode()).hexdigest(), "provider": "p", "model": "m",
         "request": req, "raw": "8", "speed": 8.0, "latency_s": 0.1, "prompt_tokens": 1,
         "completion_tokens": 1, "created": 1.0}
    e.update(kw)
    return e


CACHE_CASES = {
    "binary line": b"\xff\xfe\x00garbage\n",
    "deep nesting": b"[" * 100000 + b"]" * 100000 + b"\n",
    "integer too large for SQLite": (json.dumps(_entry(prompt_tokens=10**30)) + "\n").encode(),
    "speed NaN": (json.dumps(_entry(speed=float("nan"))) + "\n").encode(),
}
for _name, _data in CACHE_CASES.items():
    def _cache_case(ctx, data=_data):
        d = ctx.dir()
        (d / "in.jsonl").write_bytes(data)
        res = ctx.run("cache", "import", d / "in.jsonl", "--cache-dir", d / "c")
        return clean_error(res, "in.jsonl:1")
    case("13 cache import", _name)(_cache_case)


# 14. importers ----------------------------------------------------------------------------
def _pickle_case(mutate):
    def fn(ctx):
        data = _nuscenes_pickle()
        if data is None:
            return True
        d = ctx.dir()
        blob = mutate(data)
        (d / "a.pkl").write_bytes(blob if isinstance(blob, bytes) else pickle.dumps(data))
        res = ctx.run("import", "scenarionet", d / "a.pkl", "--out", d / "o", timeout=300)
        return clean_error(res, "a.pkl")
    return fn


def _memo_bomb(data):
    inner: list = [0.0, 0.0]
    for _ in range(40):
        inner = [inner, inner]
    data["tracks"][next(iter(data["tracks"]))]["state"]["position"] = inner
    return None


def _bytearray_bomb(data):
    # builtins.bytearray(10**11): 100 GB asked for in a few bytes
    return (b"\x80\x04\x95\x00\x00\x00\x00\x00\x00\x00\x00\x8c\x08builtins\x94\x8c\tbytearray"
            b"\x94\x93\x94\x8a\x06\x00\xe8vH\x17\x00\x85\x94R\x94.")


PICKLE_CASES = {
    "map_features is a list": lambda d: d.__setitem__("map_features", list(d["map_features"].values())),
    "metadata is a string": lambda d: d.__setitem__("metadata", "nuscenes"),
    "tracks is an int": lambda d: d.__setitem__("tracks", 5),
    "NaN ego positions": lambda d: d["tracks"][d["metadata"]["sdc_id"]]["state"]["position"].__setitem__(
        slice(None), float("nan")),
    "memo bomb (shared nested lists)": _memo_bomb,
    "bytearray bomb": _bytearray_bomb,
}
for _name, _mut in PICKLE_CASES.items():
    case("14 importers", f"scenarionet: {_name}")(_pickle_case(_mut))


def _cr_case(old: str, new: str):
    def fn(ctx):
        text = _commonroad_text()
        if text is None:
            return True
        d = ctx.dir()
        import re
        (d / "a.xml").write_text(re.sub(old, new, text, count=1))
        res = ctx.run("import", "commonroad", d / "a.xml", "--out", d / "o", timeout=300)
        return clean_error(res, "a.xml")
    return fn


case("14 importers", "commonroad: text number")(_cr_case(r"<x>[^<]*</x>", "<x>abc</x>"))
case("14 importers", "commonroad: NaN number")(_cr_case(r"<x>[^<]*</x>", "<x>nan</x>"))
case("14 importers", "commonroad: text timeStepSize")(_cr_case(r'timeStepSize="[^"]*"', 'timeStepSize="fast"'))


def _av2_case(mutate_df=None, mutate_map=None):
    def fn(ctx):
        src = sorted((SHARED / "av2" / "motion_forecasting").glob("*"))
        src = [s for s in src if s.is_dir()]
        if not src:
            return True
        import shutil
        d = ctx.dir()
        dst = d / src[0].name
        shutil.copytree(src[0], dst)
        if mutate_df:
            import pyarrow.parquet as pq
            import pyarrow as pa
            pqf = next(dst.glob("scenario_*.parquet"))
            df = pq.read_table(pqf).to_pandas()
            df = mutate_df(df)
            pq.write_table(pa.Table.from_pandas(df), pqf)
        if mutate_map:
            mf = next(dst.glob("log_map_archive_*.json"))
            mf.write_text(mutate_map(mf.read_text()))
        res = ctx.run("import", "av2", dst, "--out", d / "o", timeout=300)
        return clean_error(res, dst.name)
    return fn


def _nan_pos(df):
    df["position_x"] = float("nan")
    return df


def _str_col(df):
    df["timestep"] = "t"
    return df


case("14 importers", "av2: NaN positions")(_av2_case(_nan_pos))
case("14 importers", "av2: text timesteps")(_av2_case(_str_col))
case("14 importers", "av2: map nested too deep")(
    _av2_case(mutate_map=lambda t: '{"lane_segments": ' + "[" * 100000 + "]" * 100000 + "}"))


# 15. recursive folders --------------------------------------------------------------------
@case("15 recursive folders", "validate DIR with files in sub-folders")
def _(ctx):
    d = ctx.dir()
    (d / "a" / "b").mkdir(parents=True)
    (d / "a" / "b" / "s.json").write_text(ctx.scene().read_text())
    res = ctx.run("validate", d / "a")
    return res[0] == 0 and "1 files ok" in res[1]


@case("15 recursive folders", "run DIR with files in sub-folders")
def _(ctx):
    d = ctx.dir()
    (d / "a" / "b").mkdir(parents=True)
    (d / "a" / "b" / "s.json").write_text(ctx.scene().read_text())
    res = run_args(ctx, d / "out", scen=d / "a")
    return res[0] == 0 and len(_rows(d / "out")) == 1


# 16. nuPlan tokens ------------------------------------------------------------------------
@case("16 nuPlan tokens", "ScenarioNet nuPlan pickle keeps its token as the id")
def _(ctx):
    data = _nuscenes_pickle()
    if data is None:
        return True
    d = ctx.dir()
    token = "9e30155b8bb55fd9"
    data["id"] = token
    data["metadata"] = dict(data["metadata"], dataset="nuplan", scenario_token=token,
                            scenario_id=token)
    (d / "a.pkl").write_bytes(pickle.dumps(data))
    res = ctx.run("import", "scenarionet", d / "a.pkl", "--out", d / "o", timeout=300)
    files = list((d / "o").glob("*.json"))
    return res[0] == 0 and len(files) == 1 and json.loads(files[0].read_text())["id"] == token


# ------------------------------------------------------------------------------ main
def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--dualad", default=str(Path(sys.executable).parent / "dualad"))
    ap.add_argument("--pythonpath", default=None, help="run the code of another checkout")
    ap.add_argument("--only", default=None, help="run only these classes (numbers, comma-separated)")
    ap.add_argument("--jobs", type=int, default=1, help="cases run at once")
    ap.add_argument("--json", default=None, help="also write the counts to this file")
    args = ap.parse_args(argv)
    env = dict(os.environ)
    env.pop("OPENAI_API_KEY", None)
    env["DUALAD_LLM_API_KEY"] = KEY
    if args.pythonpath:
        env["PYTHONPATH"] = args.pythonpath
    counts: dict[str, list[int]] = defaultdict(lambda: [0, 0])
    failed: list[str] = []
    with tempfile.TemporaryDirectory(prefix="dualad-hostile-") as tmp:
        env["DUALAD_CACHE_DIR"] = str(Path(tmp) / "cache")
        ctx = Ctx(shlex.split(args.dualad), env, Path(tmp))
        ctx.scene()
        only = set(args.only.split(",")) if args.only else None
        selected = [c for c in CASES if not only or c[0].split()[0] in only]

        def one(item):
            cls, name, fn = item
            t0 = time.monotonic()
            try:
                ok = bool(fn(ctx))
            except Exception as exc:  # noqa: BLE001  (a broken case counts as not handled)
                ok = False
                name = f"{name} ({type(exc).__name__}: {exc})"
            return cls, name, ok, time.monotonic() - t0

        from concurrent.futures import ThreadPoolExecutor

        with ThreadPoolExecutor(max(1, args.jobs)) as pool:
            for cls, name, ok, dt in pool.map(one, selected):
                counts[cls][0 if ok else 1] += 1
                print(f"{'ok  ' if ok else 'BAD '} {cls:24s} {name}  ({dt:.1f} s)", flush=True)
                if not ok:
                    failed.append(f"{cls}: {name}")
    print("\nclass                     handled  not")
    for cls in sorted(counts, key=lambda c: int(c.split()[0])):
        good, bad = counts[cls]
        print(f"{cls:24s}  {good:7d}  {bad:3d}")
    total_good = sum(c[0] for c in counts.values())
    total_bad = sum(c[1] for c in counts.values())
    print(f"{'total':24s}  {total_good:7d}  {total_bad:3d}")
    if args.json:
        Path(args.json).write_text(json.dumps({k: v for k, v in counts.items()}, indent=1))
    return 0 if not total_bad else 1


if __name__ == "__main__":
    sys.exit(main())
