"""Parameter studies: many runs of one scenario, on a process pool or a Dask cluster.

A sweep file names a base scenario and the dotted scenario keys to vary::

    scenario = "cmffc-critical"          # a shipped case, or a scenario file (relative)
    [grid]                               # full factorial, the last key varies fastest
    "object.stiffness" = [1e2, 1e3, 1e4, 1e5]
    "controller.damping" = [10.0, 20.0, 40.0]
    [zip]                                # varied together (lists of one length)
    "object.damping" = [1.0, 10.0]
    "approach.speed" = [0.01, 0.02]
    [random]                             # n draws, seeded; uniform or log-uniform ranges
    n = 8
    seed = 1
    "servo.bandwidth" = {low = 30.0, high = 80.0}
    "object.stiffness" = {low = 1e2, high = 1e6, scale = "log"}

The runs are the product grid × zip × random (each absent section counts as one empty
point), in that deterministic order. Every run's scenario is validated before any run
starts: an unknown key is an error naming it; a value a key does not allow makes that
run a row with ``status = "error"``, as does a run that fails (a refused numerical check,
a divergence), never the end of the study.

Each run is a row of ``results.parquet``: ``run`` (its index), ``hash`` (of the resolved
scenario), a column per varied key named by its dotted key, the metrics of
`cmffc.analysis.metrics.Summary` under their names, ``status`` and ``error``. Finished rows
are appended to a journal as they arrive, so a killed study loses at most the runs in
flight, and ``resume=True`` skips every run already done.

Runs go through the `concurrent.futures.Executor` interface: a local process pool
by default, or any executor given — a ``dask.distributed`` client's
(``Client(...).get_executor()``) runs the same code on a cluster.
"""

from __future__ import annotations

import concurrent.futures as cf
import hashlib
import itertools
import json
import math
import multiprocessing as mp
import os
import sys
import time
import tomllib
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from cmffc.analysis.metrics import PathSummary, Summary
from cmffc.analysis.removal import RemovalSummary
from cmffc.exceptions import CmffcError, ConfigError
from cmffc.scenario.schema import Scenario, load, set_dotted, validate

if TYPE_CHECKING:
    import pandas as pd

__all__ = [
    "METRICS",
    "PATH_METRICS",
    "REMOVAL_METRICS",
    "Run",
    "SweepSpec",
    "dask_executor",
    "expand",
    "init_worker",
    "load_spec",
    "process_pool",
    "run",
]

#: The metric columns, named as ``cmffc simulate`` prints them.
METRICS = tuple(f.name for f in fields(Summary))
#: The stroke's metrics (`cmffc.analysis.metrics.summarise_path()`), columns of a study whose
#: scenario has a ``[path]``; the stroke's ``contact_losses`` and ``samples`` are named
#: ``stroke_contact_losses`` and ``stroke_samples`` beside the press's metrics.
PATH_METRICS = tuple(
    f"stroke_{f.name}" if f.name in ("contact_losses", "samples") else f.name
    for f in fields(PathSummary)
)
#: The removal's metrics (`cmffc.analysis.removal.RemovalSummary`), columns of a study whose
#: scenario has a ``[process]`` (NaN for a target that is not given).
REMOVAL_METRICS = tuple(f.name for f in fields(RemovalSummary))
_PR_SET_PDEATHSIG = 1  # Linux prctl option
RESULTS = "results.parquet"
TRACES = "traces.parquet"
JOURNAL = ".sweep-journal.jsonl"


class _Range(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True)
    low: float = Field(allow_inf_nan=False)
    high: float = Field(allow_inf_nan=False)
    scale: Literal["uniform", "log"] = "uniform"

    @model_validator(mode="after")
    def _ordered(self) -> _Range:
        if not self.low < self.high:
            raise ValueError(f"low = {self.low} must be below high = {self.high}")
        if self.scale == "log" and self.low <= 0:
            raise ValueError(f"a log range needs low > 0, got {self.low}")
        return self


class _SweepFile(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True)
    scenario: str
    grid: dict[str, Annotated[list[Any], Field(min_length=1)]] = {}
    zip: dict[str, Annotated[list[Any], Field(min_length=1)]] = {}
    random: dict[str, Any] = {}


