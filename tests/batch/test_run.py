"""Engines, resuming, the fleet table and flags, the fleet page and the CLI."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest
from click.testing import CliRunner

from loadid_cli.batch import BatchOptions, EstimateSettings, run_batch
from loadid_cli.batch.run import MARKER
from loadid_cli.cli import main

ROOT = Path(__file__).resolve().parents[2]


def _by_path(outcome):
    return {Path(r.job.path).as_posix(): r.estimate for r in outcome.results}


@pytest.mark.slow
def test_pool_and_serial_give_identical_results(fleet, tmp_path):
    folder, _ = fleet
    logs = sorted(str(p) for p in folder.glob("cell-a/*.csv"))[:6]
    one = run_batch(logs, tmp_path / "one", EstimateSettings())
    two = run_batch(logs, tmp_path / "two", EstimateSettings(), BatchOptions(jobs=2))
    assert _by_path(one) == _by_path(two)
    pd.testing.assert_frame_equal(one.frame.drop(columns="elapsed"),
                                  two.frame.drop(columns="elapsed"))


@pytest.mark.slow
def test_dask_local_cluster_gives_identical_results(fleet, tmp_path):
    pytest.importorskip("dask.distributed", reason="dask[distributed] is not installed")
    folder, _ = fleet
    logs = sorted(str(p) for p in folder.glob("cell-b/*.csv"))[:4]
    local = run_batch(logs, tmp_path / "local", EstimateSettings())
    dask = run_batch(logs, tmp_path / "dask", EstimateSettings(), BatchOptions(dask="local"))
    assert _by_path(local) == _by_path(dask)


def test_rerun_skips_what_is_done_and_force_redoes_it(fleet, tmp_path):
    folder, _ = fleet
    logs = sorted(str(p) for p in folder.glob("cell-c/*.csv"))[:5]
    first = run_batch(logs[:3], tmp_path / "out", EstimateSettings())
    assert len(first.computed) == 3
    second = run_batch(logs, tmp_path / "out", EstimateSettings())
    assert sorted(second.computed) == sorted(logs[3:])
    assert len(second.results) == 5
    other = run_batch(logs, tmp_path / "out", EstimateSettings(offsets=False))
    assert len(other.computed) == 5  # other settings are other results
    forced = run_batch(logs, tmp_path / "out", EstimateSettings(), BatchOptions(force=True))
    assert len(forced.computed) == 5


@pytest.mark.slow
def test_killed_batch_resumes_with_only_the_unfinished_logs(fleet, tmp_path):
    folder, _ = fleet
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "loadid_cli", "batch", str(folder), "-o", str(out),
           "--quiet"]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    runs = out / "runs"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and proc.poll() is None:
        if runs.is_dir() and len(list(runs.glob("*.json"))) >= 5:
            break
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    finished = len(list(runs.glob("*.json")))
    total = len(list(folder.rglob("*.csv")))
    assert 5 <= finished < total, "the batch ended before it could be killed halfway"
    rerun = run_batch([str(folder)], out, EstimateSettings())
    assert len(rerun.computed) == total - finished
    assert len(rerun.results) == total
    assert not list(runs.glob(".*.tmp")), "a killed write left a temporary file"


@pytest.mark.slow
def test_fleet_flags_the_change_and_the_drift_only(fleet, tmp_path):
    folder, events = fleet
    outcome = run_batch([str(folder)], tmp_path / "out", EstimateSettings(),
                        BatchOptions(jobs=2))
    assert not outcome.failed
    kinds = [(f.kind, f.robot) for f in outcome.flags]
    assert kinds == [("change", events.change_robot), ("drift", events.drift_robot)]
    change, drift = outcome.flags
    assert Path(change.path).as_posix().endswith(events.change_log)
    assert "mass" in change.quantities
    assert drift.quantities == (f"offset.ft.{events.drift_axis}",)
    # flagged at or after the drift began, on that robot's logs
    order = sorted(p.name for p in (folder / events.drift_robot).glob("*.csv"))
    assert order.index(Path(drift.path).name) >= order.index(Path(events.drift_from).name)
    table = pd.read_parquet(tmp_path / "out" / "results.parquet")
    assert len(table) == events.n_logs
    for col in ("path", "content_hash", "robot", "start_time", "duration", "mass", "mass_std",
                "com_x", "inertia_com_xx_std", "O", "sigma_min", "unobservable", "warnings",
                "error"):
        assert col in table.columns
    csv = pd.read_csv(tmp_path / "out" / "results.csv")
    assert list(csv.columns) == list(table.columns)


@pytest.mark.slow
def test_cli_batch_writes_the_fleet_page_and_reports_failures(fleet, tmp_path):
    folder, events = fleet
    logs = tmp_path / "logs"
    logs.mkdir()
    for p in sorted((folder / "cell-a").glob("*.csv"))[:3]:
        (logs / p.name).write_bytes(p.read_bytes())
    (logs / "damaged.csv").write_text("t,arm1.fx\n0,1\n")
    before = {p.name: p.read_bytes() for p in logs.iterdir()}
    out = tmp_path / "fleet"
    result = CliRunner().invoke(main, ["batch", str(logs), "-o", str(out), "--json",
                                       "--quiet"])
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout)
    assert summary["logs"] == 4 and summary["computed"] == 4
    assert [f["path"] for f in summary["failed"]] == [str(logs / "damaged.csv")]
    assert "warning:" in result.stderr and "damaged.csv" in result.stderr
    page = (out / "index.html").read_text()
    assert "Logs that failed" in page and "damaged.csv" in page
    assert page.count("<caption>") == page.count("<table>")
    assert 'alt="' in page and (out / "figures" / "fleet_logs.png").is_file()
    assert {p.name: p.read_bytes() for p in logs.iterdir()} == before  # inputs untouched
    again = CliRunner().invoke(main, ["batch", str(logs), "-o", str(out), "--quiet"])
    assert again.exit_code == 0 and "4 logs already done" in again.stderr


def test_cli_batch_refuses_an_output_it_did_not_write(tmp_path, fleet):
    folder, _ = fleet
    other = tmp_path / "notes"
    other.mkdir()
    (other / "thesis.tex").write_text("keep me")
    result = CliRunner().invoke(main, ["batch", str(folder), "-o", str(other)])
    assert result.exit_code == 2
    assert "did not write" in result.stderr and "Traceback" not in result.output
    assert (other / "thesis.tex").read_text() == "keep me"
    assert not (other / MARKER).exists()
    log = next(folder.rglob("*.csv"))
    result = CliRunner().invoke(main, ["batch", str(log), "-o", str(log)])
    assert result.exit_code == 2


@pytest.mark.slow
def test_cli_batch_dask_without_a_scheduler_is_one_line(fleet, tmp_path, monkeypatch):
    pytest.importorskip("dask.distributed", reason="dask[distributed] is not installed")
    monkeypatch.setattr("loadid_cli.batch.engine.SCHEDULER_TIMEOUT", "1s")
    folder, _ = fleet
    log = str(next(folder.rglob("*.csv")))
    result = CliRunner().invoke(main, ["batch", log, "-o", str(tmp_path / "o"), "--dask",
                                       "tcp://127.0.0.1:9", "--quiet"])
    assert result.exit_code == 2, result.output
    assert "cannot reach the scheduler" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1
    assert os.path.isdir(tmp_path / "o")


def test_cli_batch_bad_map_is_one_error_before_any_log(fleet, tmp_path):
    # a --map applies to every log: a bad one was a warning per log and exit 0
    folder, _ = fleet
    bad = tmp_path / "map.toml"
    bad.write_text("mass = 3\n")
    out = tmp_path / "fleet"
    result = CliRunner().invoke(main, ["batch", str(folder), "-o", str(out), "--map",
                                       str(bad), "--quiet"])
    assert result.exit_code == 2 and "Traceback" not in result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: {bad}: unknown key")
    assert not out.exists()


def test_cli_batch_failure_warning_names_the_log_once(tmp_path):
    logs = tmp_path / "logs"
    logs.mkdir()
    (logs / "damaged.csv").write_text("t,arm1.fx\n0,1\n")
    result = CliRunner().invoke(main, ["batch", str(logs), "-o", str(tmp_path / "o"),
                                       "--quiet", "--json"])
    assert result.exit_code == 0, result.output
    json.loads(result.stdout)  # stdout is only the JSON
    warning = [ln for ln in result.stderr.splitlines() if ln.startswith("warning:")]
    assert len(warning) == 1 and warning[0].count("damaged.csv") == 1, warning


def test_pool_workers_run_their_fits_on_one_thread(monkeypatch):
    """The local pool's initializer: each worker process keeps its fit's passes in its one
    thread (the logs already run in parallel processes), unless the user chose."""
    from loadid_cli._parallel import THREADS_VARIABLE, thread_count
    from loadid_cli.batch.engine import _one_blas_thread

    monkeypatch.setenv(THREADS_VARIABLE, "2")  # so that the test's end restores the original
    monkeypatch.delenv(THREADS_VARIABLE)
    _one_blas_thread()
    assert thread_count() == 1
    monkeypatch.setenv(THREADS_VARIABLE, "3")
    _one_blas_thread()
    assert thread_count() == 3
