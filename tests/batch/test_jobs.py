"""Discovery, hashing, robot names, start times, and one task against `loadid estimate`."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import pytest
from click.testing import CliRunner

from loadid_cli.batch import EstimateSettings, LogResult, content_hash, discover_logs, make_jobs
from loadid_cli.batch.jobs import run_job
from loadid_cli.cli import main
from loadid_cli.errors import DataFormatError

ROOT = Path(__file__).resolve().parents[2]


def test_discover_files_folders_globs_and_bags(tmp_path):
    (tmp_path / "a").mkdir()
    (tmp_path / "a" / "one.csv").write_text("t\n0\n")
    (tmp_path / "a" / "one.truth.json").write_text("{}")
    (tmp_path / "a" / ".hidden.csv").write_text("t\n0\n")
    bag = tmp_path / "a" / "bag1"
    bag.mkdir()
    (bag / "metadata.yaml").write_text("rosbag2_bagfile_information: {}\n")
    (bag / "bag1_0.mcap").write_bytes(b"x")
    (tmp_path / "b.mcap").write_bytes(b"x")
    found = discover_logs([str(tmp_path / "a"), str(tmp_path / "*.mcap")])
    names = sorted(p.name for p in found)
    assert names == ["b.mcap", "bag1", "one.csv"]  # a bag folder is one log
    # the same log named twice is one job
    again = discover_logs([str(tmp_path / "b.mcap"), str(tmp_path / "." / "b.mcap")])
    assert len(again) == 1


@pytest.mark.parametrize("arg", ["nothing-here", "nope/*.csv"])
def test_discover_names_what_is_missing(tmp_path, arg):
    with pytest.raises(DataFormatError, match="no such file"):
        discover_logs([str(tmp_path / arg)])


def test_discover_empty_folder(tmp_path):
    with pytest.raises(DataFormatError, match="no log found"):
        discover_logs([str(tmp_path)])


def test_content_hash_follows_the_bytes_not_the_name(tmp_path):
    a = tmp_path / "a.csv"
    a.write_bytes(b"t,x\n0,1\n")
    b = tmp_path / "b.csv"
    shutil.copy(a, b)
    assert content_hash(a) == content_hash(b)
    b.write_bytes(b"t,x\n0,2\n")
    assert content_hash(a) != content_hash(b)
    folder = tmp_path / "bag"
    folder.mkdir()
    (folder / "metadata.yaml").write_text("x")
    h1 = content_hash(folder)
    (folder / "metadata.yaml").write_text("y")
    assert content_hash(folder) != h1


def test_robot_names_and_mapping_rule(tmp_path):
    log = tmp_path / "robots" / "ur5-left" / "2026-01-02T03-04-05.csv"
    log.parent.mkdir(parents=True)
    log.write_text("t\n0\n")
    (log.parent / "loadid.toml").write_text('reference = "ft"\n')
    (job,) = make_jobs([log], EstimateSettings())
    assert job.robot == "ur5-left"
    assert job.mapping == str(log.parent / "loadid.toml")
    (job,) = make_jobs([log], EstimateSettings(), robot_pattern=r"robots/(?P<robot>ur5)",
                       mapping="other.toml")
    assert job.robot == "ur5" and job.mapping == "other.toml"
    with pytest.raises(DataFormatError, match="--robot-pattern"):
        make_jobs([log], EstimateSettings(), robot_pattern="(")


def test_settings_key_changes_with_every_option(tmp_path):
    base = EstimateSettings()
    keys = {base.key(), EstimateSettings(model="stacked").key(),
            EstimateSettings(offsets=False).key(), EstimateSettings(threshold=2.0).key(),
            EstimateSettings(segment=(1.0, float("inf"))).key(),
            EstimateSettings(consistent=True).key(), EstimateSettings(poses=True).key()}
    assert len(keys) == 7
    prior = tmp_path / "prior.toml"
    prior.write_text("mass = 1.0\n")
    before = EstimateSettings(prior=str(prior)).key()
    prior.write_text("mass = 2.0\n")
    assert EstimateSettings(prior=str(prior)).key() != before  # the file's content counts


def _cli_json(argv):
    result = CliRunner().invoke(main, argv, catch_exceptions=False)
    assert result.exit_code == 0, result.output
    return json.loads(result.stdout)


@pytest.mark.parametrize("settings,argv", [
    (EstimateSettings(), []),
    (EstimateSettings(model="stacked", threshold=2.0), ["--model", "stacked",
                                                        "--threshold", "2"]),
    (EstimateSettings(segment=(5.0, float("inf")), sequences=(("a", 0.0, 10.0),)),
     ["--segment", "5:", "--sequence", "a=0:10"]),
    (EstimateSettings(consistent=True, prior="box:0.2,0.2,0.2", poses=False),
     ["--consistent", "--prior", "box:0.2,0.2,0.2", "--no-poses"]),
])
def test_a_task_gives_exactly_what_estimate_json_gives(settings, argv, monkeypatch):
    monkeypatch.chdir(ROOT)
    (job,) = make_jobs([Path("data/thesis-sim.csv")], settings)
    result = run_job(job)
    assert result.ok, result.error
    assert result.estimate == _cli_json(["estimate", "data/thesis-sim.csv", "--json", *argv])
    # and the stored form reads back to the same result
    assert LogResult.from_dict(json.loads(json.dumps(result.to_dict()))) == result


def test_a_bad_log_is_a_result_with_its_reason(tmp_path):
    bad = tmp_path / "broken.csv"
    bad.write_text("t,arm1.fx\n0,1\n")
    (job,) = make_jobs([bad], EstimateSettings())
    result = run_job(job)
    assert not result.ok and result.estimate is None
    assert "broken.csv" in result.error and "\n" not in result.error
    assert result.start_source == "mtime"
    assert result.start_time == pytest.approx(os.path.getmtime(bad))


def test_start_time_from_the_file_name(fleet):
    folder, events = fleet
    (job,) = make_jobs([folder / events.change_log], EstimateSettings())
    result = run_job(job)
    assert result.ok and result.start_source == "name"
    from datetime import UTC, datetime

    stamp = Path(events.change_log).stem
    assert result.start_time == datetime.strptime(stamp, "%Y-%m-%dT%H-%M-%S").replace(
        tzinfo=UTC).timestamp()
