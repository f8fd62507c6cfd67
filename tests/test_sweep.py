"""Parameter studies: deterministic tables, any executor, errors as rows, resume after a kill."""

from __future__ import annotations

import concurrent.futures as cf
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from cmffc import ConfigError
from cmffc.analysis.metrics import summarise
from cmffc.cli import main
from cmffc.scenario import build
from cmffc.scenario import cases as paper
from cmffc.studies import sweep

SHORT = {"simulation.duration": 2.0}  # contact at 1.59 s: enough to press, quicker
ISSUE_SWEEP = """
scenario = "cmffc-critical"
[grid]
"object.stiffness" = [1e2, 1e3, 1e4, 1e5]
"controller.damping" = [10.0, 20.0, 40.0]
"""


def spec(grid, **sections):
    return {"scenario": "cmffc-critical", "grid": grid, **sections}


@pytest.fixture(scope="module")
def issue_tables(tmp_path_factory):
    """The issue's 12-run sweep on a 2-process pool and on a 2-worker Dask LocalCluster."""
    folder = tmp_path_factory.mktemp("sweep")
    path = folder / "sweep.toml"
    path.write_text(ISSUE_SWEEP)
    pool = sweep.run(path, workers=2, out=folder / "pool")
    with sweep.dask_executor("local", workers=2) as executor:
        dask = sweep.run(path, executor=executor, out=folder / "dask")
    return pool, dask, folder


def test_the_issue_sweep_gives_one_table_on_a_pool_and_on_dask(issue_tables):
    pool, dask, folder = issue_tables
    assert len(pool) == 12
    assert list(pool["status"]) == ["ok"] * 12
    pd.testing.assert_frame_equal(pool, dask)
    on_disk = pd.read_parquet(folder / "pool" / sweep.RESULTS)
    pd.testing.assert_frame_equal(on_disk, pool)
    assert {"object.stiffness", "controller.damping", *sweep.METRICS} <= set(pool.columns)
    # deterministic order: the last grid key varies fastest
    assert list(pool["object.stiffness"][:4]) == [1e2, 1e2, 1e2, 1e3]
    assert list(pool["controller.damping"][:4]) == [10.0, 20.0, 40.0, 10.0]


def test_a_row_equals_a_direct_simulation_of_its_scenario(issue_tables):
    pool, _, _ = issue_tables
    row = pool.iloc[7]
    changes = {
        "object.stiffness": row["object.stiffness"],
        "controller.damping": row["controller.damping"],
    }
    direct = summarise(build(paper.scenario("cmffc-critical").replace(changes)).run())
    for metric, value in direct.as_dict().items():
        assert row[metric] == pytest.approx(value, rel=1e-12, nan_ok=True), metric


def test_an_invalid_value_is_an_error_row_and_the_others_run():
    grid = {"object.stiffness": [1e3, -5.0, 1e4], "simulation.duration": [2.0]}
    frame = sweep.run(spec(grid), executor=cf.ThreadPoolExecutor(2))
    assert list(frame["status"]) == ["ok", "error", "ok"]
    assert "object.stiffness" in frame["error"][1]
    assert np.isnan(frame["peak_force"][1])
    assert frame["error"][0] == ""


def test_a_run_that_fails_is_an_error_row_with_its_message():
    frame = sweep.run(
        spec({"object.stiffness": [1e3, 1e12], "simulation.duration": [2.0]}),
        executor=cf.ThreadPoolExecutor(1),
    )
    assert list(frame["status"]) == ["ok", "error"]
    assert "integration_substeps" in frame["error"][1]


@pytest.mark.parametrize(
    ("sweep_spec", "message"),
    [
        (spec({"object.stifness": [1.0]}), "unknown scenario key 'object.stifness'"),
        (spec({"object.stiffness": [1.0]}, zip={"object.stiffness": [2.0]}), "two sections"),
        (spec({}, zip={"object.damping": [1.0, 2.0], "approach.speed": [0.01]}), "differ"),
        (spec({}, random={"n": 2, "servo.bandwidth": {"low": 5.0, "high": 1.0}}), "below"),
        ({"scenario": "no-such-case.toml"}, "cannot read scenario file"),
        (spec({}, colour="red"), "colour"),
    ],
)
def test_an_invalid_sweep_is_refused_before_any_run(sweep_spec, message):
    with pytest.raises(ConfigError, match=message):
        sweep.run(sweep_spec, executor=cf.ThreadPoolExecutor(1))


def test_random_draws_are_seeded_and_within_their_ranges():
    random = {
        "n": 5,
        "seed": 3,
        "object.stiffness": {"low": 1e2, "high": 1e6, "scale": "log"},
        "servo.bandwidth": {"low": 30.0, "high": 80.0},
    }
    first = sweep.expand(sweep.load_spec(spec({}, random=random)))
    again = sweep.expand(sweep.load_spec(spec({}, random=random)))
    assert [r.changes for r in first] == [r.changes for r in again]
    km = np.array([r.changes["object.stiffness"] for r in first])
    assert np.all((km >= 1e2) & (km <= 1e6))
    assert len({r.hash for r in first}) == 5