@dataclass(frozen=True)
class SweepSpec:
    """A validated sweep: the base scenario and the keys to vary.

    Attributes:
        base: the base scenario.
        folder: where the scenario's relative paths (a URDF) are resolved.
        grid: dotted key → values, full factorial.
        zipped: dotted key → values, varied together.
        random: dotted key → range; ``samples`` draws with ``seed``.
        samples: number of random draws (0 without a ``[random]`` section).
        seed: the random draws' seed.
        source: where the sweep came from, for messages.
    """

    base: Scenario
    folder: Path
    grid: Mapping[str, list[Any]] = field(default_factory=dict)
    zipped: Mapping[str, list[Any]] = field(default_factory=dict)
    random: Mapping[str, _Range] = field(default_factory=dict)
    samples: int = 0
    seed: int = 0
    source: str = "<sweep>"

    @property
    def keys(self) -> tuple[str, ...]:
        """The varied keys, in column order."""
        return (*self.grid, *self.zipped, *self.random)


@dataclass(frozen=True)
class Run:
    """One run of a sweep: its index, changes, resolved scenario (or why it has none)."""

    index: int
    changes: dict[str, Any]
    scenario: dict[str, Any] | None
    error: str
    hash: str


def _base_scenario(name: str, folder: Path) -> tuple[Scenario, Path]:
    from cmffc.scenario import cases as paper

    if name in paper.SHIPPED:
        return paper.scenario(name), folder
    return load(folder / name)


def load_spec(source: str | Path | Mapping[str, Any], folder: Path | None = None) -> SweepSpec:
    """A validated sweep from a TOML file, or from a mapping of the same shape.

    Raises:
        ConfigError: the file is not valid, a key is not a scenario key, a key is varied
            twice, or the ``[zip]`` lists differ in length.
    """
    if isinstance(source, Mapping):
        data, where, folder = dict(source), "<sweep>", folder or Path.cwd()
    else:
        path = Path(source)
        try:
            data = tomllib.loads(path.read_text())
        except OSError as e:
            raise ConfigError(f"cannot read sweep file {str(path)!r}: {e.strerror}") from e
        except tomllib.TOMLDecodeError as e:
            raise ConfigError(f"{path}: not valid TOML: {e}") from e
        where, folder = str(path), path.parent
    try:
        parsed = _SweepFile.model_validate(data)
    except ValidationError as e:
        raise ConfigError(
            f"{where}: "
            + "; ".join(
                f"{'.'.join(str(p) for p in err['loc'])}: {err['msg']}" for err in e.errors()
            )
        ) from e
    base, folder = _base_scenario(parsed.scenario, folder)
    random = dict(parsed.random)
    samples, seed = random.pop("n", 0), random.pop("seed", 0)
    if random and not (isinstance(samples, int) and samples >= 1):
        raise ConfigError(f"{where}: random.n = {samples!r}; give the number of draws (>= 1)")
    if not isinstance(seed, int):
        raise ConfigError(f"{where}: random.seed = {seed!r}; give a whole number")
    try:
        ranges = {k: _Range.model_validate(v) for k, v in random.items()}
    except ValidationError as e:
        raise ConfigError(f"{where}: random: {e.errors()[0]['msg']}") from e
    lengths = {len(v) for v in parsed.zip.values()}
    if len(lengths) > 1:
        raise ConfigError(f"{where}: the [zip] lists differ in length {sorted(lengths)}")
    spec = SweepSpec(
        base, folder, parsed.grid, parsed.zip, ranges, samples if ranges else 0, seed, where
    )
    _check_keys(spec)
    return spec


def _check_keys(spec: SweepSpec) -> None:
    sections = [*spec.grid, *spec.zipped, *spec.random]
    for key in sections:
        if sections.count(key) > 1:
            raise ConfigError(f"{spec.source}: scenario key {key!r} is varied in two sections")
        set_dotted(spec.base.model_dump(exclude_none=True), key, None, spec.source)


