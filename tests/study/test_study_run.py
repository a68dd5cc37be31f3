"""``frictionstage study`` run as a user would (subprocesses, bounded by timeouts): the issue's
study on the local pool and on dask, killed workers, a case that kills every worker, Ctrl-C and
resume, a killed driver, no workers, and a running dask cluster that loses a worker."""

import json
import math
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import psutil
import pytest
import xarray as xr

import frictionstage
from frictionstage.study import CaseStatus, read_study_json

HERE = Path(__file__).resolve().parent
ISSUE_STUDY = HERE.parents[1] / "examples" / "study.toml"
FINAL = ("x_m", "y_m", "theta_rad", "vx_m_s", "vy_m_s", "omega_rad_s")
COMPARED = (*FINAL, "direction_deg", "contact_periods", "balance_residual_J", "steps",
            "rhs_evaluations", "events", "status", "error")  # fmt: skip

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")


def env(slow=None):
    e = dict(os.environ)
    src = str(Path(frictionstage.__file__).resolve().parents[1])
    e["PYTHONPATH"] = os.pathsep.join([src, str(HERE), e.get("PYTHONPATH", "")])
    if slow is not None:
        e["FRICTIONSTAGE_TEST_SLOW"] = str(slow)
    return e


def cli(*args, slow=None, timeout=120):
    return subprocess.run(
        [sys.executable, "-m", "frictionstage.cli", "study", *map(str, args)],
        capture_output=True, text=True, timeout=timeout, env=env(slow),
    )  # fmt: skip