def test_zip_keys_vary_together_inside_the_grid():
    runs = sweep.expand(
        sweep.load_spec(
            spec(
                {"controller.damping": [10.0, 20.0]},
                zip={"object.stiffness": [1e3, 1e4], "object.damping": [10.0, 100.0]},
            )
        )
    )
    assert [
        (
            r.changes["controller.damping"],
            r.changes["object.stiffness"],
            r.changes["object.damping"],
        )
        for r in runs
    ] == [(10.0, 1e3, 10.0), (10.0, 1e4, 100.0), (20.0, 1e3, 10.0), (20.0, 1e4, 100.0)]


def test_traces_are_written_in_long_format(tmp_path):
    frame = sweep.run(
        spec({"object.stiffness": [1e3, 1e4], "simulation.duration": [2.0]}),
        executor=cf.ThreadPoolExecutor(2),
        out=tmp_path,
        traces=True,
    )
    traces = pd.read_parquet(tmp_path / sweep.TRACES)
    assert set(traces.columns) >= {"run", "hash", "t", "contact_force", "damping", "mode"}
    assert len(traces) == 2 * 200
    first = traces[traces["run"] == 0]
    assert first["contact_force"].max() == pytest.approx(frame["peak_force"][0])


def test_resume_after_a_kill_repeats_no_finished_run(tmp_path):
    study = tmp_path / "study.toml"
    study.write_text(
        'scenario = "cmffc-critical"\n[grid]\n"simulation.duration" = [2.0]\n'
        '"object.stiffness" = [500.0, 1e3, 2e3, 4e3, 8e3, 1.6e4]\n'
    )
    out = tmp_path / "out"
    command = [
        sys.executable,
        "-m",
        "cmffc.cli",
        "sweep",
        str(study),
        "--out",
        str(out),
        "--workers",
        "1",
    ]
    first = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    journal = out / sweep.JOURNAL
    give_up = time.monotonic() + 300
    while not (journal.exists() and len(journal.read_text().splitlines()) >= 2):
        assert first.poll() is None, "the study ended before it could be killed"
        assert time.monotonic() < give_up, "no run finished"
        time.sleep(0.05)
    children = _children(first.pid)
    first.send_signal(signal.SIGKILL)
    first.wait(timeout=60)
    give_up = time.monotonic() + 60  # the pool's workers end with the killed study
    while any(Path(f"/proc/{pid}").exists() for pid in children):
        assert time.monotonic() < give_up, f"workers {children} outlived the killed study"
        time.sleep(0.05)
    done = [json.loads(line)["hash"] for line in journal.read_text().splitlines()]
    assert not (out / sweep.RESULTS).exists()
    again = subprocess.run([*command, "--resume"], capture_output=True, text=True, timeout=600)
    assert again.returncode == 0, again.stderr
    assert f"({6 - len(done)} run now, {len(done)} already done)" in again.stdout
    table = pd.read_parquet(out / sweep.RESULTS)
    assert list(table["status"]) == ["ok"] * 6
    assert set(done) <= set(table["hash"])


def _children(pid: int) -> list[int]:
    """The ids of every descendant process (Linux /proc; empty elsewhere).

    The workers are the study's grandchildren when a fork server starts them.
    """
    path = Path(f"/proc/{pid}/task/{pid}/children")
    direct = [int(v) for v in path.read_text().split()] if path.exists() else []
    return direct + [grandchild for child in direct for grandchild in _children(child)]


def test_the_cli_refuses_to_overwrite_a_study_without_resume_or_force(tmp_path, capsys):
    study = tmp_path / "s.toml"
    study.write_text('scenario = "cmffc-critical"\n[grid]\n"simulation.duration" = [2.0]\n')
    out = tmp_path / "out"
    assert (
        main(["sweep", str(study), "--out", str(out), "--workers", "1", "--plot", "peak_force"])
        == 0
    )
    assert (out / "peak_force.png").exists()
    assert main(["sweep", str(study), "--out", str(out)]) == 2
    assert "--resume" in capsys.readouterr().err
    assert main(["sweep", str(study), "--out", str(out), "--resume"]) == 0
    assert "(0 run now, 1 already done)" in capsys.readouterr().out


def test_a_plot_of_an_unknown_metric_names_the_metrics(tmp_path, capsys):
    study = tmp_path / "s.toml"
    study.write_text('scenario = "cmffc-critical"\n[grid]\n"simulation.duration" = [2.0]\n')
    assert (
        main(
            [
                "sweep",
                str(study),
                "--out",
                str(tmp_path / "o"),
                "--workers",
                "1",
                "--plot",
                "beauty",
            ]
        )
        == 2
    )
    assert "peak_force" in capsys.readouterr().err