def _points(spec: SweepSpec) -> Iterator[dict[str, Any]]:
    grid = [
        dict(zip(spec.grid, values, strict=True))
        for values in itertools.product(*spec.grid.values())
    ]
    n_zip = len(next(iter(spec.zipped.values()))) if spec.zipped else 0
    zipped = [{k: v[i] for k, v in spec.zipped.items()} for i in range(n_zip)] or [{}]
    rng = np.random.default_rng(spec.seed)
    draws: list[dict[str, Any]] = []
    for _ in range(spec.samples):
        draw = {}
        for key, r in spec.random.items():
            u = float(rng.random())
            draw[key] = (
                r.low * (r.high / r.low) ** u if r.scale == "log" else r.low + (r.high - r.low) * u
            )
        draws.append(draw)
    for g, z, d in itertools.product(grid, zipped, draws or [{}]):
        yield {**g, **z, **d}


def _hash(payload: Any) -> str:
    text = json.dumps(payload, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def expand(spec: SweepSpec) -> list[Run]:
    """Every run of the sweep, validated, in the deterministic order of the module doc."""
    base = spec.base.model_dump(mode="json", exclude_none=True)
    runs = []
    for index, changes in enumerate(_points(spec)):
        try:
            scenario = spec.base.replace(changes, f"{spec.source} run {index}")
        except ConfigError as e:
            runs.append(Run(index, changes, None, str(e), _hash([base, changes])))
            continue
        resolved = scenario.model_dump(mode="json", exclude_none=True)
        runs.append(Run(index, changes, resolved, "", _hash([resolved, str(spec.folder)])))
    return runs


def _task(run: Run, folder: str, traces: bool) -> dict[str, Any]:
    """One run in a worker: the row (and its trace); every failure becomes the row's error."""
    from cmffc.analysis.metrics import summarise
    from cmffc.scenario import build

    row: dict[str, Any] = {"run": run.index, "hash": run.hash, **run.changes}
    row.update(dict.fromkeys(METRICS, math.nan))
    if run.scenario is None:
        return {**row, "status": "error", "error": run.error}
    try:
        built = build(validate(run.scenario), Path(folder))
        result = built.run()
        row.update(asdict(summarise(result)))
        if built.scenario.path is not None:
            path = asdict(built.path_summary(result))
            row.update(zip(PATH_METRICS, path.values(), strict=True))
        if built.scenario.process is not None:
            from cmffc.scenario.removal import removal_of

            removed = removal_of(built.scenario, built.plane, result.columns(), "the run")
            if removed is not None:
                for key, value in removed.summary().rows():
                    row[key] = math.nan if value is None else value
    except CmffcError as e:
        return {**row, "status": "error", "error": _one_line(e)}
    except Exception as e:  # a bug: still a row, named as one, never the end of the study
        return {**row, "status": "error", "error": f"internal error {type(e).__name__}: {e}"}
    row.update(status="ok", error="")
    if traces:
        axis = result.force_axes[0]
        row["_trace"] = {
            "t": result.t.tolist(),
            "contact_force": result.contact_force.tolist(),
            "damping": result.damping[:, axis].tolist(),
            "mode": result.mode.tolist(),
        }
    return row


def _one_line(e: Exception) -> str:
    return " ".join(str(e).split())


def _journal_rows(out: Path) -> dict[str, dict[str, Any]]:
    """Rows already done (by hash): from the journal and a previous results table."""
    done: dict[str, dict[str, Any]] = {}
    table = out / RESULTS
    if table.exists():
        import pandas as pd

        for row in pd.read_parquet(table).to_dict("records"):
            done[str(row["hash"])] = row
    journal = out / JOURNAL
    if journal.exists():
        for line in journal.read_text().splitlines():
            try:
                row = json.loads(line)
            except json.JSONDecodeError:
                continue  # a line cut by a kill: that run is simply done again
            done[str(row["hash"])] = row
    return done


def _frame(runs: list[Run], rows: Mapping[str, dict[str, Any]], keys: tuple[str, ...]) -> Any:
    import pandas as pd

    ordered = []
    for r in runs:
        row = {k: v for k, v in rows[r.hash].items() if not k.startswith("_")}
        row["run"] = r.index
        ordered.append(row)
    stroke = [m for m in PATH_METRICS if any(m in rows[r.hash] for r in runs)]
    removal = [m for m in REMOVAL_METRICS if any(m in rows[r.hash] for r in runs)]
    columns = ["run", "hash", *keys, *METRICS, *stroke, *removal, "status", "error"]
    frame = pd.DataFrame(ordered, columns=columns)
    frame["contact_losses"] = frame["contact_losses"].astype("float64")
    return frame


def _write_atomic(frame: Any, path: Path) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    frame.to_parquet(tmp, index=False)
    os.replace(tmp, path)


def _traces_frame(rows: list[dict[str, Any]]) -> Any:
    import pandas as pd

    parts = []
    for row in rows:
        trace = row.get("_trace")
        if trace:
            part = pd.DataFrame(trace)
            part.insert(0, "hash", row["hash"])
            part.insert(0, "run", row["run"])
            parts.append(part)
    return pd.concat(parts, ignore_index=True) if parts else pd.DataFrame()


def run(
    spec: str | Path | Mapping[str, Any] | SweepSpec,
    *,
    workers: int | None = None,
    executor: cf.Executor | None = None,
    out: str | Path | None = None,
    resume: bool = False,
    traces: bool = False,
    progress: Callable[[int, int], None] | bool | None = None,
) -> pd.DataFrame:
    """Run a sweep; returns its table (a pandas DataFrame, one row per run).

    Args:
        spec: a sweep file, a mapping of the same shape, or a `SweepSpec`.
        workers: processes of the default local pool (default: the cores available).
        executor: any `concurrent.futures.Executor` to run on instead (a Dask
            client's ``get_executor()``, a thread pool for debugging, ...).
        out: a folder for ``results.parquet`` (and ``traces.parquet``) and the journal;
            None keeps everything in memory.
        resume: skip the runs already in ``out``'s table or journal.
        traces: also write each run's time series to ``traces.parquet`` (long format).
        progress: True for a progress bar on a terminal, a callable ``(done, total)``,
            or None/False for none.

    Returns:
        The table; ``frame.attrs["ran"]`` and ``["skipped"]`` count the runs done now and
        those found done already (``resume``).

    Raises:
        ConfigError: the sweep itself is invalid (file, keys, sections).
    """
    if workers is not None and not (isinstance(workers, int) and workers >= 1):
        raise ConfigError(f"workers = {workers!r}; give a whole number >= 1")
    sweep = spec if isinstance(spec, SweepSpec) else load_spec(spec)
    runs = expand(sweep)
    folder = Path(out) if out is not None else None
    done = _journal_rows(folder) if folder is not None and resume else {}
    if folder is not None:
        folder.mkdir(parents=True, exist_ok=True)
        if not resume:
            (folder / JOURNAL).unlink(missing_ok=True)
    unique = {r.hash: r for r in runs}  # runs that resolve to one scenario are run once
    todo = [r for h, r in unique.items() if h not in done]
    rows = dict(done)
    report = _progress(progress, len(unique))
    report(len(unique) - len(todo))
    own = executor is None
    pool = executor or process_pool(workers or _cores())
    new_rows: list[dict[str, Any]] = []
    try:
        futures = [pool.submit(_task, r, str(sweep.folder), traces) for r in todo]
        journal = (folder / JOURNAL).open("a") if folder is not None else None
        try:
            for future in cf.as_completed(futures):
                row = future.result()
                rows[row["hash"]] = row
                new_rows.append(row)
                if journal is not None:
                    journal.write(
                        json.dumps({k: v for k, v in row.items() if k != "_trace"}) + "\n"
                    )
                    journal.flush()
                report(len(unique) - len(todo) + len(new_rows))
        finally:
            if journal is not None:
                journal.close()
    finally:
        if own:
            pool.shutdown(cancel_futures=True)
        report(-1)
    frame = _frame(runs, rows, sweep.keys)
    frame.attrs.update(ran=len(new_rows), skipped=len(unique) - len(todo))
    if folder is not None:
        _write_atomic(frame, folder / RESULTS)
        if traces:
            _write_traces(folder, new_rows)
        (folder / JOURNAL).unlink(missing_ok=True)
    return frame


def _write_traces(folder: Path, new_rows: list[dict[str, Any]]) -> None:
    import pandas as pd

    fresh = _traces_frame(new_rows)
    path = folder / TRACES
    if path.exists():
        old = pd.read_parquet(path)
        fresh = pd.concat([old[~old["hash"].isin(fresh.get("hash", []))], fresh], ignore_index=True)
    if len(fresh):
        _write_atomic(fresh.sort_values(["run", "t"], kind="stable"), path)


def process_pool(workers: int | None = None) -> cf.ProcessPoolExecutor:
    """A pool of spawned worker processes, each prepared by `init_worker()`.

    Forking the study, which may run threads (a progress bar, BLAS, Dask), can deadlock a
    child, and Python 3.12 and later warn about it. A fork server (Python 3.14's default)
    avoids that but is the workers' parent and lives as long as they do, so a killed
    study's workers would wait forever; spawned workers are the study's own children and
    end with it. A script that runs a study must guard it with
    ``if __name__ == "__main__":``, as for any spawned pool.
    """
    return cf.ProcessPoolExecutor(
        workers, mp_context=mp.get_context("spawn"), initializer=init_worker
    )


def init_worker() -> None:
    """Prepare a pool worker: BLAS on one thread, and an end with the study's process.

    A run's 6×6 algebra gains nothing from more threads, and workers' thread pools
    spinning on shared cores cost part of the speed-up (docs/benchmarks.md). On Linux the
    worker also asks the kernel to end it when the study that started it dies (a study
    killed with SIGKILL would otherwise leave its workers waiting forever).
    """
    from threadpoolctl import threadpool_limits

    threadpool_limits(limits=1)
    if sys.platform.startswith("linux"):
        import ctypes
        import signal

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)