def start_cli(*args, slow=None):
    # Its own session: a signal to its group reaches the driver and its workers, as Ctrl-C
    # in a terminal does, and nothing else.
    return subprocess.Popen(
        [sys.executable, "-m", "frictionstage.cli", "study", *map(str, args)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env(slow),
        start_new_session=True,
    )  # fmt: skip


def _signal_masks(pid):
    """The blocked, ignored and caught signal masks of every thread of ``pid``."""
    out = {}
    try:
        for task in Path(f"/proc/{pid}/task").iterdir():
            lines = (task / "status").read_text().splitlines()
            out[task.name] = [x for x in lines if x.startswith(("SigBlk", "SigIgn", "SigCgt"))]
    except OSError as exc:
        return f"unreadable: {exc}"
    return out


def wait_for(predicate, timeout, what, proc=None):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        if proc is not None and proc.poll() is not None:
            raise AssertionError(f"exited ({proc.returncode}) before {what}: {proc.stderr.read()}")
        time.sleep(0.1)
    raise AssertionError(f"timed out waiting for {what}")


def worker_children(pid):
    try:
        kids = psutil.Process(pid).children()
    except psutil.NoSuchProcess:
        return []
    return [k for k in kids if "spawn_main" in " ".join(k.cmdline())]


def gone(procs, timeout=5.0):
    _, alive = psutil.wait_procs(procs, timeout=timeout)
    return [p for p in alive if p.status() != psutil.STATUS_ZOMBIE]


def cases_ok(store):
    info = read_study_json(store) or {}
    return info.get("cases_ok", 0)


def study_file(tmp_path, cases=24, hook="slow", duration=2e-3, extra=""):
    amplitudes = [100.0 + 2.0 * k for k in range(cases // 2)]
    text = f"""
[problem]
preset = "thesis"
[problem.drive]
directions_deg = [60, 60, 60]
[study]
duration = {duration}
derived = ["study_hooks:{hook}"]
[axes]
"drive.amplitude" = {amplitudes}
"drive.directions_deg" = [[60, 60, 60], [75, 135, 15]]
{extra}
"""
    path = tmp_path / "study.toml"
    path.write_text(text)
    return path


# A process that compiles a core itself and one that loads it from numba's cache can differ
# in the last bits (seen: 1.434851129697268e-05 against ...241e-05, 2e-14 relative, for one
# LuGre case). The study's workers and the independent runs they are compared with bit for
# bit must therefore run the same machine code: the cores are compiled once, in a process of
# their own, before any study starts, and the independent runs are made in a fresh process.
_WARM = """
from frictionstage import Problem, simulate
for law in ("thesis", "lugre"):
    p = Problem.from_preset("thesis").with_values(
        {"model.friction": law, "drive.directions_deg": [60, 60, 60]})
    simulate(p, 1e-3)
"""

_DIRECT = """
import json, sys
from frictionstage.study import load_study, run_case
study = load_study(sys.argv[1])
out = []
for i in range(study.n_cases):
    changes, duration = study.split(i, study.case_values(i))
    direct = run_case(study.problem, changes, duration)
    out.append({name: float(direct[name]) for name in sys.argv[2:]})
print(json.dumps(out))
"""

_ISSUE_CASE = """
import json, sys
from frictionstage import simulate
from frictionstage.study import load_study
problem = load_study(sys.argv[1]).problem.with_values(
    {"drive.amplitude": 125.0, "parameters.friction_coefficient": 0.2, "model.friction": "lugre"}
)
exact = simulate(problem.with_values({"solver.sample_interval": 0.02}), 0.02)
default = simulate(problem, 0.02, keep_samples=False)
print(json.dumps({"exact": [float(exact[v][-1]) for v in ("x_m", "y_m", "theta_rad")],
                  "default_x": float(default.x_m[-1])}))
"""


def fresh_python(script, *args):
    """Run ``script`` in a fresh process; its JSON output."""
    r = subprocess.run(
        [sys.executable, "-c", script, *map(str, args)],
        capture_output=True, text=True, timeout=600, env=env(),
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout) if r.stdout.strip() else None


@pytest.fixture(scope="module", autouse=True)
def compiled_cores():
    fresh_python(_WARM)


def check_against_direct_runs(store, study_path):
    """Every finished case equals an independent run of its problem (no hook, no study
    machinery, in a fresh process)."""
    ds = xr.open_zarr(store).load()
    assert (ds.status.values == CaseStatus.OK).all(), ds.error.values
    for i, direct in enumerate(fresh_python(_DIRECT, study_path, *FINAL)):
        for name in FINAL:
            assert ds[name].values[i] == direct[name], (i, name)
    return ds


# ---------------------------------------------------------------------------- the issue's study
@pytest.fixture(scope="module")
def issue_local(tmp_path_factory):
    """The issue's study on the local pool: ``(folder, {"local": its run})``, with the
    ``study.json`` it wrote kept as ``first_study.json`` (a later test runs it again)."""
    root = tmp_path_factory.mktemp("issue")
    run = cli(ISSUE_STUDY, "--out", root / "local")
    if (root / "local" / "study.json").exists():  # else the tests report the failed run
        (root / "first_study.json").write_bytes((root / "local" / "study.json").read_bytes())
    return root, {"local": run}


@pytest.fixture(scope="module")
def issue_stores(issue_local):
    """The same study on the local pool and on a dask LocalCluster (a slow test's only)."""
    root, runs = issue_local
    runs = dict(runs)
    runs["dask-local"] = cli(
        ISSUE_STUDY, "--out", root / "dask", "--scheduler", "dask-local", "--workers", "2"
    )
    return root, runs


@pytest.mark.slow  # dask clusters
def test_issue_study_on_local_and_dask_local_is_identical(issue_stores):
    root, runs = issue_stores
    for name, r in runs.items():
        assert r.returncode == 0, (name, r.stderr)
        assert "12 cases" in r.stdout and "0 failed" in r.stdout
    local = xr.open_zarr(root / "local").load()
    dask = xr.open_zarr(root / "dask").load()
    assert (local.status.values == 0).all() and (dask.status.values == 0).all()
    for name in COMPARED:
        np.testing.assert_array_equal(local[name].values, dask[name].values, err_msg=name)
    for axis in ("drive.amplitude", "parameters.friction_coefficient", "model.friction"):
        np.testing.assert_array_equal(local[axis].values, dask[axis].values)
    # The two friction laws part ways, and the study shows it.
    lugre = local.where(local["model.friction"] == "lugre", drop=True)
    thesis = local.where(local["model.friction"] == "thesis", drop=True)
    assert not np.array_equal(lugre.x_m.values, thesis.x_m.values)
    # One case against a direct simulate of the same problem.
    sel = local.where(
        (local["drive.amplitude"] == 125.0)
        & (local["parameters.friction_coefficient"] == 0.2)
        & (local["model.friction"] == "lugre"),
        drop=True,
    ).squeeze("case")
    ref = fresh_python(_ISSUE_CASE, ISSUE_STUDY)
    assert [float(sel.x_m), float(sel.y_m), float(sel.theta_rad)] == ref["exact"]
    # with the default 1 us samples: equal to rounding
    assert float(sel.x_m) == pytest.approx(ref["default_x"], rel=1e-12)
    info = json.loads((root / "first_study.json").read_text())
    assert info["cases_total"] == 12 and info["cases_computed_this_run"] == 12
    assert info["cases_reused"] == 0 and info["cases_failed"] == 0
    assert "study: 12/12 cases (100.0%)" in runs["local"].stderr  # the log line, no terminal


def test_same_command_again_reuses_and_other_study_is_refused(issue_local, tmp_path):
    root, _ = issue_local
    again = cli(ISSUE_STUDY, "--out", root / "local", "--no-report")
    assert again.returncode == 0, again.stderr
    info = json.loads((root / "local" / "study.json").read_text())
    assert info["cases_reused"] == 12 and info["cases_computed_this_run"] == 0
    other = tmp_path / "other.toml"
    other.write_text(ISSUE_STUDY.read_text().replace("0.02", "0.01"))
    r = cli(other, "--out", root / "local")
    assert r.returncode == 2
    assert "holds a different study (it differs in the duration" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


# ---------------------------------------------------------------------------- faults, local
@pytest.mark.slow  # 10-25 s: workers killed and restarted
def test_case_that_kills_its_worker_fails_and_the_study_goes_on(tmp_path):
    path = study_file(tmp_path, cases=6, hook="kill_poisoned")
    text = path.read_text().replace("[100.0, 102.0, 104.0]", "[100.0, 123.0, 150.0]")
    path.write_text(text)
    r = cli(path, "--out", tmp_path / "s", "--retries", "1", "--workers", "2")
    assert r.returncode == 1, r.stderr  # failed cases fail the command
    assert "frictionstage study: 2 of 6 cases failed:" in r.stderr
    assert "  2 x worker process … was killed by SIGKILL" in r.stderr  # one reason, 2 cases
    ds = xr.open_zarr(tmp_path / "s").load()
    poisoned = ds["drive.amplitude"].values == 123.0
    assert poisoned.sum() == 2
    assert (ds.status.values[poisoned] == CaseStatus.WORKER_LOST).all()
    assert (ds.status.values[~poisoned] == CaseStatus.OK).all()
    for msg in ds.error.values[poisoned]:
        assert "was killed by SIGKILL" in msg and "died 2 times" in msg
    assert (ds.attempts.values[poisoned] == 2).all()
    info = read_study_json(tmp_path / "s")
    assert info["cases_failed"] == 2 and info["cases_computed_this_run"] == 6
    assert "2 failed" in r.stdout
    report = (tmp_path / "s" / "report.html").read_text()
    assert "was killed by SIGKILL" in report  # the failures are listed
    # accepted failures: the same store again (all reused), exit 0, the reasons still said
    again = cli(path, "--out", tmp_path / "s", "--allow-failures")
    assert again.returncode == 0, again.stderr
    assert "2 of 6 cases failed:" in again.stderr and "6 reused" in again.stdout


TWO_AXES_WITH_A_TIGHT_LIMIT = """
title = "amplitude and gap, a step limit too tight for some"
[problem]
preset = "thesis"
[problem.drive]
directions_deg = [60, 60, 60]
[study]
duration = 0.02
[axes]
"drive.amplitude" = [100.0, 120.0, 140.0, 160.0]
"parameters.gap" = [8e-6, 9e-6, 1e-5, 1.1e-5, 1.2e-5]
"solver.max_steps" = [250, 50000000]
"""


def test_failed_cases_fail_the_command_with_their_reasons(tmp_path):
    path = tmp_path / "two.toml"
    path.write_text(TWO_AXES_WITH_A_TIGHT_LIMIT)
    r = cli(path, "--out", tmp_path / "s", "--workers", "2")
    ds = xr.open_zarr(tmp_path / "s").load()
    failed = ds.status.values == CaseStatus.SIMULATION_FAILED
    n = int(failed.sum())
    # more contact at high amplitude and a small gap takes more steps than 250
    assert 0 < n < 20 and (ds["solver.max_steps"].values[failed] == 250).all()
    assert r.returncode == 1, r.stderr
    assert (
        f"frictionstage study: {n} of 40 cases failed:\n  {n} x integration stopped at t = … s"
        in r.stderr
    )
    for msg in ds.error.values[failed]:  # whole, never cut
        assert msg.startswith("integration stopped at t = ") and msg.endswith("0.001 s.")
    report = (tmp_path / "s" / "report.html").read_text()
    assert report.count('class="chart heat"') >= 2 and f"{n} of 40 cases failed" in report
    again = cli(path, "--out", tmp_path / "s", "--allow-failures")
    assert again.returncode == 0 and f"{n} of 40 cases failed" in again.stderr


@pytest.mark.slow  # 10-25 s: workers killed and restarted
def test_killed_worker_loses_nothing_and_its_case_is_retried(tmp_path):
    path = study_file(tmp_path, cases=24)
    p = start_cli(path, "--out", tmp_path / "s", "--workers", "2", slow=0.4)  # ~5 s of work
    try:
        wait_for(lambda: cases_ok(tmp_path / "s") >= 1, 60, "first results", p)  # after ~2 s
        victim = worker_children(p.pid)[0]
        victim.send_signal(signal.SIGKILL)
        out, err = p.communicate(timeout=90)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
    assert p.returncode == 0, err
    ds = check_against_direct_runs(tmp_path / "s", path)
    assert int(ds.attempts.max()) == 2  # the case the worker was running ran again
    info = read_study_json(tmp_path / "s")
    assert info["cases_retried_this_run"] >= 1 and info["cases_ok"] == 24
    assert f"worker process {victim.pid} was killed by SIGKILL while running case" in err


@pytest.mark.slow  # about 40 s: a study long enough that a loaded machine interrupts it
@pytest.mark.parametrize("scheduler", ["local", "dask-local"])
def test_ctrl_c_keeps_what_is_finished_and_the_same_command_resumes(tmp_path, scheduler):
    n = 48
    path = study_file(tmp_path, cases=n)
    args = [path, "--out", tmp_path / "s", "--scheduler", scheduler, "--workers", "2"]
    # ~36 s of work: a loaded machine still interrupts it (the rest runs at full speed on
    # resuming, so the size costs the test little)
    p = start_cli(*args, slow=1.5)
    try:
        wait_for(lambda: cases_ok(tmp_path / "s") >= 4, 90, "first results", p)
        family = psutil.Process(p.pid).children(recursive=True)
        masks = _signal_masks(p.pid)  # what the driver does with SIGINT, if it is ignored
        os.killpg(p.pid, signal.SIGINT)  # as Ctrl-C in a terminal
        out, err = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
    assert p.returncode == 130, f"{err}\ndriver's signal masks when interrupted: {masks}"
    assert "run the same command again to resume" in err
    assert "Traceback" not in err
    assert not gone(family), "processes left behind"
    before = xr.open_zarr(tmp_path / "s").load()
    done_before = int((before.status.values == 0).sum())
    assert 4 <= done_before < n
    info = read_study_json(tmp_path / "s")
    assert info["state"] == "interrupted" and info["cases_ok"] == done_before

    r = cli(*args, slow=0.0)
    assert r.returncode == 0, r.stderr
    info = read_study_json(tmp_path / "s")
    assert info["cases_reused"] == done_before
    assert info["cases_computed_this_run"] == n - done_before
    assert info["state"] == "complete"
    after = check_against_direct_runs(tmp_path / "s", path)
    finished = before.status.values == 0
    np.testing.assert_array_equal(after.x_m.values[finished], before.x_m.values[finished])


@pytest.mark.slow  # 10-25 s: a driver killed and resumed
def test_killed_driver_leaves_no_workers_and_resumes(tmp_path):
    path = study_file(tmp_path, cases=8)
    p = start_cli(path, "--out", tmp_path / "s", "--workers", "2", slow=0.2)
    try:
        workers = wait_for(lambda: len(worker_children(p.pid)) == 2 and worker_children(p.pid),
                           60, "two workers")  # fmt: skip
        p.send_signal(signal.SIGKILL)
        p.communicate(timeout=30)
        assert not gone(workers), "orphaned workers"
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
    r = cli(path, "--out", tmp_path / "s", "--workers", "2", slow=0.0)
    assert r.returncode == 0, r.stderr
    check_against_direct_runs(tmp_path / "s", path)


# ---------------------------------------------------------------------------- dask clusters
def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def dask_cmd(*args):
    return [sys.executable, "-m", "distributed.cli.dask_" + args[0], *args[1:]]


@pytest.mark.slow  # a dask scheduler of its own
def test_no_scheduler_and_no_workers_give_a_clear_message(tmp_path):
    path = study_file(tmp_path, cases=2)
    port = free_port()
    r = cli(path, "--out", tmp_path / "a", "--scheduler", f"127.0.0.1:{port}",
            "--worker-timeout", "1")  # fmt: skip
    assert r.returncode == 1
    assert f"cannot reach the dask scheduler at tcp://127.0.0.1:{port} within 1 s" in r.stderr
    sched = subprocess.Popen(
        dask_cmd("scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"),
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env(),
    )  # fmt: skip
    try:
        wait_for(lambda: _listening(port), 30, "the scheduler")
        # a study that waited for workers for ever would end in TimeoutExpired here
        r = cli(path, "--out", tmp_path / "b", "--scheduler", f"tcp://127.0.0.1:{port}",
                "--worker-timeout", "2", timeout=60)  # fmt: skip
        assert r.returncode == 1
        assert "no dask worker joined the scheduler" in r.stderr
        assert "dask worker tcp://127.0.0.1" in r.stderr
        r = cli(path, "--out", tmp_path / "c", "--scheduler", f"tcp://127.0.0.1:{port}",
                "--workers", "2")  # fmt: skip
        assert r.returncode == 2 and "has its own workers" in r.stderr
    finally:
        sched.terminate()
        sched.wait(10)


def _listening(port):
    with socket.socket() as s:
        return s.connect_ex(("127.0.0.1", port)) == 0


@pytest.mark.slow  # dask clusters
def test_running_dask_cluster_loses_a_worker_and_the_study_finishes(tmp_path):
    path = study_file(tmp_path, cases=24)
    port = free_port()
    address = f"tcp://127.0.0.1:{port}"
    procs = []
    try:
        procs.append(subprocess.Popen(
            dask_cmd("scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"),
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env(),
        ))  # fmt: skip
        wait_for(lambda: _listening(port), 30, "the scheduler")
        procs.append(subprocess.Popen(
            dask_cmd("worker", address, "--nworkers", "2", "--nthreads", "1", "--host",
                     "127.0.0.1", "--no-dashboard"),
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env(slow=0.4),
        ))  # fmt: skip
        nanny_host = procs[-1].pid
        wait_for(lambda: len(worker_children(nanny_host)) == 2, 60, "two dask workers")
        # The hook runs in the dask workers: their environment sets its 0.4 s (~5 s of work).
        p = start_cli(path, "--out", tmp_path / "s", "--scheduler", address)
        procs.append(p)
        wait_for(lambda: cases_ok(tmp_path / "s") >= 1, 90, "first results", p)
        assert p.poll() is None and cases_ok(tmp_path / "s") < 24  # killed while it runs
        worker_children(nanny_host)[0].send_signal(signal.SIGKILL)
        out, err = p.communicate(timeout=120)
        assert p.returncode == 0, err
    finally:
        for proc in reversed(procs):
            if proc.poll() is None:
                proc.terminate()
                try:
                    proc.wait(15)
                except subprocess.TimeoutExpired:
                    proc.kill()
    check_against_direct_runs(tmp_path / "s", path)
    info = read_study_json(tmp_path / "s")
    assert info["cases_ok"] == 24 and info["cases_failed"] == 0
    assert math.isfinite(info["runs"][-1]["cases_per_s"])
