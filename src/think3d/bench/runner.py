"""Resumable, concurrent evaluation: one JSONL line per (sample, run), appended atomically.

Rerunning the same command skips every (sample, run) already recorded; a crash or Ctrl-C loses
nothing finished (a torn last line is ignored and that job runs again). Episodes whose model
backend failed (``model_error``), or that failed for any other reason (``error``: unreadable data,
a failed reconstruction, a bug), are recorded (and count as wrong in reports) but are retried on
the next run; one failing sample never stops the others.
Every episode's trajectory is saved under ``trajectories/``. Reports are rebuilt from the JSONL
alone.
"""

from __future__ import annotations

import json
import logging
import os
import threading
import time
from collections import Counter
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ThreadPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from think3d._io import atomic_write_bytes, safe_name
from think3d._json import parse_json
from think3d.agent import SceneSource, Task, Think3DAgent
from think3d.agent.episode import Episode, ObservationStep
from think3d.bench.samples import Sample
from think3d.bench.scoring import score_answer
from think3d.errors import InvalidInputError, Think3DError
from think3d.limits import echo

__all__ = ["RETRIED", "EvalJob", "failures", "read_results", "run_eval"]

logger = logging.getLogger(__name__)
RESULTS = "results.jsonl"
RETRIED = ("model_error", "error")
"""Statuses of results that a rerun of the same evaluation tries again."""


@dataclass(frozen=True)
class EvalJob:
    sample: Sample
    run: int

    @property
    def key(self) -> tuple[str, int]:
        return self.sample.id, self.run


def read_results(folder: str | os.PathLike[str]) -> list[dict[str, Any]]:
    """Every well-formed line of ``folder/results.jsonl``; the latest line per (id, run) wins.

    A line that is not JSON, or whose fields do not have the types ``run_eval`` writes (see
    :func:`_well_formed`), is ignored like a line torn by a crash: its job runs again, and
    reports never see it.
    """
    path = Path(folder) / RESULTS
    if not path.is_file():
        return []
    latest: dict[tuple[str, int], dict[str, Any]] = {}
    for line in path.read_text(encoding="utf-8").splitlines():
        row, _ = parse_json(line)
        if isinstance(row, dict) and _well_formed(row):
            latest[(row["id"], row["run"])] = row
    return list(latest.values())


def _is_int(value: object) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _is_number(value: object) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _well_formed(row: dict[str, Any]) -> bool:
    """The fields of a result line have the types ``run_eval`` writes (reports rely on them)."""
    views = row.get("views", [])
    seconds = row.get("seconds", {})
    tokens = row.get("tokens", {})
    return (
        isinstance(row.get("id"), str)
        and _is_int(row.get("run"))
        and isinstance(row.get("benchmark"), str)
        and isinstance(row.get("category"), str)
        and isinstance(row.get("correct"), bool)
        and isinstance(row.get("status", ""), str)
        and isinstance(row.get("options") or {}, dict)
        and _is_int(row.get("renders", 0))
        and isinstance(views, list)
        and all(
            isinstance(v, dict)
            and _is_number(v.get("azimuth"))
            and _is_number(v.get("elevation"))
            and isinstance(v.get("mode"), str)
            for v in views
        )
        and isinstance(seconds, dict)
        and all(_is_number(v) for v in seconds.values())
        and (
            not tokens
            or (
                isinstance(tokens, dict)
                and _is_int(tokens.get("prompt"))
                and _is_int(tokens.get("completion"))
            )
        )
    )


def failures(rows: Sequence[dict[str, Any]]) -> Counter[str]:
    """How many results failed, by status (``model_error``, ``error``)."""
    return Counter(str(r.get("status")) for r in rows if r.get("status") in RETRIED)


class _Appender:
    """Appends JSON lines under a lock, flushed and fsynced one by one."""

    def __init__(self, path: Path) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        self._path = path
        self._lock = threading.Lock()
        # A torn last line from an earlier crash would swallow the next record: end it.
        if path.is_file() and path.stat().st_size and not path.read_bytes().endswith(b"\n"):
            with path.open("ab") as handle:
                handle.write(b"\n")

    def append(self, row: dict[str, Any]) -> None:
        data = (json.dumps(row, ensure_ascii=False) + "\n").encode("utf-8")
        with self._lock, self._path.open("ab") as handle:
            handle.write(data)
            handle.flush()
            os.fsync(handle.fileno())