def test_a_study_of_a_polishing_job_has_the_strokes_metrics():
    grid = {"object.friction": [0.1, 0.3], "path.length": [0.05], "simulation.duration": [4.0]}
    frame = sweep.run(
        {"scenario": "polish-plane-ur5", "grid": grid}, executor=cf.ThreadPoolExecutor(2)
    )
    assert list(frame["status"]) == ["ok", "ok"]
    for column in sweep.PATH_METRICS:
        assert column in frame.columns
    assert (frame["force_rms_error"] <= 0.03 * 10.0).all()
    assert (frame["stroke_contact_losses"] == 0).all()
    # more friction drags the tool further off its path
    assert frame["path_error_rms"].iloc[1] > frame["path_error_rms"].iloc[0]
    plain = sweep.run(spec({"simulation.duration": [2.0]}), executor=cf.ThreadPoolExecutor(1))
    assert "force_rms_error" not in plain.columns  # a press has no stroke


def test_a_study_can_vary_the_process_and_has_the_removal_metrics():
    grid = {
        "process.preston": [1e-12, 3e-12],
        "process.pad_radius": [0.01],
        "path.length": [0.05],
        "simulation.duration": [4.0],
    }
    frame = sweep.run(
        {"scenario": "polish-plane-ur5", "grid": grid}, executor=cf.ThreadPoolExecutor(2)
    )
    assert list(frame["status"]) == ["ok", "ok"]
    for column in sweep.REMOVAL_METRICS:
        assert column in frame.columns
    volume = frame["removed_volume"].to_numpy()
    assert volume[0] > 0
    # Preston's law is linear in k_p: the same run removes three times as much
    assert volume[1] == pytest.approx(3.0 * volume[0], rel=1e-9)
    assert frame["removal_std_percent"].iloc[1] == pytest.approx(
        frame["removal_std_percent"].iloc[0], rel=1e-9
    )
    assert frame["target_error_percent"].isna().all()  # no target given


def test_the_pool_never_forks_a_process_that_runs_threads(tmp_path):
    # Python 3.12+ warns (DeprecationWarning) when a process with threads forks a worker,
    # which can deadlock it; the study's own threads (a progress bar, BLAS, Dask) are
    # such threads. Warnings are errors here, and a thread runs while the pool starts.
    code = (
        "import threading, time, warnings\n"
        "warnings.simplefilter('error', DeprecationWarning)\n"
        "threading.Thread(target=time.sleep, args=(30,), daemon=True).start()\n"
        "from cmffc.studies import sweep\n"
        "spec = {'scenario': 'cmffc-critical', 'grid': {'controller.damping': [-1.0, -2.0]}}\n"
        "frame = sweep.run(spec, workers=2)\n"
        "print(sorted(frame['status']))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path, timeout=300
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "['error', 'error']"
    assert sweep.process_pool(1)._mp_context.get_start_method() == "spawn"


def _frame(**columns):
    import pandas as pd

    n = len(next(iter(columns.values())))
    return pd.DataFrame({**columns, "status": ["ok"] * n, "error": [""] * n})


def test_a_key_that_holds_strings_is_plotted_as_categories():
    from cmffc.analysis.plotting import plot_sweep

    key = "controller.damping_policy"
    fig = plot_sweep(_frame(**{key: ["critical", "adaptive"], "peak_force": [1.1, 1.0]}),
                     "peak_force", [key])  # fmt: skip
    labels = [t.get_text() for t in fig.axes[0].get_xticklabels()]
    assert labels == ["adaptive", "critical"]
    grid = _frame(**{key: ["critical", "adaptive"] * 2, "object.stiffness": [1e3, 1e3, 1e4, 1e4],
                     "peak_force": [1.1, 1.0, 2.0, 1.5]})  # fmt: skip
    fig = plot_sweep(grid, "peak_force", [key, "object.stiffness"])  # a heat map
    assert [t.get_text() for t in fig.axes[0].get_xticklabels()] == ["adaptive", "critical"]


def test_the_sweep_cli_plots_a_metric_over_string_values(tmp_path):
    study = tmp_path / "sweep.toml"
    study.write_text(
        'scenario = "cmffc-critical"\n[grid]\n"simulation.duration" = [1.8]\n'
        '"controller.damping_policy" = ["critical", "adaptive"]\n'
    )
    out = tmp_path / "study"
    assert main(["sweep", str(study), "--out", str(out), "--workers", "1", "--plot",
                 "peak_force"]) == 0  # fmt: skip
    assert (out / "peak_force.png").stat().st_size > 10_000


def test_a_random_key_drawn_on_a_log_scale_is_plotted_on_a_log_axis():
    from cmffc.analysis.plotting import plot_sweep

    frame = _frame(**{"object.stiffness": [1e3, 2e3, 5e3, 9e3], "peak_force": [1.0, 1.1, 1.3, 1.6]})
    fig = plot_sweep(frame, "peak_force", ["object.stiffness"], log_keys=["object.stiffness"])
    assert fig.axes[0].get_xscale() == "log"
    fig = plot_sweep(frame, "peak_force", ["object.stiffness"])  # under two decades: linear
    assert fig.axes[0].get_xscale() == "linear"