def _cores() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:
        return max(1, os.cpu_count() or 1)


def _progress(
    progress: Callable[[int, int], None] | bool | None, total: int
) -> Callable[[int], None]:
    """A ``report(done)`` function (``report(-1)`` closes); a tqdm bar on a terminal."""
    if callable(progress):
        user = progress
        return lambda done: user(done, total) if done >= 0 else None
    if not progress or not sys.stderr.isatty():
        return lambda done: None
    from tqdm import tqdm

    bar = tqdm(total=total, unit="run", desc="sweep", smoothing=0.1)
    started = time.monotonic()

    def report(done: int) -> None:
        if done < 0:
            bar.close()
            return
        bar.n = done
        bar.set_postfix_str(f"{time.monotonic() - started:.0f} s", refresh=False)
        bar.refresh()

    return report


@contextmanager
def dask_executor(address: str, workers: int | None = None) -> Iterator[cf.Executor]:
    """A Dask executor: ``"local"`` starts a LocalCluster, ``"tcp://HOST:PORT"`` joins one.

    The local cluster has ``workers`` processes of one thread each (default: the cores);
    it is closed when the block ends. Needs the ``dask`` extra: ``pip install 'cmffc[dask]'``.

    Raises:
        ConfigError: Dask is not installed, or the scheduler cannot be reached.
    """
    try:
        from dask.distributed import Client, LocalCluster
    except ImportError as e:
        raise ConfigError("--dask needs Dask: pip install 'cmffc[dask]'") from e
    if address == "local":
        cluster = LocalCluster(  # type: ignore[no-untyped-call]
            n_workers=workers or _cores(),
            threads_per_worker=1,
            processes=True,
            dashboard_address=None,
        )
        client = Client(cluster)  # type: ignore[no-untyped-call]
    elif address.startswith(("tcp://", "tls://")):
        cluster = None
        try:
            client = Client(address, timeout=10)  # type: ignore[no-untyped-call]
        except OSError as e:
            raise ConfigError(f"--dask {address}: cannot reach the scheduler ({e})") from e
    else:
        raise ConfigError(f"--dask {address!r}; use 'local' or the scheduler's tcp://HOST:PORT")
    try:
        yield client.get_executor(pure=False)  # type: ignore[no-untyped-call]
    finally:
        client.close()  # type: ignore[no-untyped-call]
        if cluster is not None:
            cluster.close()