def run_eval(
    samples: Sequence[Sample],
    agent: Think3DAgent,
    out: str | os.PathLike[str],
    *,
    runs: int = 1,
    concurrency: int = 8,
    scene_for: Callable[[Sample, list[Any]], SceneSource],
    settings: dict[str, Any] | None = None,
    on_result: Callable[[dict[str, Any]], None] | None = None,
) -> list[dict[str, Any]]:
    """Evaluate ``agent`` on every (sample, run) not yet in ``out/results.jsonl``.

    Args:
        samples: the benchmark items.
        agent: the loop (its model, policy, budget, tool variant).
        out: the run folder.
        runs: repetitions per sample (different sampling when the temperature is > 0).
        concurrency: episodes in flight at once (bounded).
        scene_for: the scene of a sample, given its loaded input images (lazy
            reconstruction through the cache, or a precomputed scene).
        settings: recorded in ``out/config.json`` (model, policy, ...).
        on_result: called with each new result line (progress bars).

    Returns:
        The lines written in this call.
    """
    if runs < 1 or concurrency < 1:
        raise InvalidInputError(f"runs and concurrency must be ≥ 1, got {runs} and {concurrency}")
    repeated = [key for key, count in Counter(s.id for s in samples).items() if count > 1]
    if repeated:
        raise InvalidInputError(
            f"sample ids must be unique: {len(repeated)} occur more than once (e.g. "
            f"{echo(repeated[0])}); each (id, run) has one result"
        )
    folder = Path(out)
    folder.mkdir(parents=True, exist_ok=True)
    if settings is not None:
        atomic_write_bytes(folder / "config.json", (json.dumps(settings, indent=2) + "\n").encode())
    done = {
        (r["id"], int(r["run"])) for r in read_results(folder) if r.get("status") not in RETRIED
    }
    jobs = [EvalJob(s, r) for r in range(runs) for s in samples if (s.id, r) not in done]
    appender = _Appender(folder / RESULTS)
    written: list[dict[str, Any]] = []

    def work(job: EvalJob) -> dict[str, Any]:
        started = time.perf_counter()
        try:
            row = _run_job(job, agent, folder, scene_for)
        except Exception as exc:  # whatever it was, this sample fails and the others go on
            logger.warning(
                "%s run %d failed: %s: %s",
                echo(job.sample.id),
                job.run,
                type(exc).__name__,
                exc,
                exc_info=bool(os.environ.get("THINK3D_DEBUG")),
            )
            row = _failed_row(job, agent, f"{type(exc).__name__}: {exc}", started)
        appender.append(row)
        return row

    with ThreadPoolExecutor(max_workers=max(1, concurrency)) as pool:
        pending: set[Future[dict[str, Any]]] = set()
        queue: Iterator[EvalJob] = iter(jobs)
        try:
            for job in queue:
                pending.add(pool.submit(work, job))
                if len(pending) >= concurrency:
                    finished, pending = wait(pending, return_when=FIRST_COMPLETED)
                    for future in finished:
                        written.append(_report(future, on_result))
            for future in list(pending):
                written.append(_report(future, on_result))
        except BaseException:
            for future in pending:  # let the running episodes finish and be written
                future.cancel()
            raise
    return written


def _report(
    future: Future[dict[str, Any]], on_result: Callable[[dict[str, Any]], None] | None
) -> dict[str, Any]:
    row = future.result()
    if on_result is not None:
        on_result(row)
    return row


def _run_job(
    job: EvalJob,
    agent: Think3DAgent,
    folder: Path,
    scene_for: Callable[[Sample, list[Any]], SceneSource],
) -> dict[str, Any]:
    sample = job.sample
    started = time.perf_counter()
    try:
        images = sample.load_images()
        task = Task.from_images(
            images,
            question=sample.question,
            options=sample.options,
            id=sample.id,
            options_in_question=sample.options_in_question,
        )
        episode = agent.run(task, scene_for(sample, images))
    except Think3DError as exc:  # data or reconstruction problems: recorded, counted wrong
        logger.warning("%s run %d failed: %s", echo(sample.id), job.run, exc)
        return _failed_row(job, agent, str(exc), started)
    # Named from the id, never by it: ids come from data sets (``../x``, ``a/b`` vs ``a_b``).
    trajectory = folder / "trajectories" / f"{safe_name(sample.id)}__run{job.run}"
    episode.save(trajectory)
    return {
        **_base_fields(job, agent),
        **_episode_fields(episode, sample),
        "trajectory": str(trajectory.relative_to(folder)),
    }


def _base_fields(job: EvalJob, agent: Think3DAgent) -> dict[str, Any]:
    sample = job.sample
    return {
        "id": sample.id,
        "run": job.run,
        "benchmark": sample.benchmark,
        "category": sample.category,
        "answer": sample.answer,
        "options": sample.options,
        "policy": agent.policy.name,
        "model": agent.model.model_id,
    }


def _failed_row(job: EvalJob, agent: Think3DAgent, error: str, started: float) -> dict[str, Any]:
    return {
        **_base_fields(job, agent),
        "status": "error",
        "error": error,
        "output": "",
        "prediction": None,
        "method": "none",
        "correct": False,
        "seconds": {"total": time.perf_counter() - started},
    }


def _episode_fields(episode: Episode, sample: Sample) -> dict[str, Any]:
    scored = score_answer(
        episode.final_text, sample.answer, sample.benchmark, sample.options or episode.task.letters
    )
    views = [r.args.to_json() for r in episode.renders if r.args is not None]
    return {
        "status": episode.status,
        "error": episode.error,
        "output": episode.final_text,
        "prediction": scored.prediction,
        "method": scored.method,
        "correct": scored.correct and episode.status != "model_error",
        "views": views,
        "renders": len(views),
        "invalid_calls": sum(
            1 for s in episode.steps if isinstance(s, ObservationStep) and s.error is not None
        ),
        "tokens": {
            "prompt": episode.usage.prompt_tokens,
            "completion": episode.usage.completion_tokens,
        },
        "seconds": episode.seconds,
        "reconstruction": episode.reconstruction,
    }
