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

from think3d._io import atomic_write_json, json_text, safe_name
from think3d.agent import SceneSource, Task, Think3DAgent
from think3d.agent.episode import Episode, ObservationStep
from think3d.bench.benchmarks import BENCHMARK_RECORDS
from think3d.bench.results import RESULTS, RETRIED, ResultRow, read_results
from think3d.bench.samples import Sample
from think3d.bench.scoring import is_correct
from think3d.errors import InvalidInputError, Think3DError
from think3d.images import ImageInput
from think3d.limits import echo

__all__ = ["EvalJob", "SceneFor", "run_eval"]

logger = logging.getLogger(__name__)

SceneFor = Callable[[Sample, list[ImageInput]], SceneSource]
"""The scene of a sample, given its loaded input images."""


@dataclass(frozen=True)
class EvalJob:
    sample: Sample
    run: int

    @property
    def key(self) -> tuple[str, int]:
        return self.sample.id, self.run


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

    def append(self, row: ResultRow) -> None:
        data = (json_text(row.to_json()) + "\n").encode("utf-8")
        # One write per line, fsynced: a crash loses at most the line being written, and a
        # torn line is skipped by read_results (its job runs again).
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
    scene_for: SceneFor | None = None,
    settings: dict[str, Any] | None = None,
    on_start: Callable[[int, int], None] | None = None,
    on_result: Callable[[ResultRow], None] | None = None,
) -> list[ResultRow]:
    """Evaluate ``agent`` on every (sample, run) not yet in ``out/results.jsonl``.

    Args:
        samples: the benchmark items.
        agent: the loop (its model, policy, budget, tool variant).
        out: the run folder.
        runs: repetitions per sample (different sampling when the temperature is > 0).
        concurrency: episodes in flight at once (bounded).
        scene_for: the scene of a sample, given its loaded input images; default the agent's
            own (:meth:`~think3d.agent.Think3DAgent.scene_for`: lazy reconstruction through
            the cache with its reconstructor, or none when its policy never renders).
        settings: recorded in ``out/config.json`` (model, policy, ...).
        on_start: called once, before any episode, with the number of (sample, run) jobs and
            how many of them an earlier call finished (progress bars).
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
        atomic_write_json(folder / "config.json", settings)
    done = {row.key for row in read_results(folder) if not row.failed}
    jobs = [EvalJob(s, r) for r in range(runs) for s in samples if (s.id, r) not in done]
    if on_start is not None:
        on_start(len(samples) * runs, len(samples) * runs - len(jobs))
    appender = _Appender(folder / RESULTS)
    written: list[ResultRow] = []
    scene_of: SceneFor = scene_for or (lambda sample, images: agent.scene_for(images))

    def work(job: EvalJob) -> ResultRow:
        started = time.perf_counter()
        try:
            row = _run_job(job, agent, folder, scene_of)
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

    # Threads, not processes: an episode waits on HTTP most of the time, and the renderer and
    # JPEG encoder release the GIL; the scene cache is shared through the file system anyway.
    with ThreadPoolExecutor(max_workers=max(1, concurrency)) as pool:
        pending: set[Future[ResultRow]] = set()
        queue: Iterator[EvalJob] = iter(jobs)
        try:
            for job in queue:
                # Submitted as slots free up, not all at once: a queued job holds nothing, but
                # 1,050 submitted futures would hold their results until the end.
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


def _report(future: Future[ResultRow], on_result: Callable[[ResultRow], None] | None) -> ResultRow:
    row = future.result()
    if on_result is not None:
        on_result(row)
    return row


def _run_job(job: EvalJob, agent: Think3DAgent, folder: Path, scene_for: SceneFor) -> ResultRow:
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
            benchmark=sample.benchmark or None,
            video_frames=_is_video(sample),
        )
        episode = agent.run(task, scene_for(sample, images))
    except Think3DError as exc:  # data or reconstruction problems: recorded, counted wrong
        logger.warning("%s run %d failed: %s", echo(sample.id), job.run, exc)
        return _failed_row(job, agent, str(exc), started)
    # Named from the id, never by it: ids come from data sets (``../x``, ``a/b`` vs ``a_b``).
    trajectory = folder / "trajectories" / f"{safe_name(sample.id)}__run{job.run}"
    episode.save(trajectory)
    return _episode_row(job, agent, episode, str(trajectory.relative_to(folder)))


def _sample_fields(job: EvalJob, agent: Think3DAgent) -> dict[str, Any]:
    """The fields of a row that do not depend on how the episode went."""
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
        "tools": agent.toolset.label,
    }


def _failed_row(job: EvalJob, agent: Think3DAgent, error: str, started: float) -> ResultRow:
    return ResultRow(
        **_sample_fields(job, agent),
        status="error",
        error=error,
        correct=False,
        seconds={"total": time.perf_counter() - started},
    )


def _episode_row(job: EvalJob, agent: Think3DAgent, episode: Episode, trajectory: str) -> ResultRow:
    answer = episode.answer  # read once, by the loop: the trajectory and the row agree
    return ResultRow(
        **_sample_fields(job, agent),
        status=episode.status,
        error=episode.error,
        output=episode.final_text,
        prediction=None if answer is None else answer.choice,
        method="none" if answer is None else answer.method,
        correct=is_correct(answer, job.sample.answer) and episode.status not in RETRIED,
        views=tuple(r.args for r in episode.renders if r.args is not None),
        invalid_calls=sum(
            1 for s in episode.steps if isinstance(s, ObservationStep) and s.error is not None
        ),
        usage=episode.usage,
        seconds=dict(episode.seconds),
        reconstruction=dict(episode.reconstruction),
        trajectory=trajectory,
        tool_calls=dict(
            Counter(
                s.tool
                for s in episode.steps
                if isinstance(s, ObservationStep) and s.data is not None and s.error is None
            )
        ),
    )


def _is_video(sample: Sample) -> bool:
    """The sample's images are frames of one video, in order (VSI-Bench's 7)."""
    record = BENCHMARK_RECORDS.get(sample.benchmark or "")
    return record is not None and record.video_frames
